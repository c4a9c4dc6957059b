//! How well an inverse model labels robot data, whose recorded actions are the truth: separates
//! the model's own errors (its play, its training) from the gap between the robot's and the
//! person's images. Treats each dataset's recorded actions as true actions, labels it as
//! `handoff label` labels a human video and prints the label-quality report as JSON (a human
//! dataset with the simulator's true actions is measured as it is).
//!
//! `cargo run --profile dev -p handoff_learn --example label_robot -- <idm run> <dataset>...`
use handoff_core::{Dataset, Embodiment};
use std::path::Path;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let [idm, datasets @ ..] = args.as_slice() else {
        return Err("usage: label_robot <idm run> <dataset>...".into());
    };
    for path in datasets {
        let mut data = Dataset::read(Path::new(path))?;
        data.info.embodiment = Embodiment::Human;
        for step in data.episodes.iter_mut().flat_map(|e| e.steps.iter_mut()) {
            if let Some(action) = step.action.take() {
                step.true_action = Some(action);
            }
        }
        let labeling = handoff_learn::label::label(Path::new(idm), &data)?;
        let report = labeling
            .report
            .ok_or("no step carries an action to compare with")?;
        println!("{path}: {}", serde_json::to_string(&report)?);
    }
    Ok(())
}
