//! The experiment spec file (TOML) and its validation against the task catalog.
use crate::error::{ExperimentError, Result};
use handoff_sim::Catalog;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// A BC method compared in the experiment (the paper's §5 and ablations of §5.3).
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Method {
    /// Robot demos only.
    Robot,
    /// Robot demos and robot play data.
    RobotPlay,
    /// Robot demos and masked human demos labeled by the inverse model (the paper's method).
    Ours,
    /// Ablation: inverse model and policy trained and run on unmasked images.
    NoMask,
    /// Ablation: masked images, but the policy is not conditioned on grasp state.
    NoGraspState,
    // The CycleGAN baseline (robot + human w/ CycleGAN) takes its place here: one more variant,
    // one more arm in `Method::datasets` and `Method::policy_overrides`.
}

impl Method {
    /// Every method, in the report's column order.
    pub const ALL: [Method; 5] = [
        Method::Robot,
        Method::RobotPlay,
        Method::Ours,
        Method::NoMask,
        Method::NoGraspState,
    ];

    /// The spec-file name of the method.
    pub fn key(self) -> &'static str {
        match self {
            Method::Robot => "robot",
            Method::RobotPlay => "robot_play",
            Method::Ours => "ours",
            Method::NoMask => "no_mask",
            Method::NoGraspState => "no_grasp_state",
        }
    }

    /// The column heading used in the report (the paper's names).
    pub fn label(self) -> &'static str {
        match self {
            Method::Robot => "robot",
            Method::RobotPlay => "robot + play",
            Method::Ours => "robot + human w/ mask (ours)",
            Method::NoMask => "robot + human, no mask",
            Method::NoGraspState => "robot + human w/ mask, no grasp state",
        }
    }

    /// Whether the method needs labeled human data, and from which inverse model (masked or not).
    pub fn human_labels(self) -> Option<bool> {
        match self {
            Method::Robot | Method::RobotPlay => None,
            Method::Ours | Method::NoGraspState => Some(true),
            Method::NoMask => Some(false),
        }
    }

    /// Whether the policy sees masked images.
    pub fn masked(self) -> bool {
        self != Method::NoMask
    }

    /// Whether the policy is conditioned on grasp state.
    pub fn grasp_state(self) -> bool {
        self != Method::NoGraspState
    }
}

/// Which network config to use and how long to train it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct NetworkSpec {
    /// The training config TOML, relative to the spec file.
    pub config: PathBuf,
    /// Training steps (overrides the config's).
    pub steps: Option<usize>,
}

/// One task of the experiment: what to collect and where to evaluate.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TaskSpec {
    /// Task name from the catalog.
    pub task: String,
    /// The one variant the robot demos are collected in.
    pub robot_variant: String,
    /// Number of robot demos.
    pub robot_demos: usize,
    /// Variants the human demos are collected in.
    pub human_variants: Vec<String>,
    /// Human demos per human variant.
    pub human_demos_per_variant: usize,
    /// Variants the robot play data covers.
    pub play_variants: Vec<String>,
    /// Steps of robot play.
    pub play_steps: usize,
    /// Variants the policies are evaluated in (default: the robot variant and the human variants).
    #[serde(default)]
    pub eval_variants: Vec<String>,
    /// Rollouts per variant.
    pub trials: usize,
}

impl TaskSpec {
    /// The evaluation variants, defaulted.
    pub fn eval_variants(&self) -> Vec<String> {
        if !self.eval_variants.is_empty() {
            return self.eval_variants.clone();
        }
        let mut v = vec![self.robot_variant.clone()];
        v.extend(
            self.human_variants
                .iter()
                .filter(|h| **h != self.robot_variant)
                .cloned(),
        );
        v
    }
}

/// The whole experiment file.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ExperimentSpec {
    /// A name for the experiment.
    pub name: String,
    /// Base seed of every stage.
    pub seed: u64,
    /// The methods to train and evaluate.
    pub methods: Vec<Method>,
    /// The inverse dynamics model.
    pub idm: NetworkSpec,
    /// The BC policies.
    pub bc: NetworkSpec,
    /// The tasks.
    pub tasks: Vec<TaskSpec>,
}

/// A spec resolved against its file's folder and checked against the catalog.
#[derive(Clone, Debug)]
pub struct Plan {
    /// The validated spec.
    pub spec: ExperimentSpec,
    /// The inverse-model config file, absolute.
    pub idm_config: PathBuf,
    /// The BC config file, absolute.
    pub bc_config: PathBuf,
}

impl ExperimentSpec {
    /// Parses a spec file.
    pub fn from_file(path: &Path) -> Result<ExperimentSpec> {
        let text = std::fs::read_to_string(path).map_err(|source| ExperimentError::Io {
            path: path.into(),
            source,
        })?;
        toml::from_str(&text).map_err(|e| ExperimentError::Spec {
            path: path.into(),
            reason: e.to_string(),
        })
    }

    /// Checks every name against the catalog and resolves config paths, before any work is done.
    pub fn plan(self, path: &Path, catalog: &Catalog) -> Result<Plan> {
        let bad = |reason: String| ExperimentError::Spec {
            path: path.into(),
            reason,
        };
        if self.methods.is_empty() || self.tasks.is_empty() {
            return Err(bad("`methods` and `tasks` must not be empty".into()));
        }
        for t in &self.tasks {
            let task = catalog
                .task(&t.task)
                .map_err(|e| bad(format!("tasks: {e}")))?;
            let known = task.variant_names();
            let all = std::iter::once(&t.robot_variant)
                .chain(&t.human_variants)
                .chain(&t.play_variants)
                .chain(&t.eval_variants);
            for v in all {
                if !known.contains(&v.as_str()) {
                    return Err(bad(format!(
                        "task {}: unknown variant {v:?}; known: {}",
                        t.task,
                        known.join(", ")
                    )));
                }
            }
            if t.robot_demos == 0
                || t.trials == 0
                || t.human_variants.is_empty()
                || t.human_demos_per_variant == 0
            {
                return Err(bad(format!("task {}: robot_demos, trials, human_variants and human_demos_per_variant must be non-zero", t.task)));
            }
            if self.methods.contains(&Method::RobotPlay)
                && (t.play_steps == 0 || t.play_variants.is_empty())
            {
                return Err(bad(format!(
                    "task {}: robot_play needs play_steps and play_variants",
                    t.task
                )));
            }
        }
        let base = path.parent().unwrap_or(Path::new("."));
        let resolve = |p: &Path, field: &str| -> Result<PathBuf> {
            let full = base.join(p);
            if !full.is_file() {
                return Err(bad(format!(
                    "{field}.config: no such file {}",
                    full.display()
                )));
            }
            Ok(full)
        };
        let idm_config = resolve(&self.idm.config, "idm")?;
        let bc_config = resolve(&self.bc.config, "bc")?;
        Ok(Plan {
            spec: self,
            idm_config,
            bc_config,
        })
    }
}
