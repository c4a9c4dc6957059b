//! Typed data: frames, actions, observations, steps and episodes.
use crate::error::{CoreError, Result};
use crate::hash::{fnv1a_extend, FNV1A_START};
use serde::{Deserialize, Serialize};

/// Side of the square eye-in-hand image, in pixels (the paper's 100×100).
pub const IMAGE_SIZE: u32 = 100;
/// Gripper command that closes the gripper.
pub const GRIPPER_CLOSE: f32 = -1.0;
/// Gripper command that opens the gripper.
pub const GRIPPER_OPEN: f32 = 1.0;

/// An RGB image, row-major, 3 bytes a pixel (height × width × channels).
#[derive(Clone, PartialEq, Eq)]
pub struct Frame {
    width: u32,
    height: u32,
    pixels: Vec<u8>,
}

impl std::fmt::Debug for Frame {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "Frame({}x{})", self.width, self.height)
    }
}

impl Frame {
    /// Wraps RGB bytes; fails when `pixels` is not `width * height * 3` long.
    pub fn new(width: u32, height: u32, pixels: Vec<u8>) -> Result<Self> {
        let expected = width as usize * height as usize * 3;
        if pixels.len() != expected {
            return Err(CoreError::invalid(
                "frame",
                format!(
                    "{width}x{height} RGB needs {expected} bytes, got {}",
                    pixels.len()
                ),
            ));
        }
        Ok(Frame {
            width,
            height,
            pixels,
        })
    }

    /// An all-black frame.
    pub fn black(width: u32, height: u32) -> Self {
        Frame {
            width,
            height,
            pixels: vec![0; width as usize * height as usize * 3],
        }
    }

    /// Width in pixels.
    pub fn width(&self) -> u32 {
        self.width
    }

    /// Height in pixels.
    pub fn height(&self) -> u32 {
        self.height
    }

    /// The RGB bytes, row-major.
    pub fn pixels(&self) -> &[u8] {
        &self.pixels
    }

    /// The RGB bytes, mutable.
    pub fn pixels_mut(&mut self) -> &mut [u8] {
        &mut self.pixels
    }

    /// The pixel at column `x`, row `y`.
    pub fn get(&self, x: u32, y: u32) -> [u8; 3] {
        let i = (y as usize * self.width as usize + x as usize) * 3;
        [self.pixels[i], self.pixels[i + 1], self.pixels[i + 2]]
    }

    /// Sets the pixel at column `x`, row `y`.
    pub fn set(&mut self, x: u32, y: u32, rgb: [u8; 3]) {
        let i = (y as usize * self.width as usize + x as usize) * 3;
        self.pixels[i..i + 3].copy_from_slice(&rgb);
    }

    /// Encodes the frame as PNG bytes (fast compression: datasets hold many small frames).
    pub fn to_png(&self) -> Result<Vec<u8>> {
        use image::codecs::png::{CompressionType, FilterType, PngEncoder};
        use image::ImageEncoder;
        let mut out = Vec::with_capacity(self.pixels.len() / 2);
        PngEncoder::new_with_quality(&mut out, CompressionType::Fast, FilterType::Sub)
            .write_image(
                &self.pixels,
                self.width,
                self.height,
                image::ExtendedColorType::Rgb8,
            )
            .map_err(|source| CoreError::Image {
                what: "encoding frame".into(),
                source,
            })?;
        Ok(out)
    }

    /// Decodes PNG (or any format `image` reads) bytes into an RGB frame.
    pub fn from_png(bytes: &[u8]) -> Result<Self> {
        let img = image::load_from_memory(bytes)
            .map_err(|source| CoreError::Image {
                what: "decoding frame".into(),
                source,
            })?
            .into_rgb8();
        let (width, height) = img.dimensions();
        Frame::new(width, height, img.into_raw())
    }
}

/// Which action space a task uses.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ActionSpace {
    /// 3-DoF delta position plus a gripper command (4 numbers).
    Position,
    /// 3-DoF delta position, 3-DoF extrinsic-Euler delta rotation, plus a gripper command (7 numbers).
    PositionRotation,
}

impl ActionSpace {
    /// Number of action components, gripper included.
    pub fn dim(self) -> usize {
        match self {
            ActionSpace::Position => 4,
            ActionSpace::PositionRotation => 7,
        }
    }

    /// Names of the components, in storage order.
    pub fn names(self) -> Vec<&'static str> {
        match self {
            ActionSpace::Position => vec!["delta_x", "delta_y", "delta_z", "gripper"],
            ActionSpace::PositionRotation => {
                vec![
                    "delta_x",
                    "delta_y",
                    "delta_z",
                    "delta_roll",
                    "delta_pitch",
                    "delta_yaw",
                    "gripper",
                ]
            }
        }
    }
}

/// One commanded action. Every component lies in [-1, 1]; the gripper is -1 (close) or +1 (open)
/// when commanded, and a real number in [-1, 1] when predicted by a network.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Action {
    /// End-effector position change, in units of the task's maximum step per axis.
    pub delta_position: [f32; 3],
    /// Extrinsic-Euler rotation change (roll, pitch, yaw), for 6-DoF tasks only.
    pub delta_rotation: Option<[f32; 3]>,
    /// Gripper command: -1 close, +1 open.
    pub gripper: f32,
}

impl Action {
    /// A 3-DoF action.
    pub fn position(delta_position: [f32; 3], gripper: f32) -> Self {
        Action {
            delta_position,
            delta_rotation: None,
            gripper,
        }
    }

    /// The action space this action belongs to.
    pub fn space(&self) -> ActionSpace {
        match self.delta_rotation {
            None => ActionSpace::Position,
            Some(_) => ActionSpace::PositionRotation,
        }
    }

    /// The components in storage order (see [`ActionSpace::names`]).
    pub fn to_vec(&self) -> Vec<f32> {
        let mut v = self.delta_position.to_vec();
        if let Some(r) = self.delta_rotation {
            v.extend_from_slice(&r);
        }
        v.push(self.gripper);
        v
    }

    /// Rebuilds an action from its components; fails on a wrong length or a non-finite value.
    pub fn from_slice(space: ActionSpace, values: &[f32]) -> Result<Self> {
        if values.len() != space.dim() {
            return Err(CoreError::invalid(
                "action",
                format!(
                    "{space:?} needs {} values, got {}",
                    space.dim(),
                    values.len()
                ),
            ));
        }
        if let Some(bad) = values.iter().find(|v| !v.is_finite()) {
            return Err(CoreError::invalid(
                "action",
                format!("non-finite component {bad}"),
            ));
        }
        let delta_position = [values[0], values[1], values[2]];
        let delta_rotation = match space {
            ActionSpace::Position => None,
            ActionSpace::PositionRotation => Some([values[3], values[4], values[5]]),
        };
        Ok(Action {
            delta_position,
            delta_rotation,
            gripper: values[space.dim() - 1],
        })
    }

    /// The same action with every component clamped to [-1, 1].
    pub fn clamped(&self) -> Self {
        let c = |v: f32| v.clamp(-1.0, 1.0);
        Action {
            delta_position: self.delta_position.map(c),
            delta_rotation: self.delta_rotation.map(|r| r.map(c)),
            gripper: c(self.gripper),
        }
    }

    /// True when the gripper command asks to close.
    pub fn closes(&self) -> bool {
        self.gripper < 0.0
    }
}

/// The grasp-state rule of the paper: the grasp state at time t is the previous step's gripper
/// action (binarized to ±1), and open (+1) at the first step.
pub fn grasp_state_from_previous(previous: Option<&Action>) -> f32 {
    match previous {
        Some(a) if a.closes() => GRIPPER_CLOSE,
        _ => GRIPPER_OPEN,
    }
}

/// Who is holding the camera.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Embodiment {
    /// A robot arm with a parallel-jaw gripper and a wrist camera.
    Robot,
    /// A person with a camera strapped to the forearm.
    Human,
}

/// What the recorded behaviour is.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum EpisodeKind {
    /// Task-agnostic play (inverse-model training data).
    Play,
    /// Expert demonstrations of one task.
    Demo,
}

/// The eye-in-hand camera that recorded a dataset.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CameraInfo {
    /// A name for the mount ("robot_wrist", "human_forearm", or a real camera's model).
    pub name: String,
    /// Vertical field of view in degrees.
    pub fov_deg: f32,
    /// Image width in pixels.
    pub width: u32,
    /// Image height in pixels.
    pub height: u32,
}

/// What a policy sees at one step.
#[derive(Clone, Debug, PartialEq)]
pub struct Observation {
    /// The eye-in-hand RGB image (unmasked: masking is applied by the consumer).
    pub image: Frame,
    /// The grasp state: -1 closed, +1 open (previous gripper action).
    pub grasp_state: f32,
}

/// One recorded step.
#[derive(Clone, Debug, PartialEq)]
pub struct Step {
    /// What was observed before acting.
    pub observation: Observation,
    /// The action taken (absent for unlabeled human video).
    pub action: Option<Action>,
    /// The true action of a simulated human demonstration, kept only to measure label quality.
    pub true_action: Option<Action>,
}

/// One episode: consecutive steps at the dataset's control rate.
#[derive(Clone, Debug, PartialEq)]
pub struct Episode {
    /// Task name (for example `cube_grasping`).
    pub task: String,
    /// Environment variant name (for example `white_background`).
    pub variant: String,
    /// The steps, in time order.
    pub steps: Vec<Step>,
    /// Whether the demonstrator succeeded, where known.
    pub success: Option<bool>,
}

impl Episode {
    /// Number of steps.
    pub fn len(&self) -> usize {
        self.steps.len()
    }

    /// True when the episode has no steps.
    pub fn is_empty(&self) -> bool {
        self.steps.is_empty()
    }

    /// A hash of what the episode shows: its length and the pixels of its first, middle and last
    /// frames. It tells the same recording wherever its dataset was copied or whatever actions
    /// label it (a person's video and its labeled copy agree), and two recordings apart in
    /// practice always: no two simulated starts, or camera takes, share those three frames.
    pub fn frames_fingerprint(&self) -> u64 {
        let len = self.steps.len();
        let mut hash = fnv1a_extend(FNV1A_START, &(len as u64).to_le_bytes());
        if len > 0 {
            for t in [0, len / 2, len - 1] {
                let frame = &self.steps[t].observation.image;
                hash = fnv1a_extend(hash, &frame.width().to_le_bytes());
                hash = fnv1a_extend(hash, frame.pixels());
            }
        }
        hash
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn action_round_trips_through_slice() {
        let a = Action {
            delta_position: [0.1, -0.2, 0.3],
            delta_rotation: Some([0.0, 0.5, -1.0]),
            gripper: -1.0,
        };
        let b = Action::from_slice(ActionSpace::PositionRotation, &a.to_vec()).unwrap();
        assert_eq!(a, b);
    }

    #[test]
    fn action_rejects_nan_and_wrong_length() {
        assert!(Action::from_slice(ActionSpace::Position, &[0.0, f32::NAN, 0.0, 1.0]).is_err());
        assert!(Action::from_slice(ActionSpace::Position, &[0.0, 0.0, 1.0]).is_err());
    }

    #[test]
    fn grasp_state_is_previous_gripper_action() {
        assert_eq!(grasp_state_from_previous(None), GRIPPER_OPEN);
        let close = Action::position([0.0; 3], -0.7);
        let open = Action::position([0.0; 3], 0.3);
        assert_eq!(grasp_state_from_previous(Some(&close)), GRIPPER_CLOSE);
        assert_eq!(grasp_state_from_previous(Some(&open)), GRIPPER_OPEN);
    }

    mod properties {
        use super::*;
        use proptest::prelude::*;

        proptest! {
            #[test]
            fn an_action_round_trips_through_its_components(
                values in proptest::collection::vec(-1.0f32..=1.0, 7),
                rotation in any::<bool>(),
            ) {
                let space = match rotation {
                    true => ActionSpace::PositionRotation,
                    false => ActionSpace::Position,
                };
                let values = &values[7 - space.dim()..];
                let action = Action::from_slice(space, values).unwrap();
                prop_assert_eq!(action.space(), space);
                prop_assert_eq!(action.to_vec(), values.to_vec());
                prop_assert_eq!(Action::from_slice(space, &action.to_vec()).unwrap(), action);
                prop_assert_eq!(action.clamped(), action);
            }

            #[test]
            fn a_wrong_length_or_a_non_finite_component_is_refused(
                len in 0usize..10,
                bad in prop_oneof![Just(f32::NAN), Just(f32::INFINITY), Just(f32::NEG_INFINITY)],
                at in 0usize..4,
            ) {
                let values = vec![0.5f32; len];
                prop_assert_eq!(Action::from_slice(ActionSpace::Position, &values).is_ok(), len == 4);
                let mut values = vec![0.5f32; 4];
                values[at] = bad;
                prop_assert!(Action::from_slice(ActionSpace::Position, &values).is_err());
            }
        }
    }

    #[test]
    fn an_episodes_fingerprint_follows_its_frames_not_its_actions() {
        let step = |shade: u8, action: Option<Action>| {
            let mut image = Frame::black(4, 4);
            image.set(1, 2, [shade, 0, 0]);
            Step {
                observation: Observation {
                    image,
                    grasp_state: GRIPPER_OPEN,
                },
                action,
                true_action: None,
            }
        };
        let episode = |shades: &[u8], action: Option<Action>| Episode {
            task: "t".into(),
            variant: "v".into(),
            steps: shades.iter().map(|&s| step(s, action)).collect(),
            success: None,
        };
        let recorded = episode(&[1, 2, 3, 4, 5], Some(Action::position([0.1; 3], -1.0)));
        let video = episode(&[1, 2, 3, 4, 5], None);
        assert_eq!(recorded.frames_fingerprint(), video.frames_fingerprint());
        for other in [&[1, 2, 7, 4, 5][..], &[1, 2, 3, 4, 9], &[1, 2, 3, 4], &[]] {
            assert_ne!(
                episode(other, None).frames_fingerprint(),
                video.frames_fingerprint(),
                "{other:?}"
            );
        }
    }

    #[test]
    fn frame_png_round_trip() {
        let mut f = Frame::black(7, 5);
        f.set(3, 2, [10, 200, 30]);
        let g = Frame::from_png(&f.to_png().unwrap()).unwrap();
        assert_eq!(f, g);
    }
}
