//! Real recordings in, LeRobot out: the edge between handoff and the formats the field uses.
//!
//! - [`video::import_video`]: video files (H.264, HEVC, AV1, ... as phones, action cameras and
//!   webcams write them) or folders of numbered images from a forearm camera → a human-demo
//!   dataset, resampled to the dataset rate by timestamp, centre-cropped and area-resized to
//!   100 × 100, one episode per file or per entry of a cut list.
//! - [`lerobot::import_lerobot`]: a LeRobot v3.0 (or v2.1 / v2.0) dataset (video or image features, any camera
//!   count, vectors of any width) → a handoff dataset, through a [`Mapping`] file that names
//!   the wrist camera and how the action maps to handoff's action space.
//! - `robomimic::import_robomimic` (feature `robomimic`, on by default; needs the HDF5 C
//!   library): robomimic/robosuite HDF5 → a handoff robot dataset, 3- or 6-DoF.
//! - [`export::export_lerobot`]: a handoff dataset → LeRobot v3.0 with an mp4 video feature.
//!
//! Every importer returns an ordinary [`handoff_core::Dataset`], with
//! [`handoff_core::Provenance`] naming each episode's source file and time range; writing it is
//! the caller's (atomically, with [`handoff_core::Dataset::write_with_inputs`]). Decoding and
//! encoding run FFmpeg's programs ([`ffmpeg`]); nothing else needs them.
//!
//! ```
//! use handoff_import::resample::step_frames;
//! // A 30 fps recording at the paper's 5 Hz: every sixth frame becomes a step.
//! assert_eq!(step_frames(13, 30.0, 5.0), vec![0, 6, 12]);
//! ```
#![deny(missing_docs)]

mod error;
pub mod export;
pub mod ffmpeg;
pub mod lerobot;
pub mod mapping;
pub mod resample;
#[cfg(feature = "robomimic")]
pub mod robomimic;
mod table;
pub mod video;

pub use error::{ImportError, Result};
pub use mapping::Mapping;
