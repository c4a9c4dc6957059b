//! The evaluation loop, generic over any [`Env`] and [`Policy`].
use crate::error::{LearnError, Result};
use handoff_core::{Action, Env, Frame, Policy};

/// One evaluation episode.
#[derive(Clone, Debug)]
pub struct Rollout {
    /// The seed passed to [`Env::reset`].
    pub seed: u64,
    /// Whether the task was solved within the horizon.
    pub success: bool,
    /// Steps taken (the rollout stops at the first success).
    pub steps: usize,
    /// Whether each of the task's subtasks was done during the rollout ([`Env::subtasks_done`]).
    pub subtasks: Vec<bool>,
    /// The action the policy commanded at each step.
    pub actions: Vec<Action>,
    /// Every observed frame (first observation included), when asked for.
    pub frames: Option<Vec<Frame>>,
}

/// Runs `policy` in `env` once per seed for at most `horizon` steps. The environment fills the
/// grasp state of its observations (the previous action's gripper command).
pub fn evaluate<E: Env, P: Policy>(
    env: &mut E,
    policy: &mut P,
    seeds: &[u64],
    horizon: usize,
    keep_frames: bool,
) -> Result<Vec<Rollout>> {
    seeds
        .iter()
        .map(|&seed| rollout(env, policy, seed, horizon, keep_frames))
        .collect()
}

fn rollout<E: Env, P: Policy>(
    env: &mut E,
    policy: &mut P,
    seed: u64,
    horizon: usize,
    keep_frames: bool,
) -> Result<Rollout> {
    let env_error = |step: usize| {
        move |e: E::Error| LearnError::Env {
            seed,
            step,
            source: Box::new(e),
        }
    };
    let mut observation = env.reset(seed).map_err(env_error(0))?;
    policy.reset();
    let mut frames = keep_frames.then(|| vec![observation.image.clone()]);
    let mut success = false;
    let mut steps = 0;
    let mut actions = Vec::with_capacity(horizon);
    while steps < horizon && !success {
        let action = policy.act(&observation).map_err(|e| LearnError::Policy {
            seed,
            step: steps,
            source: Box::new(e),
        })?;
        let outcome = env.step(&action).map_err(env_error(steps))?;
        actions.push(action);
        steps += 1;
        success = outcome.success;
        observation = outcome.observation;
        if let Some(frames) = frames.as_mut() {
            frames.push(observation.image.clone());
        }
    }
    Ok(Rollout {
        seed,
        success,
        steps,
        subtasks: env.subtasks_done(),
        actions,
        frames,
    })
}
