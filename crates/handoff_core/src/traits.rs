//! The seams between simulators or robots ([`Env`]) and controllers ([`Policy`]).
use crate::data::{Action, ActionSpace, Observation};

/// What an environment returns after one control step.
#[derive(Clone, Debug)]
pub struct StepOutcome {
    /// The observation after the step.
    pub observation: Observation,
    /// Whether the task is solved now (judged from privileged state in simulation).
    pub success: bool,
}

/// An environment driven at a fixed control rate by end-effector deltas.
pub trait Env {
    /// The error type of this environment.
    type Error: std::error::Error + Send + Sync + 'static;

    /// The action space the environment accepts.
    fn action_space(&self) -> ActionSpace;

    /// Starts a new episode from `seed` and returns the first observation.
    fn reset(&mut self, seed: u64) -> Result<Observation, Self::Error>;

    /// Applies one action for one control period.
    fn step(&mut self, action: &Action) -> Result<StepOutcome, Self::Error>;

    /// Whether the task is solved in the current state.
    fn success(&self) -> bool;

    /// Whether each of the task's subtasks (a grasp inside a stacking task) has been done since
    /// the last reset, in the task's order; none by default.
    fn subtasks_done(&self) -> Vec<bool> {
        Vec::new()
    }
}

/// A controller that maps observations to actions.
pub trait Policy {
    /// The error type of this policy.
    type Error: std::error::Error + Send + Sync + 'static;

    /// Clears any per-episode state.
    fn reset(&mut self);

    /// Chooses the action for `observation`.
    fn act(&mut self, observation: &Observation) -> Result<Action, Self::Error>;
}
