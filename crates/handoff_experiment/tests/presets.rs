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
    let config = |id: &str, m: Method| {
        let task = plan.tasks.iter().find(|t| t.id == id).unwrap();
        plan.task_bc_config(task, m)
    };
    for id in ["toy_packing", "toy_packing_task_gen"] {
        // toy packing's own config: the squared error without the robot share
        let ours = config(id, Method::Ours);
        assert_eq!(ours.objective, BcObjective::MeanSquaredError);
        assert_eq!(ours.robot_share, None);
        // the method's own choices still apply on top of the task's config
        assert!(!config(id, Method::NoGraspState).network.grasp_state);
        assert_eq!(config(id, Method::NoMask).mask.top_fraction, 0.0);
    }
    // the other tasks train with the spec's [bc]
    assert_eq!(
        config("cube_grasping", Method::Ours),
        plan.bc_config(Method::Ours)
    );
    assert_eq!(plan.bc_config(Method::Ours).robot_share, Some(0.5));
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
