//! The experiment presets shipped in `configs/experiments/` parse and pass planning (the
//! recordings spec: its checks before any work).
use handoff_experiment::{ExperimentSpec, Method, RecordingsSpec};
use handoff_learn::BcObjective;
use std::path::Path;

#[test]
fn shipped_experiment_presets_plan() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../configs/experiments");
    let mut catalog = handoff_sim::Catalog::builtin().unwrap();
    let mut seen = vec![];
    for entry in std::fs::read_dir(&dir).unwrap() {
        let path = entry.unwrap().path();
        if RecordingsSpec::is_recordings_spec(&path).unwrap() {
            let spec = RecordingsSpec::from_file(&path).unwrap();
            spec.check(&path).unwrap_or_else(|e| panic!("{e}"));
            seen.push(spec.name);
            continue;
        }
        let plan = ExperimentSpec::from_file(&path)
            .unwrap()
            .plan(&path, &mut catalog)
            .unwrap_or_else(|e| panic!("{e}"));
        seen.push(plan.name);
    }
    seen.sort();
    assert_eq!(
        seen,
        [
            "diagnostics",
            "full",
            "paper",
            "plate_clearing",
            "quick",
            "recordings",
            "task_generalization",
            "toy_packing"
        ]
    );
}

#[test]
fn a_task_trains_its_policies_with_its_own_bc_config() {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../configs/experiments/full.toml");
    let mut catalog = handoff_sim::Catalog::builtin().unwrap();
    let plan = ExperimentSpec::from_file(&path)
        .unwrap()
        .plan(&path, &mut catalog)
        .unwrap();
    let objective = |id: &str, m: Method| {
        let task = plan.tasks.iter().find(|t| t.id == id).unwrap();
        plan.task_bc_config(task, m).objective
    };
    for id in ["toy_packing", "toy_packing_task_gen"] {
        assert_eq!(objective(id, Method::Ours), BcObjective::MeanSquaredError);
        // the method's own choices still apply on top of the task's config
        let task = plan.tasks.iter().find(|t| t.id == id).unwrap();
        assert!(
            !plan
                .task_bc_config(task, Method::NoGraspState)
                .network
                .grasp_state
        );
        assert_eq!(
            plan.task_bc_config(task, Method::NoMask).mask.top_fraction,
            0.0
        );
    }
    assert_eq!(
        objective("cube_grasping", Method::Ours),
        BcObjective::GaussianNll
    );
    assert_eq!(
        plan.bc_config(Method::Ours).objective,
        BcObjective::GaussianNll
    );
}

#[test]
fn a_task_bc_config_that_is_missing_is_refused_by_task_and_field() {
    let dir = tempfile::tempdir().unwrap();
    let text =
        std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/toy.toml"))
            .unwrap()
            .replacen(
                "robot_variant = \"white\"",
                "bc = { config = \"nowhere.toml\" }\nrobot_variant = \"white\"",
                1,
            );
    for name in ["toy_idm.toml", "toy_bc.toml", "toy_cyclegan.toml"] {
        let from = Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("tests")
            .join(name);
        std::fs::copy(from, dir.path().join(name)).unwrap();
    }
    let path = dir.path().join("spec.toml");
    std::fs::write(&path, text).unwrap();
    let mut catalog = handoff_sim::Catalog::builtin().unwrap();
    let err = ExperimentSpec::from_file(&path)
        .unwrap()
        .plan(&path, &mut catalog)
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("task cube_grasping: bc.config: no such file"),
        "{err}"
    );
}
