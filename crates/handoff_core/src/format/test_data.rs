//! Small in-memory datasets for tests.
use super::{Dataset, DatasetInfo};
use crate::data::*;

/// A dataset of `episodes` episodes of `len` steps with patterned frames.
pub fn tiny(episodes: usize, len: usize, actions: bool, truths: bool) -> Dataset {
    let camera = CameraInfo {
        name: "test".into(),
        fov_deg: 60.0,
        width: 100,
        height: 100,
    };
    let info = DatasetInfo {
        provenance: None,
        style_gap: None,
        after_subtask: None,
        fps: 5,
        action_space: ActionSpace::Position,
        embodiment: if actions {
            Embodiment::Robot
        } else {
            Embodiment::Human
        },
        kind: EpisodeKind::Demo,
        task: "cube_grasping".into(),
        variants: vec!["white".into()],
        camera,
    };
    let episodes = (0..episodes)
        .map(|e| Episode {
            task: "cube_grasping".into(),
            variant: "white".into(),
            steps: (0..len).map(|t| step(e, t, actions, truths)).collect(),
            success: Some(e % 2 == 0),
        })
        .collect();
    Dataset { info, episodes }
}

fn step(e: usize, t: usize, actions: bool, truths: bool) -> Step {
    let mut image = Frame::black(100, 100);
    for (i, p) in image.pixels_mut().iter_mut().enumerate() {
        *p = ((i * 7 + e * 31 + t * 13) % 251) as u8;
    }
    let a = Action::position(
        [t as f32 * 0.1 - 0.2, 0.5, -0.25],
        if t % 3 == 0 { -1.0 } else { 1.0 },
    );
    Step {
        observation: Observation {
            image,
            grasp_state: if t % 2 == 0 { 1.0 } else { -1.0 },
        },
        action: actions.then_some(a),
        true_action: truths.then_some(a),
    }
}
