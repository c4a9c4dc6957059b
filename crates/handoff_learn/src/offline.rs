//! Offline evaluation: how far a policy's actions lie from the recorded ones on held-out robot
//! episodes, for data no simulator can replay (real recordings).
//!
//! Every step is teacher-forced: the policy sees the recorded image and the recorded grasp
//! state, and its action is compared with the recorded action of that step.
use crate::error::{LearnError, Result};
use handoff_core::{Episode, Policy};
use serde::{Deserialize, Serialize};

/// Action error of a policy over held-out episodes.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct OfflineError {
    /// Episodes compared.
    pub episodes: usize,
    /// Steps compared.
    pub steps: usize,
    /// Mean absolute error per action component except the gripper, in action units ([-1, 1]).
    pub l1: Vec<f64>,
    /// Mean absolute error over the translation components.
    pub translation_l1: f64,
    /// Fraction of steps whose gripper command (close or open) matches the recorded one.
    pub gripper_agreement: f64,
}

/// Compares `policy`'s action with the recorded one at every step of `episodes`.
pub fn offline_error<P: Policy>(policy: &mut P, episodes: &[Episode]) -> Result<OfflineError> {
    let mut sums: Vec<f64> = Vec::new();
    let (mut steps, mut agree) = (0usize, 0usize);
    for (e, episode) in episodes.iter().enumerate() {
        policy.reset();
        for (t, step) in episode.steps.iter().enumerate() {
            let recorded = step.action.ok_or_else(|| LearnError::Data {
                dataset: 0,
                episode: e,
                step: t,
                reason: "a held-out step has no recorded action".into(),
            })?;
            let predicted = policy
                .act(&step.observation)
                .map_err(|err| LearnError::Data {
                    dataset: 0,
                    episode: e,
                    step: t,
                    reason: format!("the policy failed: {err}"),
                })?;
            let (r, p) = (recorded.to_vec(), predicted.to_vec());
            let n = r.len() - 1;
            sums.resize(n, 0.0);
            for c in 0..n {
                sums[c] += (r[c] - p[c]).abs() as f64;
            }
            agree += usize::from(recorded.closes() == predicted.closes());
            steps += 1;
        }
    }
    if steps == 0 {
        return Err(LearnError::Data {
            dataset: 0,
            episode: 0,
            step: 0,
            reason: "no held-out steps to compare".into(),
        });
    }
    let l1: Vec<f64> = sums.iter().map(|s| s / steps as f64).collect();
    Ok(OfflineError {
        episodes: episodes.len(),
        steps,
        translation_l1: l1[..3].iter().sum::<f64>() / 3.0,
        l1,
        gripper_agreement: agree as f64 / steps as f64,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use handoff_core::{Action, Frame, Observation, Step};

    /// Always moves +x at half speed and opens.
    struct Constant;

    impl Policy for Constant {
        type Error = std::convert::Infallible;
        fn reset(&mut self) {}
        fn act(&mut self, _: &Observation) -> std::result::Result<Action, Self::Error> {
            Ok(Action::position([0.5, 0.0, 0.0], 1.0))
        }
    }

    fn step(x: f32, gripper: f32) -> Step {
        Step {
            observation: Observation {
                image: Frame::black(4, 4),
                grasp_state: 1.0,
            },
            action: Some(Action::position([x, 0.0, -0.2], gripper)),
            true_action: None,
        }
    }

    #[test]
    fn errors_are_mean_absolute_differences_with_known_values() {
        let ep = Episode {
            task: "t".into(),
            variant: "v".into(),
            steps: vec![step(1.0, 1.0), step(0.0, -1.0)],
            success: None,
        };
        let e = offline_error(&mut Constant, &[ep]).unwrap();
        assert_eq!((e.episodes, e.steps), (1, 2));
        assert!((e.l1[0] - 0.5).abs() < 1e-9 && e.l1[1] == 0.0 && (e.l1[2] - 0.2).abs() < 1e-6);
        assert!((e.translation_l1 - 0.7 / 3.0).abs() < 1e-6);
        assert_eq!(e.gripper_agreement, 0.5);
    }

    #[test]
    fn a_step_without_an_action_names_episode_and_step() {
        let mut s = step(0.0, 1.0);
        s.action = None;
        let ep = Episode {
            task: "t".into(),
            variant: "v".into(),
            steps: vec![step(0.0, 1.0), s],
            success: None,
        };
        let err = offline_error(&mut Constant, &[ep]).unwrap_err().to_string();
        assert!(err.contains("episode 0") && err.contains("step 1"), "{err}");
    }
}
