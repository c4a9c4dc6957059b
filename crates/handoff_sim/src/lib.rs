//! The handoff simulator: rapier3d physics, an eye-in-hand ray renderer written for it, tasks and
//! variants as TOML data, scripted demonstrators, play, and deterministic parallel collection.
//!
//! # The pieces
//!
//! - **Shapes** ([`Shape`]): one geometry type for task objects, hand parts, colliders and the
//!   renderer's primitives.
//! - **Tasks** ([`TaskSpec`], [`Catalog`]): TOML files in `configs/tasks/` (embedded as builtins,
//!   or loaded from a path) declare the instruction, action space, horizon, success criterion
//!   ([`SuccessSpec`]), the start range of the end-effector and the variants (background and
//!   objects with placement ranges). Bad files fail with the file and the field named.
//! - **Physics**: a table, boxes and cylinders with gravity, friction and contacts (10 ms steps, 20
//!   per 0.2 s control period), an optional fixed plate, and a kinematic wrist moved by
//!   end-effector deltas with two fingers on prismatic joints driven by force-based motors, so
//!   grasps hold by friction.
//! - **Embodiments**: the robot's grey parallel-jaw gripper and wrist camera, or a skin-toned
//!   human hand with the same camera strapped to the forearm (another mount and tilt). Either one
//!   only ever appears in the top third of its image and casts no shadow: masking the top 36 %
//!   hides it.
//! - **Renderer**: 100×100 ray casting against the scene's primitives, ambient plus directional
//!   light with cast shadows, edge anti-aliasing, procedural floral cloths.
//! - **[`SimEnv`]** implements [`handoff_core::Env`] at its task's `control_hz` ([`CONTROL_HZ`]
//!   unless the task file says otherwise); [`SimEnv::state`] gives
//!   privileged state to the scripted [`Demonstrator`] and the [`PlayGenerator`].
//! - **Collection** ([`collect`], [`collect_each`]): demonstrations or play for a
//!   [`CollectRequest`], on all cores, identical for identical seeds. Every derived seed comes
//!   from [`handoff_core::seed::derive_seed`]. Robot steps carry
//!   `Step::action`; human steps leave it `None` and keep the truth in `Step::true_action`.
//!
//! World frame: x forward, y left, z up, metres, table top at z = 0.
//!
//! # Example
//!
//! ```
//! use handoff_core::{Embodiment, Env, EpisodeKind};
//! use handoff_sim::{collect, Amount, Catalog, CollectRequest, DemoStyle, Demonstrator, SimEnv};
//!
//! let catalog = Catalog::builtin()?;
//! let task = catalog.task("cube_grasping")?;
//!
//! // Drive an environment with the scripted expert.
//! let mut env = SimEnv::new(task, "rainbow_floral", Embodiment::Robot)?;
//! let first = env.reset(42)?;
//! assert_eq!((first.image.width(), first.image.height()), (100, 100));
//! let mut expert = Demonstrator::new(DemoStyle::Robot, &task.success, 42);
//! let mut solved = false;
//! for _ in 0..task.horizon {
//!     let action = expert.act(&env.state());
//!     if env.step(&action)?.success {
//!         solved = true;
//!         break;
//!     }
//! }
//! assert!(solved);
//!
//! // Or collect a small dataset of human demonstrations across two variants.
//! let request = CollectRequest::new(
//!     "cube_grasping", &["green_plate", "blue_floral"], Embodiment::Human, EpisodeKind::Demo,
//!     Amount::Episodes(2), 7,
//! );
//! let episodes = collect(&catalog, &request, &|episode| println!("{} steps", episode.len()))?;
//! assert_eq!(episodes[1].variant, "blue_floral");
//! assert!(episodes[0].steps.iter().all(|s| s.action.is_none() && s.true_action.is_some()));
//! # Ok::<(), handoff_sim::SimError>(())
//! ```
//!
//! # Checks
//!
//! - `cargo test -p handoff_sim`: unit and integration tests (a few seconds).
//! - `HANDOFF_UPDATE_GOLDEN=1 cargo test -p handoff_sim --test golden`: regenerates the golden
//!   renders in `tests/golden/` after an intended change (the only regeneration mechanism;
//!   commit the PNGs).
//! - `cargo test -p handoff_sim --test demo_success -- --ignored --nocapture`: success rates of
//!   the scripted demonstrators, 40 episodes per variant and embodiment.
//! - `cargo run --release -p handoff_sim --example play_stats`: play statistics and the time to
//!   collect 20,000 play steps.
//! - `cargo bench --profile dev -p handoff_sim --bench step_rate`: control steps per second on
//!   one core (physics of 0.2 s plus one rendered frame per step).
//! - `cargo run -p handoff_sim --example samples [-- OUT_DIR]`: sample renders (default
//!   `/tmp/sim_samples`).
#![deny(missing_docs)]

mod collect;
mod demo;
mod embodiment;
mod env;
mod error;
mod physics;
mod play;
mod render;
mod shape;
mod task;

pub use collect::{
    collect, collect_each, episode_seed, measurement_seed, record_demo, record_demo_from,
    record_play, AfterSubtask, Amount, CollectRequest, PLAY_EPISODE_STEPS,
};
pub use demo::{DemoStyle, Demonstrator, Habits, StyleGap};
pub use embodiment::camera_info;
pub use env::{
    ObjectState, PrivilegedState, SimEnv, CONTROL_HZ, MAX_ROTATION_STEP_RAD, MAX_STEP_M,
};
pub use error::{Result, SimError};
pub use physics::{PHYSICS_DT_S, WORKSPACE_MAX, WORKSPACE_MIN};
pub use play::PlayGenerator;
pub use shape::Shape;
pub use task::{
    is_task_file, Background, Catalog, FloralPalette, Interval, ObjectPart, ObjectSpec,
    PlacementRange, Plate, Rgb, SubtaskSpec, SuccessSpec, TaskSpec, VariantSpec, SUBTASK_SEPARATOR,
};

/// The revision of what the simulator produces. It is bumped whenever a change alters the data
/// a given collection request yields (physics, rendering, embodiments, demonstrators, play), so
/// that cached experiment stages keyed on it are collected again.
///
/// 2: same camera model on both embodiments, human forearm mount moved and tilted so that a held
/// object shows under the mask, human pinch halfway up and off centre, play varies its habits.
/// 3: toy packing's toys weigh 2,000 kg/m³ (were 1,000); a placing demonstrator keeps hold of a
/// tall toy whose centre swings away while the fingers still close on it. The builtin task files
/// are part of what this covers: a test fails when their text changes without a bump.
/// 5: 6-DoF play turns the wrist back upright as the demonstrators do and holds it tilted through
/// some primitives (was: a random turn every step, drifting back at 0.3); 3-DoF data keep their
/// bits. (4 was a cube-grasping start tried and reverted.)
/// 6: the robot's fingers close and open at 5 cm/s (a person's at 30 cm/s) instead of within a
/// physics step or two, a demonstrator's squeeze lasts until its fingers have stopped closing,
/// and the solver runs four iterations per physics step (one let a slow squeeze push a cube out).
/// 7: the simulated person holds a pinch for four steps before lifting (was two, shorter than
/// the robot's slow fingers need); the robot's data and play keep their bits.
/// 8: a person's video ends with the frame after the last move (a placing task's release was
/// never between two frames); robot data and play keep their bits and their revision 7
/// ([`data_revision`]).
/// 9: physics steps of 10 ms (were 5) with contacts at 45 Hz (were rapier's 30): the same grasps
/// at 1.3 times the rate; every trajectory moves a little.
/// 10: toy packing runs at the paper's 4 Hz (`control_hz = 4` in its task file; was 5 Hz, as
/// every other task still does, whose data keep their bits).
pub const SIM_REVISION: u32 = 10;

/// Revisions that changed a person's videos alone: robot data and play kept their bits.
const HUMAN_ONLY_REVISIONS: &[u32] = &[8];

/// The revision of what a collection by `embodiment` yields, for cache keys: [`SIM_REVISION`]
/// for a person's videos; for robot data and play, the latest revision that was not
/// [`HUMAN_ONLY_REVISIONS`] (10 now), so any later bump reaches them again.
pub fn data_revision(embodiment: handoff_core::Embodiment) -> u32 {
    match embodiment {
        handoff_core::Embodiment::Human => SIM_REVISION,
        handoff_core::Embodiment::Robot => (1..=SIM_REVISION)
            .rev()
            .find(|r| !HUMAN_ONLY_REVISIONS.contains(r))
            .unwrap_or(SIM_REVISION),
    }
}

#[cfg(test)]
mod tests {
    use handoff_core::Embodiment;

    /// Revision 8 changed a person's videos alone: robot data and play kept 7's cache keys
    /// until revision 9 changed them too.
    #[test]
    fn robot_data_skip_only_the_human_only_revisions() {
        assert_eq!(super::data_revision(Embodiment::Human), super::SIM_REVISION);
        assert_eq!(super::data_revision(Embodiment::Robot), 10);
        assert!(!super::HUMAN_ONLY_REVISIONS.contains(&super::SIM_REVISION));
    }
}
