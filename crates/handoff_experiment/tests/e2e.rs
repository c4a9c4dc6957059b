//! The whole pipeline at toy size: collect → train inverse model → label → train every BC
//! method → evaluate → report; then a re-run that does no work, and a re-run after one
//! method's output is deleted that redoes only that method.
use handoff_experiment::{run_experiment, ExperimentSpec, Method};
use std::path::Path;

fn spec_path() -> std::path::PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/toy.toml")
}

#[test]
fn toy_experiment_runs_end_to_end_and_caches() {
    let catalog = handoff_sim::Catalog::builtin().unwrap();
    let path = spec_path();
    let plan = ExperimentSpec::from_file(&path)
        .unwrap()
        .plan(&path, &catalog)
        .unwrap();
    let out = tempfile::tempdir().unwrap();
    let first = run_experiment(&plan, &catalog, out.path()).unwrap();
    assert!(first.cached.is_empty(), "{:?}", first.cached);
    let table = &first.report.tables[0];
    assert_eq!(table.methods.len(), 5);
    assert_eq!(table.rows.len(), 3, "white + two human variants");
    assert!(table
        .rows
        .iter()
        .all(|(_, rates)| rates.iter().all(|r| r.n == 1)));
    for name in ["report.md", "report.html", "bar_plot.svg", "rollouts.json"] {
        assert!(out.path().join(name).is_file(), "{name}");
    }
    let records: Vec<handoff_experiment::report::RolloutRecord> =
        serde_json::from_str(&std::fs::read_to_string(out.path().join("rollouts.json")).unwrap())
            .unwrap();
    assert_eq!(records.len(), 5 * 3);
    let md = std::fs::read_to_string(out.path().join("report.md")).unwrap();
    assert!(md.contains("robot + human w/ mask (ours)"));

    let again = run_experiment(&plan, &catalog, out.path()).unwrap();
    assert!(again.ran.is_empty(), "re-run did work: {:?}", again.ran);

    std::fs::remove_dir_all(
        out.path()
            .join("bc/cube_grasping")
            .join(Method::NoGraspState.key()),
    )
    .unwrap();
    let third = run_experiment(&plan, &catalog, out.path()).unwrap();
    assert_eq!(third.ran.len(), 2, "{:?}", third.ran);
    assert!(
        third.ran.iter().all(|s| s.contains("no grasp state")),
        "{:?}",
        third.ran
    );
}

fn write_spec(dir: &Path, text: &str) -> std::path::PathBuf {
    for f in ["toy_idm.toml", "toy_bc.toml"] {
        std::fs::copy(
            Path::new(env!("CARGO_MANIFEST_DIR")).join("tests").join(f),
            dir.join(f),
        )
        .unwrap();
    }
    let p = dir.join("spec.toml");
    std::fs::write(&p, text).unwrap();
    p
}

fn plan_error(text: &str) -> String {
    let dir = tempfile::tempdir().unwrap();
    let catalog = handoff_sim::Catalog::builtin().unwrap();
    let path = write_spec(dir.path(), text);
    match ExperimentSpec::from_file(&path).and_then(|s| s.plan(&path, &catalog)) {
        Ok(_) => panic!("spec was accepted:\n{text}"),
        Err(e) => e.to_string(),
    }
}

#[test]
fn bad_specs_fail_before_any_work() {
    let good = std::fs::read_to_string(spec_path()).unwrap();
    let e = plan_error(&good.replace("\"no_grasp_state\"]", "\"cyclegan_typo\"]"));
    assert!(
        e.contains("spec.toml") && e.contains("cyclegan_typo"),
        "{e}"
    );
    let e = plan_error(
        &good
            .replace("\"green_plate\"]\nhuman", "\"purple_plate\"]\nhuman")
            .replace(
                "human_variants = [\"rainbow_floral\", \"green_plate\"]",
                "human_variants = [\"rainbow_floral\", \"purple_plate\"]",
            ),
    );
    assert!(e.contains("purple_plate") && e.contains("known"), "{e}");
    let e = plan_error(&good.replace("trials = 1\n", ""));
    assert!(e.contains("trials"), "{e}");
    let e = plan_error(&good.replace("task = \"cube_grasping\"", "task = \"juggling\""));
    assert!(e.contains("juggling"), "{e}");
}
