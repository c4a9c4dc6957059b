//! The experiment presets shipped in `configs/experiments/` parse and pass planning (the
//! recordings spec: its checks before any work).
use handoff_experiment::{ExperimentSpec, RecordingsSpec};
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
