//! What the robot gripper and the human hand are made of, and where their cameras sit.
//!
//! Both embodiments share one mechanism: a kinematic wrist whose origin is the point between the
//! fingertips (the "tool centre point", TCP), and two finger bodies on prismatic joints along the
//! wrist's y axis, squeezed by force-based motors. They differ in geometry, colour, grip force and
//! camera mount; the camera itself (field of view, colour response) is the same model on both, as
//! in the paper. The hand is always in the top third of its own camera's image and casts no
//! shadow, so masking the top 36 % hides it completely. Both cameras are aimed so that an object
//! held between the fingertips still shows just below the masked rows (the masking test sees the
//! hand no lower than row 22 for the robot and 32 for the person), as in the paper's figure 2:
//! that is where the grasp cues (the object turning into the grip, rising with the camera) show.
use crate::shape::Shape;
use handoff_core::{CameraInfo, Embodiment, IMAGE_SIZE};
use rapier3d::math::Vec3;

/// One rigid part of a finger or palm: its shape, where its centre sits in the frame of the
/// body that carries it, and its colour.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct Part {
    pub shape: Shape,
    /// The part's centre in its body's frame, metres.
    pub center_in_body: Vec3,
    /// Display colour, RGB in [0, 1].
    pub color: Vec3,
}

/// The camera's colour response: white balance, exposure, gamma and contrast.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct ColorResponse {
    pub gain_rgb: Vec3,
    pub gamma: f32,
    pub contrast: f32,
}

/// Where the eye-in-hand camera sits on the wrist and how it sees.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct CameraMount {
    /// The camera's name in dataset metadata.
    pub name: &'static str,
    /// Camera centre in the wrist frame (x forward, y left, z up), metres.
    pub center_in_wrist: Vec3,
    /// Tilt of the optical axis from straight down towards +x, degrees.
    pub pitch_deg: f32,
    /// Vertical (and horizontal: the image is square) field of view, degrees.
    pub fov_deg: f32,
    pub response: ColorResponse,
}

impl CameraMount {
    /// The one camera model both embodiments carry (as in the paper: the same camera on the
    /// robot's wrist and on the person's forearm), called `name`, centred at `center_in_wrist`
    /// with `pitch_deg` of tilt.
    fn eye_in_hand(name: &'static str, center_in_wrist: Vec3, pitch_deg: f32) -> CameraMount {
        CameraMount {
            name,
            center_in_wrist,
            pitch_deg,
            fov_deg: 70.0,
            response: ColorResponse {
                gain_rgb: Vec3::new(1.0, 1.0, 1.0),
                gamma: 2.2,
                contrast: 1.0,
            },
        }
    }
}

/// A hand: finger parts (for the +y finger; the −y finger mirrors `thumb` or `finger`), grip and camera.
#[derive(Clone, Debug, PartialEq)]
pub(crate) struct HandModel {
    /// Parts of the finger on the +y side, in its body frame.
    pub finger: Vec<Part>,
    /// Parts of the finger on the −y side (the thumb for the human), in its body frame.
    pub thumb: Vec<Part>,
    /// Parts fixed to the wrist, in the wrist frame.
    pub palm: Vec<Part>,
    /// Finger-body offset from the wrist along ±y when fully open, metres.
    pub open_offset_m: f32,
    /// Smallest finger-body offset (the fingers touch), metres.
    pub closed_offset_m: f32,
    /// Height of the finger bodies' origin above the TCP, metres.
    pub finger_height_m: f32,
    /// The squeeze force of each finger motor, newtons.
    pub max_force_n: f32,
    /// Mass of each finger body, kg.
    pub finger_mass_kg: f32,
    /// How fast each finger's motor target travels, m/s: a parallel gripper's closing speed.
    pub finger_speed_m_s: f32,
    pub camera: CameraMount,
}

/// The camera of an embodiment, as recorded in datasets.
pub fn camera_info(embodiment: Embodiment) -> CameraInfo {
    let camera = HandModel::of(embodiment).camera;
    CameraInfo {
        name: camera.name.into(),
        fov_deg: camera.fov_deg,
        width: IMAGE_SIZE,
        height: IMAGE_SIZE,
    }
}

impl HandModel {
    /// The model of `embodiment`.
    pub(crate) fn of(embodiment: Embodiment) -> HandModel {
        match embodiment {
            Embodiment::Robot => robot_gripper(),
            Embodiment::Human => human_hand(),
        }
    }
}

/// A box part with `half_extents_m`, centred at `center_in_body`.
fn block(half_extents_m: [f32; 3], center_in_body: [f32; 3], color: Vec3) -> Part {
    Part {
        shape: Shape::Box { half_extents_m },
        center_in_body: Vec3::from(center_in_body),
        color,
    }
}

/// A sphere part of `radius_m`, centred at `center_in_body`.
fn ball(radius_m: f32, center_in_body: [f32; 3], color: Vec3) -> Part {
    Part {
        shape: Shape::Sphere { radius_m },
        center_in_body: Vec3::from(center_in_body),
        color,
    }
}

fn robot_gripper() -> HandModel {
    let grey = Vec3::new(0.50, 0.51, 0.53);
    let pad = Vec3::new(0.08, 0.08, 0.09);
    // A finger is a 2 cm (x) by 1.2 cm (y) aluminium slab, 7 cm tall, with a rubber pad inside.
    let finger = vec![
        block([0.010, 0.004, 0.035], [0.0, 0.002, 0.035], grey),
        block([0.009, 0.002, 0.022], [0.0, -0.004, 0.022], pad),
    ];
    let thumb = mirror(&finger);
    let palm = vec![block([0.02, 0.065, 0.012], [0.0, 0.0, 0.082], grey)];
    HandModel {
        finger,
        thumb,
        palm,
        open_offset_m: 0.046,
        closed_offset_m: 0.0061,
        finger_height_m: 0.0,
        max_force_n: 25.0,
        finger_mass_kg: 0.15,
        // A Franka Hand's fingers move at up to about 5 cm/s: closing on a 5 cm cube takes two
        // of cube grasping's 0.2 s control periods.
        finger_speed_m_s: 0.05,
        camera: CameraMount::eye_in_hand("robot_wrist", Vec3::new(-0.075, 0.0, 0.085), 16.0),
    }
}

fn human_hand() -> HandModel {
    let skin = Vec3::new(0.94, 0.74, 0.62);
    let skin_dark = Vec3::new(0.88, 0.66, 0.54);
    // Index, middle and ring fingers side by side along x, rounded tips; a thick thumb opposite.
    let mut finger = Vec::new();
    for (i, x) in [-0.021f32, 0.0, 0.021].into_iter().enumerate() {
        let length = [0.034, 0.037, 0.033][i];
        finger.push(block(
            [0.0095, 0.0085, length],
            [x, 0.0, 0.009 + length],
            skin,
        ));
        finger.push(ball(0.0095, [x, 0.0, 0.0095], skin));
    }
    let thumb = vec![
        block([0.012, 0.0105, 0.036], [0.0, 0.0, 0.011 + 0.036], skin_dark),
        ball(0.0115, [0.0, 0.0, 0.0115], skin_dark),
    ];
    let palm = vec![block([0.035, 0.07, 0.02], [0.0, 0.0, 0.105], skin)];
    HandModel {
        finger,
        thumb,
        palm,
        open_offset_m: 0.058,
        closed_offset_m: 0.0106,
        finger_height_m: 0.0,
        max_force_n: 18.0,
        finger_mass_kg: 0.2,
        // A person's pinch closes within a control period.
        finger_speed_m_s: 0.3,
        // The robot's camera, strapped to the forearm where it sees roughly what the robot's
        // does: a few millimetres off the robot's mount and a degree more tilted. The hand still
        // ends above the mask line (row 32 of 36), and a cube between the fingertips shows under
        // it as for the robot; a mount further back hid the grasp cues, and the labelled grasps
        // lagged (MEASUREMENTS.md).
        camera: CameraMount::eye_in_hand("human_forearm", Vec3::new(-0.078, 0.01, 0.088), 17.0),
    }
}

/// The parts of `finger` reflected to the other side (y ↦ −y).
fn mirror(finger: &[Part]) -> Vec<Part> {
    finger
        .iter()
        .map(|p| Part {
            center_in_body: p.center_in_body * Vec3::new(1.0, -1.0, 1.0),
            ..*p
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn embodiments_share_the_camera_model_but_not_its_mount() {
        let robot = camera_info(Embodiment::Robot);
        let human = camera_info(Embodiment::Human);
        assert_ne!(robot.name, human.name);
        assert_eq!(robot.fov_deg, human.fov_deg);
        assert_eq!((robot.width, robot.height), (IMAGE_SIZE, IMAGE_SIZE));
        let (r, h) = (
            HandModel::of(Embodiment::Robot).camera,
            HandModel::of(Embodiment::Human).camera,
        );
        assert_eq!(r.response, h.response);
        assert_ne!(r.center_in_wrist, h.center_in_wrist);
        assert_ne!(r.pitch_deg, h.pitch_deg);
    }

    #[test]
    fn closed_fingers_do_not_interpenetrate() {
        for embodiment in [Embodiment::Robot, Embodiment::Human] {
            let model = HandModel::of(embodiment);
            assert!(model.closed_offset_m < model.open_offset_m);
            let inner = model
                .finger
                .iter()
                .map(|p| p.center_in_body.y - p.shape.half_extents().y)
                .fold(f32::INFINITY, f32::min);
            assert!(
                model.closed_offset_m + inner >= -1e-4,
                "{embodiment:?}: {inner}"
            );
        }
    }
}
