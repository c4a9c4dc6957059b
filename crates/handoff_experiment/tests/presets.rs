//! The experiment presets shipped in `configs/experiments/` parse and pass planning.
use handoff_experiment::ExperimentSpec;
use std::path::Path;

#[test]
fn shipped_experiment_presets_plan() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../configs/experiments");
    let catalog = handoff_sim::Catalog::builtin().unwrap();
    let mut seen = vec![];
    for entry in std::fs::read_dir(&dir).unwrap() {
        let path = entry.unwrap().path();
        let plan = ExperimentSpec::from_file(&path)
            .unwrap()
            .plan(&path, &catalog)
            .unwrap_or_else(|e| panic!("{e}"));
        seen.push(plan.name);
    }
    seen.sort();
    assert_eq!(seen, ["paper", "quick"]);
}
