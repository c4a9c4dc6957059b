//! The paper's experiment as one spec file.
//!
//! An [`ExperimentSpec`] (TOML, `configs/experiments/*.toml`) declares the datasets to collect
//! (robot demos in one variant, human demos in others, robot play across variants), the inverse
//! model, labeling, and the BC [`Method`]s to compare. [`ExperimentSpec::plan`] resolves it into
//! a typed [`Plan`] (every name and config checked before any work); [`run_experiment`] runs
//! every stage phase by phase ([`jobs::Phase`]), caching each in the experiment folder keyed by
//! its typed inputs, so an interrupted or extended experiment resumes instead of starting over,
//! and writes the report (tables computed from the rollout records). [`eval`] is the
//! evaluation with GIFs that the experiment and `handoff eval` share.
//!
//! ```no_run
//! use handoff_experiment::{run_experiment, ExperimentSpec};
//! # fn main() -> Result<(), Box<dyn std::error::Error>> {
//! let mut catalog = handoff_sim::Catalog::builtin()?;
//! let path = std::path::Path::new("configs/experiments/quick.toml");
//! let plan = ExperimentSpec::from_file(path)?.plan(path, &mut catalog)?;
//! let outcome = run_experiment(&plan, &catalog, std::path::Path::new("experiments/quick"))?;
//! println!("{}", handoff_experiment::report::terminal_text(&outcome.report));
//! # Ok(()) }
//! ```
#![deny(missing_docs)]

mod error;
pub mod eval;
pub mod jobs;
pub mod layout;
mod method;
mod pipeline;
mod progress;
pub mod rate;
pub mod recordings;
pub mod report;
mod spec;
pub mod stage;
mod true_labels;

pub use error::{ExperimentError, Result};
pub use layout::ExperimentDir;
pub use method::{Images, Method, Recipe, Source};
pub use pipeline::{run_experiment, Outcome};
pub use recordings::{run_recordings, RecordingsSpec};
pub use spec::{
    CollectAmount, Collection, DataKind, ExperimentSpec, NetworkSpec, Plan, TaskPlan, TaskSpec,
};
