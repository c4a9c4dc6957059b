//! Evaluation with GIFs: closed-loop rollouts of a trained policy in simulated variants, the
//! first success and the first failure of each variant kept as GIFs. The experiment's
//! evaluation stages and `handoff eval` both run [`rollouts`]; [`run_eval`] is the whole
//! command: it claims and marks the output folder and writes `rollouts.json`.
use crate::error::{ExperimentError, Result};
use crate::rate::Rate;
use crate::stage::write_json;
use handoff_core::output::{OutputKind, OutputLock};
use handoff_core::seed::{derive_seed, SeedStream};
use handoff_core::{Embodiment, Frame};
use handoff_learn::TrainedPolicy;
use handoff_sim::{Catalog, SimEnv};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// The rollout records of an evaluation folder.
pub const ROLLOUTS_FILE: &str = "rollouts.json";

/// Where and how often a policy is evaluated.
#[derive(Clone, Debug, PartialEq, Eq, Serialize)]
pub struct EvalSpec {
    /// Task name.
    pub task: String,
    /// Variants, in order.
    pub variants: Vec<String>,
    /// Rollouts per variant.
    pub trials: usize,
    /// Seed of the evaluation episodes.
    pub seed: u64,
}

impl EvalSpec {
    /// The episode seeds, the same in every variant.
    pub fn seeds(&self) -> Vec<u64> {
        (0..self.trials as u64)
            .map(|trial| derive_seed(self.seed, SeedStream::EvaluationTrial { trial }))
            .collect()
    }

    /// Checks the task, the variants and the number of trials against the catalog.
    pub fn validate(&self, catalog: &Catalog) -> Result<()> {
        let bad = |reason: String| ExperimentError::Eval {
            task: self.task.clone(),
            reason,
        };
        let task = catalog.task(&self.task)?;
        if self.trials == 0 {
            return Err(bad("trials must be at least 1".into()));
        }
        if self.variants.is_empty() {
            return Err(bad("no variants to evaluate in".into()));
        }
        let known = task.variant_names();
        if let Some(v) = self.variants.iter().find(|v| !known.contains(&v.as_str())) {
            let known = known.join(", ");
            return Err(bad(format!("unknown variant {v:?}; known: {known}")));
        }
        Ok(())
    }
}

/// One closed-loop rollout of a policy.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct PolicyRollout {
    /// Task name.
    pub task: String,
    /// Variant evaluated in.
    pub variant: String,
    /// Episode seed.
    pub seed: u64,
    /// Whether the task was solved.
    pub success: bool,
    /// Steps taken.
    pub steps: usize,
    /// Whether each of the task's subtasks (a grasp inside a stacking) was done, by name;
    /// empty for a task without subtasks.
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    pub subtasks: BTreeMap<String, bool>,
    /// A GIF of the rollout, relative to the folder the caller names, where one was kept.
    pub gif: Option<String>,
    /// Beside the GIF, a PNG of the actions the policy commanded at each step.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub action_trace: Option<String>,
}

/// Rolls out the policy of `run_dir` in every variant of `spec`, writing the first success and
/// the first failure of each variant as GIFs into `eval_dir` (named relative to `root`). The
/// variants run in parallel on the current rayon pool, each with its own copy of the policy;
/// the records come in the spec's order and are the same as one variant after another gives.
pub fn rollouts(
    catalog: &Catalog,
    spec: &EvalSpec,
    run_dir: &Path,
    eval_dir: &Path,
    root: &Path,
) -> Result<Vec<PolicyRollout>> {
    let task = catalog.task(&spec.task)?;
    let policy = TrainedPolicy::load(run_dir)?;
    for warning in check_policy_fits(spec, task, &policy, run_dir)? {
        eprintln!("warning: {warning}");
    }
    drop(policy);
    let per_variant: Vec<Vec<PolicyRollout>> = spec
        .variants
        .par_iter()
        .map(|variant| variant_rollouts(catalog, spec, variant, run_dir, eval_dir, root))
        .collect::<Result<_>>()?;
    Ok(per_variant.into_iter().flatten().collect())
}

/// The rollouts of one variant, with its own policy loaded from `run_dir`.
fn variant_rollouts(
    catalog: &Catalog,
    spec: &EvalSpec,
    variant: &str,
    run_dir: &Path,
    eval_dir: &Path,
    root: &Path,
) -> Result<Vec<PolicyRollout>> {
    let task = catalog.task(&spec.task)?;
    let mut policy = TrainedPolicy::load(run_dir)?;
    let names = task.action_space.names();
    let mut env = SimEnv::new(task, variant, Embodiment::Robot)?;
    let rolls = handoff_learn::evaluate(&mut env, &mut policy, &spec.seeds(), task.horizon, true)?;
    let mut kept = Kept::default();
    let mut records = Vec::with_capacity(rolls.len());
    for r in rolls {
        let (gif, action_trace) = match (&r.frames, kept.first(r.success)) {
            (Some(frames), true) => {
                let gif = write_gif(eval_dir, root, variant, &r, frames, task.control_hz)?;
                let trace = write_action_trace(eval_dir, root, variant, &r, &names)?;
                (Some(gif), Some(trace))
            }
            _ => (None, None),
        };
        records.push(PolicyRollout {
            task: spec.task.clone(),
            variant: variant.to_string(),
            seed: r.seed,
            success: r.success,
            steps: r.steps,
            subtasks: subtask_outcomes(&task.subtask_names(), &r.subtasks),
            gif,
            action_trace,
        });
    }
    Ok(records)
}

/// The subtasks of a rollout by name.
fn subtask_outcomes(names: &[&str], done: &[bool]) -> BTreeMap<String, bool> {
    names
        .iter()
        .zip(done)
        .map(|(n, d)| (n.to_string(), *d))
        .collect()
}

/// Refuses a policy whose action space is not the task's; returns warnings when the policy's
/// training data (where the run recorded it) holds no episode of the evaluated task, or was
/// recorded at another control rate than the task runs at.
fn check_policy_fits(
    spec: &EvalSpec,
    task: &handoff_sim::TaskSpec,
    policy: &TrainedPolicy,
    run_dir: &Path,
) -> Result<Vec<String>> {
    let action_space = task.action_space;
    let trained = policy.card().action_space;
    if trained != action_space {
        return Err(ExperimentError::Eval {
            task: spec.task.clone(),
            reason: format!(
                "the policy in {} acts in the {trained:?} action space, the task in {action_space:?}",
                run_dir.display()
            ),
        });
    }
    let mut warnings = Vec::new();
    if let Some(tasks) = policy.trained_tasks() {
        if !tasks.contains(&spec.task.as_str()) {
            warnings.push(format!(
                "the policy in {} was trained on {} data only, not on {}",
                run_dir.display(),
                tasks.join(", "),
                spec.task
            ));
        }
    }
    if let Some(hz) = policy.training_data().and_then(|t| t.control_hz()) {
        if hz != task.control_hz {
            warnings.push(format!(
                "the policy in {} was trained on {hz} Hz data, {} runs at {} Hz: each of its \
                 actions now lasts {:.0} ms instead of {:.0}",
                run_dir.display(),
                spec.task,
                task.control_hz,
                task.control_period_s() * 1e3,
                1e3 / hz as f32
            ));
        }
    }
    Ok(warnings)
}

/// Whether a success and a failure have been kept as GIFs yet.
#[derive(Default)]
struct Kept {
    success: bool,
    failure: bool,
}

impl Kept {
    /// Whether this is the first rollout with this outcome (and notes it).
    fn first(&mut self, success: bool) -> bool {
        let slot = if success {
            &mut self.success
        } else {
            &mut self.failure
        };
        !std::mem::replace(slot, true)
    }
}

/// The name a kept rollout's files start with: `<variant>_seed<seed>_<outcome>`.
fn kept_stem(variant: &str, r: &handoff_learn::Rollout) -> String {
    let outcome = if r.success { "success" } else { "failure" };
    format!("{variant}_seed{}_{outcome}", r.seed)
}

/// `path` relative to `root`, as the records name it.
fn relative(path: &Path, root: &Path) -> String {
    path.strip_prefix(root)
        .unwrap_or(path)
        .to_string_lossy()
        .to_string()
}

fn write_gif(
    eval_dir: &Path,
    root: &Path,
    variant: &str,
    r: &handoff_learn::Rollout,
    frames: &[Frame],
    fps: u32,
) -> Result<String> {
    let path = eval_dir.join(format!("{}.gif", kept_stem(variant, r)));
    handoff_core::media::write_gif(&path, frames, fps, 1)?;
    Ok(relative(&path, root))
}

/// `<stem>_actions.png`: one panel per action component (`names`), commanded value per step.
fn write_action_trace(
    eval_dir: &Path,
    root: &Path,
    variant: &str,
    r: &handoff_learn::Rollout,
    names: &[&str],
) -> Result<String> {
    let stem = kept_stem(variant, r);
    let path = eval_dir.join(format!("{stem}_actions.png"));
    let charts = handoff_learn::plot::action_trace_charts(&stem, &r.actions, names);
    handoff_learn::plot::write_png(&path, &charts)?;
    Ok(relative(&path, root))
}

/// Success per variant and over all variants.
#[derive(Clone, Debug, PartialEq)]
pub struct EvalSummary {
    /// Task name.
    pub task: String,
    /// One rate per variant, in the spec's order.
    pub variants: Vec<(String, Rate)>,
    /// Over every rollout.
    pub all: Rate,
    /// How often each subtask was done, over every rollout (by name).
    pub subtasks: Vec<(String, Rate)>,
}

impl EvalSummary {
    /// Rates of `records` per variant of `spec`.
    pub fn of(spec: &EvalSpec, records: &[PolicyRollout]) -> Self {
        let rate = |keep: &dyn Fn(&PolicyRollout) -> bool| {
            Rate::of(records.iter().filter(|r| keep(r)).map(|r| r.success))
        };
        EvalSummary {
            task: spec.task.clone(),
            variants: spec
                .variants
                .iter()
                .map(|v| (v.clone(), rate(&|r| r.variant == *v)))
                .collect(),
            all: rate(&|_| true),
            subtasks: subtask_rates(records.iter().map(|r| &r.subtasks)),
        }
    }

    /// The terminal table: one row per variant and one over all of them.
    pub fn text(&self) -> String {
        let mut s = format!("{} (success % ± s.e.)\n", self.task);
        let _ = writeln!(s, "{:<22}{:>16}", "variant", "policy");
        let all = ("all variants".to_string(), self.all);
        for (v, rate) in self.variants.iter().chain(std::iter::once(&all)) {
            let _ = writeln!(s, "{v:<22}{:>16}", rate.text());
        }
        for (name, rate) in &self.subtasks {
            let _ = writeln!(s, "{:<22}{:>16}", format!("subtask {name}"), rate.text());
        }
        s
    }
}

/// How often each subtask was done over rollouts' subtask outcomes, by subtask name.
pub fn subtask_rates<'a>(
    outcomes: impl Iterator<Item = &'a BTreeMap<String, bool>> + Clone,
) -> Vec<(String, Rate)> {
    let names: std::collections::BTreeSet<&String> =
        outcomes.clone().flat_map(|o| o.keys()).collect();
    names
        .into_iter()
        .map(|n| {
            let done = outcomes.clone().filter_map(|o| o.get(n).copied());
            (n.clone(), Rate::of(done))
        })
        .collect()
}

/// What [`run_eval`] wrote.
#[derive(Clone, Debug)]
pub struct EvalOutcome {
    /// The rollouts, also in `rollouts.json`.
    pub rollouts: Vec<PolicyRollout>,
    /// Their success rates.
    pub summary: EvalSummary,
    /// The `rollouts.json` written.
    pub rollouts_path: PathBuf,
}

/// `handoff eval`: validates `spec`, claims `out` (an [`OutputLock`], marked
/// [`OutputKind::Eval`]; earlier rollouts there are replaced only with `overwrite`), rolls out
/// the policy of `policy_dir` and writes `rollouts.json` and GIFs into `out`.
pub fn run_eval(
    catalog: &Catalog,
    spec: &EvalSpec,
    policy_dir: &Path,
    out: &Path,
    overwrite: bool,
) -> Result<EvalOutcome> {
    spec.validate(catalog)?;
    let _lock = OutputLock::acquire(out)?;
    prepare_eval_dir(out, policy_dir, overwrite)?;
    let rollouts = rollouts(catalog, spec, policy_dir, out, out)?;
    let rollouts_path = out.join(ROLLOUTS_FILE);
    write_json(&rollouts_path, &rollouts)?;
    Ok(EvalOutcome {
        summary: EvalSummary::of(spec, &rollouts),
        rollouts,
        rollouts_path,
    })
}

/// Makes `out` an empty or reusable evaluation folder, marked as one.
fn prepare_eval_dir(out: &Path, policy_dir: &Path, overwrite: bool) -> Result<()> {
    let (out_abs, policy_abs) = (absolute(out)?, absolute(policy_dir)?);
    if policy_abs.starts_with(&out_abs) {
        return Err(ExperimentError::EvalHoldsPolicy {
            out: out.into(),
            policy: policy_dir.into(),
        });
    }
    handoff_core::output::check_replaceable(out, OutputKind::Eval, &[])?;
    let io = |source| ExperimentError::Io {
        path: out.into(),
        source,
    };
    if out.join(ROLLOUTS_FILE).exists() {
        if !overwrite {
            return Err(ExperimentError::EvalExists { path: out.into() });
        }
        std::fs::remove_dir_all(out).map_err(io)?;
    }
    std::fs::create_dir_all(out).map_err(io)?;
    OutputKind::Eval.mark(out)?;
    Ok(())
}

/// `path` absolute, links resolved where it exists.
fn absolute(path: &Path) -> Result<PathBuf> {
    let io = |source| ExperimentError::Io {
        path: path.into(),
        source,
    };
    match path.canonicalize() {
        Ok(p) => Ok(p),
        Err(_) => std::path::absolute(path).map_err(io),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn spec(trials: usize, variants: &[&str]) -> EvalSpec {
        EvalSpec {
            task: "cube_grasping".into(),
            variants: variants.iter().map(|v| v.to_string()).collect(),
            trials,
            seed: 2,
        }
    }

    #[test]
    fn zero_trials_and_unknown_variants_are_refused() {
        let catalog = Catalog::builtin().unwrap();
        spec(1, &["white"]).validate(&catalog).unwrap();
        let e = spec(0, &["white"]).validate(&catalog).unwrap_err();
        assert!(e.to_string().contains("trials"), "{e}");
        let e = spec(1, &["purple"]).validate(&catalog).unwrap_err();
        assert!(e.to_string().contains("purple"), "{e}");
        assert!(spec(1, &[]).validate(&catalog).is_err());
        assert_eq!(spec(2, &["white"]).seeds(), [1_020_000, 1_020_001]);
    }

    #[test]
    fn a_second_evaluation_into_a_folder_needs_overwrite() {
        let tmp = tempfile::tempdir().unwrap();
        let (out, policy) = (tmp.path().join("eval"), tmp.path().join("run"));
        std::fs::create_dir_all(&policy).unwrap();
        prepare_eval_dir(&out, &policy, false).unwrap();
        assert_eq!(OutputKind::of(&out).unwrap(), Some(OutputKind::Eval));
        std::fs::write(out.join(ROLLOUTS_FILE), "[]").unwrap();
        std::fs::write(out.join("old.gif"), "").unwrap();
        let e = prepare_eval_dir(&out, &policy, false).unwrap_err();
        assert!(matches!(e, ExperimentError::EvalExists { .. }), "{e}");
        prepare_eval_dir(&out, &policy, true).unwrap();
        assert!(!out.join("old.gif").exists() && !out.join(ROLLOUTS_FILE).exists());
        let e = prepare_eval_dir(tmp.path(), &policy, true).unwrap_err();
        assert!(matches!(e, ExperimentError::EvalHoldsPolicy { .. }), "{e}");
        let unmarked = tmp.path().join("notes");
        std::fs::create_dir_all(&unmarked).unwrap();
        assert!(prepare_eval_dir(&unmarked, &policy, true).is_err());
    }

    #[test]
    fn the_summary_pools_every_variant() {
        let r = |variant: &str, success| PolicyRollout {
            task: "t".into(),
            variant: variant.into(),
            seed: 0,
            success,
            steps: 1,
            subtasks: BTreeMap::new(),
            gif: None,
            action_trace: None,
        };
        let records = [r("a", true), r("a", false), r("b", true), r("b", true)];
        let s = EvalSummary::of(&spec(2, &["a", "b"]), &records);
        assert_eq!(s.variants[0].1.mean_pct, 50.0);
        assert_eq!(s.all.mean_pct, 75.0);
        assert!(s.text().contains("all variants"), "{}", s.text());
    }
}
