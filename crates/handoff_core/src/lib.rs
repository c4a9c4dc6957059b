//! Core data of handoff: typed frames, actions, observations and episodes, the on-disk
//! dataset format (LeRobot v3.0 with image features, plus handoff's own metadata), and
//! the [`Env`] and [`Policy`] traits that connect simulators, robots and trained policies.
//!
//! ```
//! use handoff_core::{Action, ActionSpace, Frame};
//! let frame = Frame::black(100, 100);
//! assert_eq!(frame.pixels().len(), 100 * 100 * 3);
//! let action = Action::position([0.5, -0.2, 0.0], 1.0);
//! assert_eq!(action.to_vec().len(), ActionSpace::Position.dim());
//! ```
#![deny(missing_docs)]

mod data;
mod error;
mod format;
pub mod hash;
pub mod media;
pub mod output;
pub mod seed;
mod traits;

pub use data::{
    grasp_state_from_previous, Action, ActionSpace, CameraInfo, Embodiment, Episode, EpisodeKind,
    Frame, Observation, Step, GRIPPER_CLOSE, GRIPPER_OPEN, IMAGE_SIZE,
};
pub use error::{CoreError, Result};
pub use format::{
    AfterSubtaskInfo, Dataset, DatasetInfo, EpisodeSource, Provenance, WriteMode, FORMAT_VERSION,
    IMAGE_KEY, TRUE_ACTION_KEY,
};
pub use traits::{Env, Policy, StepOutcome};
