//! Labeling human video with a trained inverse model, and measuring label quality where the
//! simulator's true actions exist.
//!
//! Every consecutive pair `(o_t, o_{t+1})` of an episode gets the prediction `a_t`. The last
//! frame has no successor: it gets a copy of the last prediction, so the labeled episode keeps
//! every frame. A one-frame episode has no pair: it is left out of the labeled dataset and
//! counted ([`Labeling::skipped_one_frame_episodes`]). Predictions are clamped
//! to [-1, 1] and kept continuous (the gripper too); the grasp state written into each
//! observation follows the paper's rule: the previous step's predicted gripper action binarized
//! to ±1 ([`handoff_core::grasp_state_from_previous`]). At t = 0 there is no previous step: the
//! first prediction stands in for it, so a video that begins holding something (a
//! task-generalization demo that starts after the grasp) begins closed, and one that begins
//! with the hand open begins open.
use crate::data::tensor_rows;
use crate::error::{LearnError, Result};
use crate::json::write_json;
use crate::nets::idm::InverseModel;
use crate::plot::{label_trace_charts, write_png};
use crate::policy::read_training_data;
use crate::preprocessing::Preprocessing;
use crate::run::{ModelCard, ModelKind};
use crate::run_dir::RunDir;
use crate::training_data::{InputDataset, TrainingData};
use crate::weights::load_weights;
use burn::prelude::*;
use handoff_core::{
    grasp_state_from_previous, Action, ActionSpace, Dataset, Embodiment, Episode, Frame,
};
use handoff_vision::MaskSpec;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// Pairs per inference batch.
const LABEL_BATCH: usize = 64;
/// Translation commands at least this large count for sign agreement.
pub const SIGN_THRESHOLD: f32 = 0.2;

/// A trained inverse model with its mask, ready to label.
pub struct Labeler {
    model: InverseModel,
    card: ModelCard,
    preprocessing: Preprocessing,
    device: Device,
}

impl Labeler {
    /// Loads the inverse model of a run folder (`model.toml` + `model.safetensors`).
    pub fn load(run_dir: &Path) -> Result<Self> {
        let run = RunDir::new(run_dir);
        let card = ModelCard::read(run_dir, ModelKind::InverseModel)?;
        let preprocessing = card.preprocessing(&run.model_card())?;
        let network = card
            .inverse_model
            .clone()
            .ok_or_else(|| LearnError::MissingRunFile {
                run: run_dir.to_path_buf(),
                file: "model.toml: [inverse_model]".into(),
            })?;
        let device = crate::inference_device();
        let model = load_weights(network.init(&device), &run.weights())?;
        Ok(Labeler {
            model,
            card,
            preprocessing,
            device,
        })
    }

    /// The mask this model was trained with.
    pub fn mask(&self) -> MaskSpec {
        self.card.mask
    }

    /// The preprocessing applied to every pair.
    pub fn preprocessing(&self) -> &Preprocessing {
        &self.preprocessing
    }

    /// Predicts the action between each pair of frames (clamped to [-1, 1]).
    pub fn predict(&self, pairs: &[(&Frame, &Frame)]) -> Result<Vec<Action>> {
        let mut actions = Vec::with_capacity(pairs.len());
        for chunk in pairs.chunks(LABEL_BATCH) {
            let input = self.preprocessing.pairs(chunk, &self.device); // [batch, 6, h, w]
            for row in tensor_rows(self.model.forward(input))? {
                let clamped: Vec<f32> = row.iter().map(|v| v.clamp(-1.0, 1.0)).collect();
                actions.push(Action::from_slice(self.card.action_space, &clamped)?);
            }
        }
        Ok(actions)
    }

    fn label_episode(&self, episode: &Episode) -> Result<Episode> {
        let pairs: Vec<_> = episode
            .steps
            .windows(2)
            .map(|w| (&w[0].observation.image, &w[1].observation.image))
            .collect();
        let mut labels = self.predict(&pairs)?;
        if let Some(last) = labels.last().copied() {
            labels.push(last);
        }
        let grasp = grasp_states(&labels);
        let mut out = episode.clone();
        for (t, step) in out.steps.iter_mut().enumerate() {
            step.action = labels.get(t).copied();
            step.observation.grasp_state =
                grasp.get(t).copied().unwrap_or(handoff_core::GRIPPER_OPEN);
        }
        Ok(out)
    }
}

/// The revision of the rule [`grasp_states`] follows, for caches keyed on what labeling does:
/// 1, open at t = 0; 2, the first label's own at t = 0.
pub const GRASP_STATE_RULE: u32 = 2;

/// The grasp state of every step from the labels: `s_t = sign(a_{t-1}.gripper)`, and
/// `s_0 = sign(a_0.gripper)` (see the module documentation).
pub fn grasp_states(labels: &[Action]) -> Vec<f32> {
    (0..labels.len())
        .map(|t| grasp_state_from_previous(labels.get(t.saturating_sub(1))))
        .collect()
}

/// What [`label`] produces.
#[derive(Clone, Debug, PartialEq)]
pub struct Labeling {
    /// The labeled episodes (one-frame episodes left out).
    pub labeled: Dataset,
    /// Label quality, where the episodes carry true actions.
    pub report: Option<LabelReport>,
    /// One-frame episodes left out (they have no pair to label).
    pub skipped_one_frame_episodes: usize,
}

/// Labels every episode of `human` with the inverse model of `run_dir`; also measures label
/// quality when the episodes carry true actions. Refuses robot data (a robot embodiment, or
/// any recorded action), data of another action space, and videos at another rate than the
/// model's training data.
pub fn label(run_dir: &Path, human: &Dataset) -> Result<Labeling> {
    check_human(human)?;
    check_rate(
        run_dir,
        read_training_data(&RunDir::new(run_dir))?.as_ref(),
        human,
    )?;
    label_with(&Labeler::load(run_dir)?, human)
}

/// Refuses `data` when the inverse model of `run_dir` was trained at another control rate (runs
/// that predate the record of it pass).
fn check_rate(run_dir: &Path, trained_on: Option<&TrainingData>, data: &Dataset) -> Result<()> {
    match trained_on.and_then(TrainingData::control_hz) {
        Some(model_hz) if model_hz != data.info.fps => Err(LearnError::LabelRate {
            run: run_dir.to_path_buf(),
            model_hz,
            data_hz: data.info.fps,
        }),
        _ => Ok(()),
    }
}

/// What [`check_inverse_model`] measures.
#[derive(Clone, Debug, PartialEq)]
pub struct IdmCheck {
    /// The dataset with the model's labels as actions and its recorded actions as true ones.
    pub labeled: Dataset,
    /// The labels against the recorded actions (none when no episode has a pair of frames).
    pub report: Option<LabelReport>,
    /// How many of the dataset's episodes the model trained on: all when the run's
    /// `training_data.json` names its folder, else those whose frames match a training episode
    /// (a copied or renamed dataset, or part of one). The numbers then say, for those episodes,
    /// how well the model fit them, not how well it labels what it has not seen.
    pub seen_episodes: usize,
    /// The dataset's number of episodes.
    pub episodes: usize,
    /// The tasks the model trained on, where they do not include the dataset's task (none when
    /// they do, or when the run predates `training_data.json`).
    pub other_tasks: Option<Vec<String>>,
}

/// Measures the inverse model of `run_dir` against the actions a dataset recorded (robot demos,
/// held-out play, a real robot's logs): the report [`label`] gives where the simulator's true
/// actions exist, with the recorded actions as the truth. On real data it is the one measure of
/// label quality there is; in the simulator, set beside the report on the person's videos, it
/// tells what the model cannot see in an image from what differs between robot and person.
/// Refuses a dataset with a step (other than an episode's last) that recorded no action.
pub fn check_inverse_model(run_dir: &Path, recorded: InputDataset) -> Result<IdmCheck> {
    let trained_on = read_training_data(&RunDir::new(run_dir))?;
    check_rate(run_dir, trained_on.as_ref(), &recorded.dataset)?;
    let seen_episodes = trained_on
        .as_ref()
        .map_or(0, |t| t.seen_episodes(&recorded));
    let episodes = recorded.dataset.episodes.len();
    let truth = recorded_as_truth(recorded.dataset)?;
    let labeler = Labeler::load(run_dir)?;
    let Labeling {
        labeled, report, ..
    } = label_with(&labeler, &truth)?;
    let task = labeled.info.task.as_str();
    let other_tasks = trained_on
        .as_ref()
        .map(|t| t.tasks())
        .filter(|tasks| !tasks.contains(&task))
        .map(|tasks| tasks.into_iter().map(String::from).collect());
    Ok(IdmCheck {
        labeled,
        report,
        seen_episodes,
        episodes,
        other_tasks,
    })
}

/// `data` with its recorded actions moved into its true actions, no action left to label over.
fn recorded_as_truth(mut truth: Dataset) -> Result<Dataset> {
    for (e, episode) in truth.episodes.iter_mut().enumerate() {
        let last = episode.steps.len().saturating_sub(1);
        for (t, step) in episode.steps.iter_mut().enumerate() {
            match step.action.take() {
                Some(action) => step.true_action = Some(action),
                None if t == last => {}
                None => {
                    return Err(LearnError::Data {
                        dataset: 0,
                        episode: e,
                        step: t,
                        reason: "no recorded action to check the inverse model against (human \
                                 video is measured by `label` where it carries true actions)"
                            .into(),
                    })
                }
            }
        }
    }
    Ok(truth)
}

/// Labels every episode of `data` (of the model's action space) and measures the labels where
/// true actions exist.
fn label_with(labeler: &Labeler, human: &Dataset) -> Result<Labeling> {
    if human.info.action_space != labeler.card.action_space {
        let reason = format!(
            "dataset has {:?}, the inverse model predicts {:?}",
            human.info.action_space, labeler.card.action_space
        );
        return Err(LearnError::Data {
            dataset: 0,
            episode: 0,
            step: 0,
            reason,
        });
    }
    let (labelable, one_frame): (Vec<&Episode>, Vec<&Episode>) =
        human.episodes.iter().partition(|e| e.steps.len() >= 2);
    let episodes = labelable
        .into_iter()
        .map(|e| labeler.label_episode(e))
        .collect::<Result<Vec<_>>>()?;
    let labeled = Dataset {
        info: human.info.clone(),
        episodes,
    };
    let skipped = one_frame.len();
    let report = LabelReport::measure(&labeled).map(|r| LabelReport {
        skipped_one_frame_episodes: skipped,
        ..r
    });
    Ok(Labeling {
        labeled,
        report,
        skipped_one_frame_episodes: skipped,
    })
}

/// Refuses a dataset recorded by a robot or carrying robot actions.
fn check_human(data: &Dataset) -> Result<()> {
    if data.info.embodiment == Embodiment::Robot {
        return Err(LearnError::NotHumanData {
            reason: "its metadata says a robot recorded it".into(),
        });
    }
    let with_action = data.episodes.iter().enumerate().find_map(|(e, ep)| {
        let t = ep.steps.iter().position(|s| s.action.is_some())?;
        Some((e, t))
    });
    match with_action {
        Some((e, t)) => Err(LearnError::NotHumanData {
            reason: format!("episode {e}, step {t} has a recorded `action`"),
        }),
        None => Ok(()),
    }
}

/// Sign agreement of one translation axis.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct AxisAgreement {
    /// Axis name (`delta_x`, ...).
    pub axis: String,
    /// Fraction of counted steps whose predicted sign matches the true one (none if no steps).
    pub agreement: Option<f32>,
    /// Steps whose true command has magnitude ≥ [`SIGN_THRESHOLD`].
    pub steps: usize,
    /// Least-squares slope of the predicted on the true command over every labeled pair: 1 when
    /// the labels keep the true magnitudes, below 1 when they shrink them (sign agreement alone
    /// hides that). None when the true command never varies (absent in older reports).
    #[serde(default)]
    pub slope: Option<f32>,
}

/// Label quality against the simulator's true actions (`label_report.json`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct LabelReport {
    /// Episodes measured.
    pub episodes: usize,
    /// Labeled pairs with a true action (the repeated last label is not counted).
    pub steps: usize,
    /// Action component names.
    pub dims: Vec<String>,
    /// Mean absolute error of each component.
    pub l1_per_dim: Vec<f32>,
    /// Mean of `l1_per_dim`.
    pub mean_l1: f32,
    /// Fraction of steps whose gripper sign matches the true command.
    pub gripper_accuracy: f32,
    /// Sign agreement of each translation axis on steps with a large true command.
    pub sign_agreement: Vec<AxisAgreement>,
    /// Gripper accuracy per environment variant, in name order (absent in older reports).
    #[serde(default)]
    pub by_variant: Vec<VariantAccuracy>,
    /// How many steps after the true first close the labels first close, averaged over episodes
    /// where both close (positive: the labels lag; none when no episode closes).
    #[serde(default)]
    pub mean_close_lag_steps: Option<f32>,
    /// One-frame episodes of the human data, left unlabeled and out of the report.
    #[serde(default)]
    pub skipped_one_frame_episodes: usize,
}

/// Gripper accuracy over the episodes of one variant.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct VariantAccuracy {
    /// Variant name.
    pub variant: String,
    /// Labeled pairs counted.
    pub steps: usize,
    /// Fraction of them whose gripper sign matches the true command.
    pub gripper_accuracy: f32,
}

impl LabelReport {
    /// Compares `action` with `true_action` over every labeled pair; none without true actions.
    pub fn measure(labeled: &Dataset) -> Option<Self> {
        let space = labeled.info.action_space;
        let pairs: Vec<(Vec<f32>, Vec<f32>)> = labeled
            .episodes
            .iter()
            .flat_map(|e| e.steps.iter().take(e.steps.len().saturating_sub(1)))
            .filter_map(|s| Some((s.action?.to_vec(), s.true_action?.to_vec())))
            .collect();
        if pairs.is_empty() {
            return None;
        }
        let dim = space.dim();
        let n = pairs.len() as f32;
        let l1_per_dim: Vec<f32> = (0..dim)
            .map(|d| pairs.iter().map(|(p, t)| (p[d] - t[d]).abs()).sum::<f32>() / n)
            .collect();
        let gripper_ok: usize = labeled.episodes.iter().map(|e| gripper_hits(e).0).sum();
        Some(LabelReport {
            episodes: labeled.episodes.len(),
            steps: pairs.len(),
            dims: space.names().iter().map(|s| s.to_string()).collect(),
            mean_l1: l1_per_dim.iter().sum::<f32>() / dim as f32,
            l1_per_dim,
            gripper_accuracy: gripper_ok as f32 / n,
            sign_agreement: (0..3).map(|d| axis_agreement(space, d, &pairs)).collect(),
            by_variant: by_variant(&labeled.episodes),
            mean_close_lag_steps: mean_close_lag(&labeled.episodes),
            skipped_one_frame_episodes: 0,
        })
    }
}

/// (Gripper signs that match, pairs judged) over the labeled pairs of an episode that have a true
/// action (the repeated last label is not judged).
fn gripper_hits(e: &Episode) -> (usize, usize) {
    let counted = e.steps.iter().take(e.steps.len().saturating_sub(1));
    let judged: Vec<bool> = counted
        .filter_map(|s| Some(s.action?.closes() == s.true_action?.closes()))
        .collect();
    (judged.iter().filter(|ok| **ok).count(), judged.len())
}

fn by_variant(episodes: &[Episode]) -> Vec<VariantAccuracy> {
    let mut totals: std::collections::BTreeMap<&str, (usize, usize)> = Default::default();
    for e in episodes {
        let (ok, n) = gripper_hits(e);
        let t = totals.entry(e.variant.as_str()).or_default();
        (t.0, t.1) = (t.0 + ok, t.1 + n);
    }
    totals
        .into_iter()
        .filter(|(_, (_, n))| *n > 0)
        .map(|(v, (ok, n))| VariantAccuracy {
            variant: v.to_string(),
            steps: n,
            gripper_accuracy: ok as f32 / n as f32,
        })
        .collect()
}

/// Mean over episodes of (first labeled close − first true close), in steps.
fn mean_close_lag(episodes: &[Episode]) -> Option<f32> {
    let first = |e: &Episode, truth: bool| {
        e.steps
            .iter()
            .position(|s| if truth { s.true_action } else { s.action }.is_some_and(|a| a.closes()))
    };
    let lags: Vec<f32> = episodes
        .iter()
        .filter_map(|e| Some(first(e, false)? as f32 - first(e, true)? as f32))
        .collect();
    (!lags.is_empty()).then(|| lags.iter().sum::<f32>() / lags.len() as f32)
}

fn axis_agreement(space: ActionSpace, d: usize, pairs: &[(Vec<f32>, Vec<f32>)]) -> AxisAgreement {
    let counted: Vec<_> = pairs
        .iter()
        .filter(|(_, t)| t[d].abs() >= SIGN_THRESHOLD)
        .collect();
    let agree = counted
        .iter()
        .filter(|(p, t)| p[d].signum() == t[d].signum())
        .count();
    AxisAgreement {
        axis: space.names()[d].to_string(),
        agreement: (!counted.is_empty()).then(|| agree as f32 / counted.len() as f32),
        steps: counted.len(),
        slope: slope(pairs.iter().map(|(p, t)| (t[d] as f64, p[d] as f64))),
    }
}

/// Least-squares slope of `y` on `x` over `(x, y)` points; none when `x` does not vary.
fn slope(points: impl Iterator<Item = (f64, f64)> + Clone) -> Option<f32> {
    let n = points.clone().count() as f64;
    let (mx, my) = points
        .clone()
        .fold((0.0, 0.0), |(a, b), (x, y)| (a + x / n, b + y / n));
    let (sxy, sxx) = points.fold((0.0, 0.0), |(sxy, sxx), (x, y)| {
        (sxy + (x - mx) * (y - my), sxx + (x - mx) * (x - mx))
    });
    (sxx > 1e-12).then(|| (sxy / sxx) as f32)
}

/// Episodes drawn in trace plots.
const TRACE_EPISODES: usize = 3;

/// The files [`write_label_report`] writes into a folder: the one place that names them.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct LabelReportFiles {
    dir: PathBuf,
}

impl LabelReportFiles {
    /// The label-report files of `dir`.
    pub fn new(dir: impl Into<PathBuf>) -> Self {
        LabelReportFiles { dir: dir.into() }
    }

    /// `label_report.json`: the [`LabelReport`].
    pub fn report(&self) -> PathBuf {
        self.dir.join("label_report.json")
    }

    /// `label_traces_<episode>.png`: predicted against true actions of one episode.
    pub fn traces(&self, episode: usize) -> PathBuf {
        self.dir.join(format!("label_traces_{episode}.png"))
    }
}

/// Writes `label_report.json` and, for the first few episodes with true actions,
/// `label_traces_<episode>.png`: one panel per action component, prediction red, truth blue.
pub fn write_label_report(
    dir: &Path,
    report: &LabelReport,
    labeled: &Dataset,
) -> Result<Vec<PathBuf>> {
    std::fs::create_dir_all(dir).map_err(|e| LearnError::io(dir, e))?;
    let files = LabelReportFiles::new(dir);
    let json = files.report();
    write_json(&json, report)?;
    let mut written = vec![json];
    let with_truth = labeled
        .episodes
        .iter()
        .enumerate()
        .filter(|(_, e)| e.steps.iter().any(|s| s.true_action.is_some()));
    for (index, episode) in with_truth.take(TRACE_EPISODES) {
        let path = files.traces(index);
        let names = labeled.info.action_space.names();
        write_png(&path, &label_trace_charts(index, episode, &names))?;
        written.push(path);
    }
    Ok(written)
}

#[cfg(test)]
mod tests {
    use super::*;
    use handoff_core::{Observation, Step};

    #[test]
    fn slope_of_labels_on_truth_has_the_known_answer() {
        // Labels at 0.8 × the truth plus a constant: slope 0.8 whatever the offset.
        let pts = [(-1.0, -0.7), (0.0, 0.1), (0.5, 0.5), (1.0, 0.9)];
        let got = slope(pts.iter().copied()).unwrap();
        assert!((got - 0.8).abs() < 1e-6, "{got}");
        // y = 2x - 1 exactly.
        let got = slope([(0.0, -1.0), (1.0, 1.0), (3.0, 5.0)].into_iter()).unwrap();
        assert!((got - 2.0).abs() < 1e-6, "{got}");
        assert_eq!(slope([(0.3, 1.0), (0.3, -1.0)].into_iter()), None);
        assert_eq!(slope(std::iter::empty()), None);
    }

    #[test]
    fn grasp_state_is_previous_predicted_gripper_binarized() {
        let a = |g: f32| Action::position([0.0; 3], g);
        let labels = [a(0.9), a(-0.3), a(-0.8), a(0.1), a(0.4)];
        assert_eq!(grasp_states(&labels), vec![1.0, 1.0, -1.0, -1.0, 1.0]);
        assert!(grasp_states(&[]).is_empty());
        // A video that begins holding the object (its first label closes) begins closed.
        let holding = [a(-0.7), a(-0.6), a(0.5), a(0.8)];
        assert_eq!(grasp_states(&holding), vec![-1.0, -1.0, -1.0, 1.0]);
    }

    /// An episode whose labels and truths close at the given steps (open before).
    fn episode(variant: &str, len: usize, label_close: usize, true_close: usize) -> Episode {
        let a = |closed: bool| Action::position([0.0; 3], if closed { -1.0 } else { 1.0 });
        let steps = (0..len)
            .map(|t| Step {
                observation: Observation {
                    image: Frame::black(4, 4),
                    grasp_state: 1.0,
                },
                action: Some(a(t >= label_close)),
                true_action: Some(a(t >= true_close)),
            })
            .collect();
        Episode {
            task: "t".into(),
            variant: variant.into(),
            steps,
            success: None,
        }
    }

    #[test]
    fn close_lag_and_per_variant_accuracy() {
        let episodes = vec![
            episode("b", 6, 4, 2),
            episode("a", 6, 2, 2),
            episode("a", 6, 3, 2),
        ];
        assert_eq!(mean_close_lag(&episodes), Some(1.0));
        let v = by_variant(&episodes);
        assert_eq!(
            v.iter().map(|v| v.variant.as_str()).collect::<Vec<_>>(),
            ["a", "b"]
        );
        assert_eq!((v[0].steps, v[1].steps), (10, 5));
        assert!(
            (v[0].gripper_accuracy - 0.9).abs() < 1e-6
                && (v[1].gripper_accuracy - 0.6).abs() < 1e-6
        );
        assert_eq!(mean_close_lag(&[episode("a", 3, 9, 9)]), None);
    }
}
