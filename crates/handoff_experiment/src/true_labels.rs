//! The diagnostic "true-labeled" human dataset: the simulated human demos labeled with the
//! simulator's true actions (their `ground_truth.action` column) instead of the inverse model's
//! predictions, and with the grasp states the labeling rule derives from them
//! ([`handoff_learn::label::grasp_states`]: the previous action's gripper, and at t = 0 the
//! first action's, so a demo that begins holding the object begins closed).
use crate::error::{ExperimentError, Result};
use handoff_core::{Action, Dataset, Episode};
use std::path::Path;

/// `human` with every step's action set to its true action and its grasp state derived from the
/// previous true action. Every step must carry a true action; `source` names the dataset in the
/// error otherwise.
pub fn true_labeled(human: &Dataset, source: &Path) -> Result<Dataset> {
    let episodes = human
        .episodes
        .iter()
        .enumerate()
        .map(|(index, episode)| label_episode(episode, index, source))
        .collect::<Result<Vec<_>>>()?;
    Ok(Dataset {
        info: human.info.clone(),
        episodes,
    })
}

fn label_episode(episode: &Episode, index: usize, source: &Path) -> Result<Episode> {
    let truth: Vec<Action> = episode
        .steps
        .iter()
        .enumerate()
        .map(|(step, s)| {
            s.true_action
                .ok_or_else(|| ExperimentError::MissingTrueAction {
                    dataset: source.into(),
                    episode: index,
                    step,
                })
        })
        .collect::<Result<_>>()?;
    let grasp = handoff_learn::label::grasp_states(&truth);
    let mut out = episode.clone();
    for ((step, action), grasp) in out.steps.iter_mut().zip(truth).zip(grasp) {
        step.action = Some(action);
        step.observation.grasp_state = grasp;
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use handoff_core::{Embodiment, EpisodeKind, WriteMode, GRIPPER_CLOSE, GRIPPER_OPEN};

    /// One simulated human demo of cube grasping, written and read back as the experiment does.
    fn human_demo(dir: &Path) -> Dataset {
        let catalog = handoff_sim::Catalog::builtin().unwrap();
        let request = handoff_sim::CollectRequest::new(
            "cube_grasping",
            &["rainbow_floral"],
            Embodiment::Human,
            EpisodeKind::Demo,
            handoff_sim::Amount::Episodes(1),
            5,
        );
        let episodes = handoff_sim::collect(&catalog, &request, &|_| {}).unwrap();
        let task = catalog.task("cube_grasping").unwrap();
        let info = handoff_core::DatasetInfo {
            provenance: None,
            style_gap: None,
            after_subtask: None,
            fps: task.control_hz,
            action_space: task.action_space,
            embodiment: Embodiment::Human,
            kind: EpisodeKind::Demo,
            task: "cube_grasping".into(),
            variants: vec!["rainbow_floral".into()],
            camera: handoff_sim::camera_info(Embodiment::Human),
        };
        Dataset { info, episodes }
            .write(dir, WriteMode::Overwrite)
            .unwrap();
        Dataset::read(dir).unwrap()
    }

    #[test]
    fn the_dataset_carries_the_true_actions_and_true_grasp_states() {
        let tmp = tempfile::tempdir().unwrap();
        let human = human_demo(&tmp.path().join("human"));
        assert!(human.episodes[0].steps.iter().all(|s| s.action.is_none()));
        let out = tmp.path().join("true");
        true_labeled(&human, &tmp.path().join("human"))
            .unwrap()
            .write(&out, WriteMode::Overwrite)
            .unwrap();
        let labeled = Dataset::read(&out).unwrap();
        assert_eq!(labeled.episodes.len(), human.episodes.len());
        let (before, after) = (&human.episodes[0].steps, &labeled.episodes[0].steps);
        assert_eq!(before.len(), after.len());
        let mut previous: Option<Action> = None;
        let mut closed = 0;
        for (t, (h, l)) in before.iter().zip(after).enumerate() {
            let truth = h.true_action.expect("a simulated human step has its truth");
            assert_eq!(l.action, Some(truth), "step {t}");
            assert_eq!(l.true_action, Some(truth), "step {t}");
            let expected = match previous {
                Some(a) if a.closes() => GRIPPER_CLOSE,
                _ => GRIPPER_OPEN,
            };
            assert_eq!(l.observation.grasp_state, expected, "step {t}");
            closed += usize::from(expected == GRIPPER_CLOSE);
            assert_eq!(l.observation.image, h.observation.image, "step {t}");
            previous = Some(truth);
        }
        assert!(
            closed > 0,
            "the demo grasps the cube, so some states are closed"
        );
        assert!(after[0].observation.grasp_state == GRIPPER_OPEN);
    }

    #[test]
    fn a_step_without_its_true_action_is_named() {
        let tmp = tempfile::tempdir().unwrap();
        let mut human = human_demo(&tmp.path().join("human"));
        human.episodes[0].steps[3].true_action = None;
        let err = true_labeled(&human, Path::new("data/human_demos"))
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("data/human_demos") && err.contains("episode 0") && err.contains("step 3"),
            "{err}"
        );
    }
}
