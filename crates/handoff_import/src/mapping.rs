//! How a foreign dataset's vectors map to handoff's action space: the mapping file of
//! `handoff import lerobot`, and the same rules built in for robomimic.
//!
//! ```toml
//! camera = "observation.images.wrist"   # the eye-in-hand camera's feature key
//! embodiment = "robot"                  # robot | human
//! kind = "demo"                         # demo | play
//! task = "cube_grasping"                # default: each episode's own task string
//! variant = "lab"
//! fps = 5                               # rate to resample to
//! action_space = "position"             # position | position_rotation
//!
//! [action]
//! key = "action"              # or "observation.state" for absolute poses
//! form = "delta"              # delta: per-step moves, summed over a step; absolute: poses, differenced
//! position = [0, 1, 2]        # components holding x, y, z
//! rotation = [3, 4, 5]        # roll, pitch, yaw (position_rotation only)
//! unit_m = 1.0                # metres per source unit (delta form)
//! max_step_m = 0.02           # the move per step that handoff calls 1.0
//! max_step_rad = 0.1
//!
//! [gripper]
//! key = "action"
//! index = 6
//! range = [0.0, 1.0]          # values outside are an error
//! close_below = 0.5           # or close_above
//! ```
use crate::error::{ImportError, Result};
use crate::resample::wrap_angle;
use handoff_core::{Action, ActionSpace, Embodiment, EpisodeKind, GRIPPER_CLOSE, GRIPPER_OPEN};
use serde::Deserialize;
use std::ops::Range;
use std::path::Path;

/// The mapping file of `handoff import lerobot`.
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Mapping {
    /// Feature key of the eye-in-hand camera.
    pub camera: String,
    /// Who recorded it.
    #[serde(default = "robot")]
    pub embodiment: Embodiment,
    /// Demos or play.
    #[serde(default = "demo")]
    pub kind: EpisodeKind,
    /// Task name; each episode's own LeRobot task string when absent.
    pub task: Option<String>,
    /// Variant name recorded on every episode.
    #[serde(default = "real")]
    pub variant: String,
    /// Dataset rate in Hz to resample to.
    #[serde(default = "five")]
    pub fps: u32,
    /// The camera's vertical field of view, degrees (metadata only).
    #[serde(default = "fov")]
    pub fov_deg: f32,
    /// handoff action space.
    #[serde(default = "position")]
    pub action_space: ActionSpace,
    /// Where the arm motion is (required for robot data).
    pub action: Option<ActionRule>,
    /// Where the gripper command is (required for robot data).
    pub gripper: Option<GripperRule>,
}

fn robot() -> Embodiment {
    Embodiment::Robot
}
fn demo() -> EpisodeKind {
    EpisodeKind::Demo
}
fn real() -> String {
    "real".into()
}
fn five() -> u32 {
    5
}
fn fov() -> f32 {
    70.0
}
fn position() -> ActionSpace {
    ActionSpace::Position
}
fn action_key() -> String {
    "action".into()
}
fn one() -> f64 {
    1.0
}

/// Whether the source vector holds per-step moves or poses.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ActionForm {
    /// End-effector moves per source step; a handoff step sums the moves it spans.
    Delta,
    /// Absolute end-effector poses; a handoff step is the difference to the next step's pose.
    Absolute,
}

/// Where the arm's motion is and how it scales.
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ActionRule {
    /// Feature key of the vector.
    #[serde(default = "action_key")]
    pub key: String,
    /// Moves or poses.
    pub form: ActionForm,
    /// Components holding x, y, z.
    pub position: [usize; 3],
    /// Components holding roll, pitch, yaw (6-DoF only).
    pub rotation: Option<[usize; 3]>,
    /// Metres (or radians) per source unit.
    #[serde(default = "one")]
    pub unit_m: f64,
    /// The move per handoff step that handoff calls 1.0, metres.
    pub max_step_m: f64,
    /// The rotation per handoff step that handoff calls 1.0, radians.
    pub max_step_rad: Option<f64>,
}

/// Where the gripper command is and which values close it.
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GripperRule {
    /// Feature key of the vector.
    #[serde(default = "action_key")]
    pub key: String,
    /// Component holding the gripper.
    pub index: usize,
    /// The values the column may hold; anything else is an error.
    pub range: [f64; 2],
    /// Values above this close the gripper.
    pub close_above: Option<f64>,
    /// Values below this close the gripper.
    pub close_below: Option<f64>,
}

impl Mapping {
    /// Reads and checks a mapping file.
    pub fn read(path: &Path) -> Result<Mapping> {
        let text = std::fs::read_to_string(path).map_err(|e| ImportError::io(path, e))?;
        let mapping: Mapping = toml::from_str(&text).map_err(|source| ImportError::Toml {
            path: path.into(),
            source,
        })?;
        mapping.check(path)?;
        Ok(mapping)
    }

    fn check(&self, path: &Path) -> Result<()> {
        let bad = |key: &str, reason: &str| Err(ImportError::field(path, key, reason));
        if self.fps == 0 {
            return bad("fps", "must be at least 1");
        }
        if self.embodiment == Embodiment::Robot && (self.action.is_none() || self.gripper.is_none())
        {
            return bad(
                "action",
                "robot data needs both an [action] and a [gripper] table",
            );
        }
        if let Some(action) = &self.action {
            action.check(path, self.action_space)?;
        }
        if let Some(gripper) = &self.gripper {
            gripper.check(path)?;
        }
        Ok(())
    }
}

impl ActionRule {
    fn check(&self, path: &Path, space: ActionSpace) -> Result<()> {
        let bad = |key: &str, reason: &str| Err(ImportError::field(path, key, reason));
        if !(self.max_step_m.is_finite() && self.max_step_m > 0.0) {
            return bad("action.max_step_m", "must be a positive number of metres");
        }
        if !(self.unit_m.is_finite() && self.unit_m > 0.0) {
            return bad("action.unit_m", "must be positive");
        }
        match (space, self.rotation, self.max_step_rad) {
            (ActionSpace::PositionRotation, None, _) => bad(
                "action.rotation",
                "position_rotation needs the roll, pitch, yaw components",
            ),
            (ActionSpace::PositionRotation, Some(_), None) => bad(
                "action.max_step_rad",
                "position_rotation needs the rotation per step called 1.0",
            ),
            (ActionSpace::Position, Some(_), _) => bad(
                "action.rotation",
                "a position action space has no rotation: drop it or use position_rotation",
            ),
            _ => Ok(()),
        }
    }

    /// The components this rule reads.
    pub fn components(&self) -> Vec<usize> {
        let mut c = self.position.to_vec();
        c.extend(self.rotation.into_iter().flatten());
        c
    }
}

impl GripperRule {
    fn check(&self, path: &Path) -> Result<()> {
        let [lo, hi] = self.range;
        if !(lo.is_finite() && hi.is_finite() && lo < hi) {
            return Err(ImportError::field(
                path,
                "gripper.range",
                "needs two finite numbers, low then high",
            ));
        }
        match (self.close_above, self.close_below) {
            (Some(t), None) | (None, Some(t)) if t > lo && t < hi => Ok(()),
            (Some(_), None) | (None, Some(_)) => Err(ImportError::field(
                path,
                "gripper",
                "the close threshold lies outside the range",
            )),
            _ => Err(ImportError::field(
                path,
                "gripper",
                "give exactly one of close_above and close_below",
            )),
        }
    }

    fn closes(&self, value: f64) -> bool {
        match (self.close_above, self.close_below) {
            (Some(t), _) => value > t,
            (None, Some(t)) => value < t,
            (None, None) => unreachable!("checked when the mapping was read"),
        }
    }
}

/// One source episode's vectors, one row per source frame, for the rules to read.
pub(crate) struct SourceRows<'a> {
    /// The file or dataset, for messages.
    pub path: &'a Path,
    /// The episode index in the source.
    pub episode: usize,
    /// The action rule's vector per source frame.
    pub motion: &'a [Vec<f64>],
    /// The gripper rule's vector per source frame.
    pub gripper: &'a [Vec<f64>],
}

/// Converts the source rows into one action per handoff step (`spans[k]` = the source
/// frames step `k` covers); also returns how many components were clamped into [-1, 1].
pub(crate) fn convert(
    rows: &SourceRows,
    action: &ActionRule,
    gripper: &GripperRule,
    spans: &[Range<usize>],
) -> Result<(Vec<Action>, usize)> {
    let mut clamped = 0;
    let mut actions = Vec::with_capacity(spans.len());
    for span in spans {
        let motion = motion(rows, action, span.clone())?;
        let close = gripper_closes(rows, gripper, span.start)?;
        let mut values: Vec<f32> = motion.iter().map(|v| *v as f32).collect();
        values.push(if close { GRIPPER_CLOSE } else { GRIPPER_OPEN });
        clamped += values.iter().filter(|v| v.abs() > 1.0).count();
        let space = if action.rotation.is_some() {
            ActionSpace::PositionRotation
        } else {
            ActionSpace::Position
        };
        actions.push(Action::from_slice(space, &values)?.clamped());
    }
    Ok((actions, clamped))
}

/// The scaled motion of one handoff step: position then rotation components.
fn motion(rows: &SourceRows, rule: &ActionRule, span: Range<usize>) -> Result<Vec<f64>> {
    let components = rule.components();
    let last = rows.motion.len() - 1;
    let mut out = Vec::with_capacity(components.len());
    for (i, &c) in components.iter().enumerate() {
        let value = |frame: usize| component(rows, &rule.key, rows.motion, frame, c);
        let raw = match rule.form {
            ActionForm::Delta => span.clone().map(value).sum::<Result<f64>>()? * rule.unit_m,
            ActionForm::Absolute if i < 3 => value(span.end.min(last))? - value(span.start)?,
            ActionForm::Absolute => wrap_angle(value(span.end.min(last))? - value(span.start)?),
        };
        let unit = if i < 3 {
            rule.max_step_m
        } else {
            rule.max_step_rad.unwrap_or(1.0)
        };
        out.push(raw / unit);
    }
    Ok(out)
}

fn gripper_closes(rows: &SourceRows, rule: &GripperRule, frame: usize) -> Result<bool> {
    let value = component(rows, &rule.key, rows.gripper, frame, rule.index)?;
    let [lo, hi] = rule.range;
    if value < lo || value > hi {
        return Err(ImportError::Episode {
            path: rows.path.into(),
            episode: rows.episode,
            frame,
            key: format!("{}[{}]", rule.key, rule.index),
            reason: format!("gripper value {value} lies outside the mapping's range [{lo}, {hi}]"),
        });
    }
    Ok(rule.closes(value))
}

fn component(
    rows: &SourceRows,
    key: &str,
    vectors: &[Vec<f64>],
    frame: usize,
    c: usize,
) -> Result<f64> {
    let bad = |reason: String| ImportError::Episode {
        path: rows.path.into(),
        episode: rows.episode,
        frame,
        key: format!("{key}[{c}]"),
        reason,
    };
    let row = &vectors[frame];
    let value = *row
        .get(c)
        .ok_or_else(|| bad(format!("the vector has only {} components", row.len())))?;
    if !value.is_finite() {
        return Err(bad(format!("{value} is not a finite number")));
    }
    Ok(value)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rule(form: ActionForm) -> ActionRule {
        ActionRule {
            key: "action".into(),
            form,
            position: [0, 1, 2],
            rotation: None,
            unit_m: 1.0,
            max_step_m: 0.1,
            max_step_rad: None,
        }
    }

    fn gripper() -> GripperRule {
        GripperRule {
            key: "action".into(),
            index: 3,
            range: [0.0, 1.0],
            close_above: None,
            close_below: Some(0.5),
        }
    }

    #[test]
    fn deltas_add_up_over_a_step_and_scale_by_the_max_step() {
        let rows: Vec<Vec<f64>> = (0..4)
            .map(|t| vec![0.01, -0.02 * t as f64, 0.0, if t < 2 { 1.0 } else { 0.0 }])
            .collect();
        let src = SourceRows {
            path: Path::new("d"),
            episode: 0,
            motion: &rows,
            gripper: &rows,
        };
        let (actions, clamped) =
            convert(&src, &rule(ActionForm::Delta), &gripper(), &[0..2, 2..4]).unwrap();
        assert_eq!(clamped, 0);
        assert!((actions[0].delta_position[0] - 0.2).abs() < 1e-6);
        assert!((actions[1].delta_position[1] - (-0.02 * 5.0 / 0.1) as f32).abs() < 1e-6);
        assert_eq!(
            (actions[0].gripper, actions[1].gripper),
            (GRIPPER_OPEN, GRIPPER_CLOSE)
        );
    }

    #[test]
    fn absolute_poses_difference_to_the_next_step_and_clamp() {
        let rows: Vec<Vec<f64>> = [0.0, 0.05, 0.3]
            .iter()
            .map(|x| vec![*x, 0.0, 0.0, 1.0])
            .collect();
        let src = SourceRows {
            path: Path::new("d"),
            episode: 0,
            motion: &rows,
            gripper: &rows,
        };
        let (actions, clamped) = convert(
            &src,
            &rule(ActionForm::Absolute),
            &gripper(),
            &[0..1, 1..2, 2..3],
        )
        .unwrap();
        assert!((actions[0].delta_position[0] - 0.5).abs() < 1e-6);
        assert_eq!(actions[1].delta_position[0], 1.0, "2.5 clamped to 1");
        assert_eq!(
            actions[2].delta_position[0], 0.0,
            "the last step has no next pose"
        );
        assert_eq!(clamped, 1);
    }

    #[test]
    fn a_gripper_outside_its_range_names_episode_frame_and_key() {
        let rows = vec![vec![0.0, 0.0, 0.0, 1.0], vec![0.0, 0.0, 0.0, 7.0]];
        let src = SourceRows {
            path: Path::new("ds"),
            episode: 4,
            motion: &rows,
            gripper: &rows,
        };
        let err = convert(&src, &rule(ActionForm::Delta), &gripper(), &[0..1, 1..2])
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("episode 4, frame 1, `action[3]`") && err.contains("outside"),
            "{err}"
        );
    }

    #[test]
    fn mappings_refuse_missing_tables_and_bad_thresholds() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("m.toml");
        std::fs::write(&path, "camera = \"observation.images.wrist\"\n").unwrap();
        let err = Mapping::read(&path).unwrap_err().to_string();
        assert!(err.contains("m.toml") && err.contains("[gripper]"), "{err}");
        let full = "camera = \"c\"\n[action]\nform = \"delta\"\nposition = [0, 1, 2]\nmax_step_m = 0.02\n[gripper]\nindex = 6\nrange = [0.0, 1.0]\nclose_below = 2.0\n";
        std::fs::write(&path, full).unwrap();
        assert!(Mapping::read(&path)
            .unwrap_err()
            .to_string()
            .contains("outside the range"));
        std::fs::write(&path, full.replace("2.0", "0.5")).unwrap();
        let m = Mapping::read(&path).unwrap();
        assert_eq!(
            (m.fps, m.embodiment, m.action.unwrap().form),
            (5, Embodiment::Robot, ActionForm::Delta)
        );
    }
}
