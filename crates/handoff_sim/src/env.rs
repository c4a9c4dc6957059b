//! [`SimEnv`]: one task variant, one embodiment, driven by end-effector deltas at 5 Hz.
use crate::embodiment::{HandModel, Part};
use crate::error::{Result, SimError};
use crate::physics::{BodyInit, Physics, WORKSPACE_MAX, WORKSPACE_MIN};
use crate::render::{Camera, Prim, Renderer, ResponseLut, Scene, TableLook, Texture};
use crate::task::{ObjectSpec, PlacementRange, SuccessSpec, TaskSpec, VariantSpec};
use handoff_core::{
    grasp_state_from_previous, Action, ActionSpace, Embodiment, Env, Observation, StepOutcome,
    IMAGE_SIZE,
};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rapier3d::math::{Pose, Rotation, Vec3};
use std::sync::Arc;

/// Control rate of a task whose file names none, and of every builtin task, Hz (the paper's
/// 5 Hz); a task file's `control_hz` sets its own ([`TaskSpec::control_period_s`]).
pub const CONTROL_HZ: f32 = 5.0;
/// End-effector translation of a full (±1) action component, metres per control step.
pub const MAX_STEP_M: f32 = 0.045;
/// End-effector rotation of a full (±1) action component, radians per control step (6-DoF tasks).
pub const MAX_ROTATION_STEP_RAD: f32 = 0.2;

/// How far a placed object's bottom may sit from its support's top, metres (a `place` success).
const PLACE_TOLERANCE_M: f32 = 0.01;

/// Privileged state of one movable object.
#[derive(Clone, Debug, PartialEq)]
pub struct ObjectState {
    /// Object name from the task file.
    pub name: String,
    /// Centre position (x, y, z), metres.
    pub position_m: [f32; 3],
    /// Rotation about z, radians.
    pub yaw_rad: f32,
    /// Half extents (x, y, z) in the object's frame, metres.
    pub half_extents_m: [f32; 3],
    /// Height of the object's centre when it rests on its support, metres.
    pub rest_height_m: f32,
    /// The highest above its bottom a hand can pinch it, metres (from the task file).
    pub max_grip_height_m: Option<f32>,
    /// Fixed to the table (never grasped).
    pub fixed: bool,
}

/// Privileged state, for scripted demonstrators and success checks.
#[derive(Clone, Debug, PartialEq)]
pub struct PrivilegedState {
    /// The point between the fingertips (x, y, z) in the world frame, metres.
    pub tcp_in_world_m: [f32; 3],
    /// Offset of each finger from the wrist axis, metres (small when closed).
    pub finger_offset_m: f32,
    /// The finger offset of this hand closed on nothing, metres.
    pub closed_finger_offset_m: f32,
    /// The movable objects, in task-file order.
    pub objects: Vec<ObjectState>,
    /// Index in `objects` of the object the success criterion is about.
    pub target: usize,
    /// Index in `objects` of the object a `place` criterion puts the target on.
    pub onto: Option<usize>,
    /// The wrist's orientation as a quaternion (x, y, z, w), for 6-DoF tasks; `None` for
    /// 3-DoF tasks, whose wrist never turns.
    pub wrist_rotation: Option<[f32; 4]>,
    /// Height of the support under the objects' starting area (a plate's top or 0), metres.
    pub support_height_m: f32,
}

/// A simulated environment: a task variant seen through one embodiment's wrist camera.
pub struct SimEnv {
    task: TaskSpec,
    variant: VariantSpec,
    embodiment: Embodiment,
    hand: HandModel,
    target: usize,
    /// Whether each of the task's subtasks has been done since the episode began.
    subtasks_done: Vec<bool>,
    table: TableLook,
    /// The colour of a mottled plate ([`Scene::plate_look`]).
    plate_look: Option<Arc<Texture>>,
    lut: ResponseLut,
    renderer: Renderer,
    physics: Physics,
    /// Object centres' heights when resting at the start, metres (task-file order).
    rest_heights_m: Vec<f32>,
    /// Where the wrist is headed: the start pose plus the clamped sum of the actions so far.
    world_from_wrist_target: Pose,
    previous_action: Option<Action>,
    steps: usize,
    scene: Scene,
}

impl SimEnv {
    /// An environment for `variant` of `task` seen by `embodiment`, in the state `reset(0)` gives.
    pub fn new(task: &TaskSpec, variant: &str, embodiment: Embodiment) -> Result<SimEnv> {
        let variant = task.variant(variant)?.clone();
        let target = variant
            .objects
            .iter()
            .position(|o| o.name == task.success.object())
            .ok_or_else(|| SimError::Invalid {
                path: format!("task:{}", task.name).into(),
                field: format!("variants.{}.objects", variant.name),
                reason: format!("no object `{}`", task.success.object()),
            })?;
        if task.start.z_m.is_none() {
            return Err(SimError::Invalid {
                path: format!("task:{}", task.name).into(),
                field: "start.z_m".into(),
                reason: "is required for the end-effector".into(),
            });
        }
        let hand = HandModel::of(embodiment);
        let table = variant.background.table_look();
        let plate_look = variant.background.plate_look();
        let lut = ResponseLut::new(&hand.camera.response);
        let objects = variant.objects.len();
        let mut env = SimEnv {
            task: task.clone(),
            physics: Physics::new(
                &hand,
                &[],
                None,
                Vec3::new(0.0, 0.0, 0.2),
                task.control_period_s(),
            ),
            variant,
            embodiment,
            hand,
            target,
            subtasks_done: vec![false; task.subtasks.len()],
            table,
            plate_look,
            lut,
            renderer: Renderer::new(IMAGE_SIZE as usize),
            rest_heights_m: vec![0.0; objects],
            world_from_wrist_target: Pose::IDENTITY,
            previous_action: None,
            steps: 0,
            scene: Scene {
                prims: Vec::new(),
                table: TableLook::Plain(Vec3::ONE),
                plate_look: None,
            },
        };
        env.reset(0)?;
        Ok(env)
    }

    /// The task.
    pub fn task(&self) -> &TaskSpec {
        &self.task
    }

    /// The variant's name.
    pub fn variant_name(&self) -> &str {
        &self.variant.name
    }

    /// The embodiment holding the camera.
    pub fn embodiment(&self) -> Embodiment {
        self.embodiment
    }

    /// Control steps since the last reset.
    pub fn steps_taken(&self) -> usize {
        self.steps
    }

    /// The privileged state of the world.
    pub fn state(&self) -> PrivilegedState {
        let objects = (0..self.variant.objects.len())
            .map(|i| self.object_state(i))
            .collect();
        PrivilegedState {
            tcp_in_world_m: self.physics.world_from_wrist().translation.to_array(),
            finger_offset_m: self.physics.finger_offset_m(),
            closed_finger_offset_m: self.hand.closed_offset_m,
            objects,
            target: self.target,
            onto: match &self.task.success {
                SuccessSpec::Place { onto, .. } => Some(self.index_of(onto)),
                _ => None,
            },
            support_height_m: self.variant.background.support_height_m(),
            wrist_rotation: (self.task.action_space == ActionSpace::PositionRotation)
                .then(|| self.physics.world_from_wrist().rotation.to_array()),
        }
    }

    /// Whether each pixel of the last image shows the embodiment (row-major), for tests and masks.
    pub fn embodiment_mask(&self) -> Vec<bool> {
        self.renderer.hand_mask(&self.scene)
    }

    /// Whether each pixel of the last image shows the task's target object (row-major): with
    /// the mask's rows, whether the policy can see what it is after.
    pub fn target_mask(&self) -> Vec<bool> {
        // `build_scene` lists every object's parts first, in the variant's order.
        let first: usize = self.variant.objects[..self.target]
            .iter()
            .map(|o| o.parts.len())
            .sum();
        let parts = self.variant.objects[self.target].parts.len();
        self.renderer.prims_mask(first..first + parts)
    }

    fn object_state(&self, i: usize) -> ObjectState {
        let world_from_object = self.physics.world_from_object(i);
        let spec = &self.variant.objects[i];
        let forward = world_from_object.rotation * Vec3::X;
        ObjectState {
            name: spec.name.clone(),
            position_m: world_from_object.translation.to_array(),
            yaw_rad: forward.y.atan2(forward.x),
            half_extents_m: spec.shape.half_extents().to_array(),
            rest_height_m: self.rest_heights_m[i],
            max_grip_height_m: spec.max_grip_height_m,
            fixed: spec.fixed,
        }
    }

    /// The index of the variant's object `name` (task validation guarantees it exists).
    fn index_of(&self, name: &str) -> usize {
        self.variant
            .objects
            .iter()
            .position(|o| o.name == name)
            .unwrap_or(self.target)
    }

    fn judge(&self) -> bool {
        self.meets(&self.task.success)
    }

    fn meets(&self, success: &SuccessSpec) -> bool {
        let target = self.index_of(success.object());
        let world_from_object = self.physics.world_from_object(target);
        match success {
            SuccessSpec::Reach { max_distance_m, .. } => {
                let tcp_in_world = self.physics.world_from_wrist().translation;
                let tcp_in_object = world_from_object.inverse_transform_point(tcp_in_world);
                let shape = &self.variant.objects[target].shape;
                shape.distance_to_surface_m(tcp_in_object) <= *max_distance_m
            }
            SuccessSpec::Lift { min_lift_m, .. } => {
                world_from_object.translation.z - self.rest_heights_m[target] >= *min_lift_m
            }
            SuccessSpec::Place { onto, inside, .. } => {
                let support = self.index_of(onto);
                let world_from_support = self.physics.world_from_object(support);
                let at = world_from_object.translation;
                let over = world_from_support.inverse_transform_point(at);
                let support_shape = &self.variant.objects[support].shape;
                let bottom = at.z - self.variant.objects[target].shape.half_height_m();
                let top = world_from_support.translation.z + support_shape.half_height_m();
                let released = !self.previous_action.is_some_and(|a| a.closes());
                let resting = match inside {
                    true => at.z < top,
                    false => (bottom - top).abs() <= PLACE_TOLERANCE_M,
                };
                released && resting && support_shape.covers_xy(over)
            }
            SuccessSpec::Transfer {
                min_lift_m, region, ..
            } => {
                let at = world_from_object.translation;
                let inside = |v: f32, [lo, hi]: [f32; 2]| (lo..=hi).contains(&v);
                at.z - self.rest_heights_m[target] >= *min_lift_m
                    && inside(at.x, region.x_m)
                    && inside(at.y, region.y_m)
            }
        }
    }

    fn observe(&mut self) -> Result<Observation> {
        self.scene = self.build_scene();
        let camera = Camera::on_wrist(self.physics.world_from_wrist(), &self.hand.camera);
        let image = self
            .renderer
            .render(&self.scene, &camera, &self.lut)
            .map_err(|source| SimError::Frame {
                task: self.task.name.clone(),
                variant: self.variant.name.clone(),
                source: Box::new(source),
            })?;
        Ok(Observation {
            image,
            grasp_state: grasp_state_from_previous(self.previous_action.as_ref()),
        })
    }

    fn build_scene(&self) -> Scene {
        let mut prims = Vec::with_capacity(self.variant.objects.len() + 12);
        for (i, object) in self.variant.objects.iter().enumerate() {
            let world_from_object = self.physics.world_from_object(i);
            for part in &object.parts {
                let world_from_part = if part.offset_m == [0.0; 3] {
                    world_from_object
                } else {
                    world_from_object * Pose::from_translation(Vec3::from(part.offset_m))
                };
                let color = Vec3::from(part.color);
                prims.push(Prim::new(part.shape, &world_from_part, color, false));
            }
        }
        if let Some(plate) = self.variant.background.plate() {
            let [x, y] = plate.center_m;
            let world_from_plate = Pose::from_translation(Vec3::new(x, y, 0.5 * plate.thickness_m));
            let color = Vec3::from(plate.color);
            let prim = Prim::new(plate.shape(), &world_from_plate, color, false);
            prims.push(prim.without_shadow().textured());
        }
        let [finger, thumb] = self.physics.world_from_fingers();
        push_parts(&mut prims, &self.hand.palm, self.physics.world_from_wrist());
        push_parts(&mut prims, &self.hand.finger, &finger);
        push_parts(&mut prims, &self.hand.thumb, &thumb);
        Scene {
            prims,
            table: self.table.clone(),
            plate_look: self.plate_look.clone(),
        }
    }

    fn sample_world(&mut self, seed: u64) {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let start = &self.task.start;
        let z_m = start
            .z_m
            .expect("SimEnv::new checked that the task gives start.z_m");
        let tcp_in_world = Vec3::new(
            uniform(&mut rng, start.x_m),
            uniform(&mut rng, start.y_m),
            uniform(&mut rng, z_m),
        );
        let inits = self.place_objects(&mut rng);
        self.rest_heights_m = inits
            .iter()
            .map(|o| o.world_from_body.translation.z)
            .collect();
        let rotation = match &self.task.start_rotation {
            Some(r) => {
                let [roll, pitch, yaw] =
                    [r.roll_deg, r.pitch_deg, r.yaw_deg].map(|d| uniform(&mut rng, d).to_radians());
                Rotation::from_euler(rapier3d::glamx::EulerRot::ZYX, yaw, pitch, roll)
            }
            None => Rotation::IDENTITY,
        };
        let world_from_tcp = Pose::from_parts(tcp_in_world, rotation);
        self.physics = Physics::new_posed(
            &self.hand,
            &inits,
            self.variant.background.plate(),
            world_from_tcp,
            self.task.control_period_s(),
        );
        self.world_from_wrist_target = world_from_tcp;
    }

    fn place_objects(&self, rng: &mut ChaCha8Rng) -> Vec<BodyInit> {
        let mut placed: Vec<(Vec3, f32)> = Vec::new();
        let mut inits = Vec::with_capacity(self.variant.objects.len());
        for spec in &self.variant.objects {
            let radius = spec.shape.footprint_radius_m();
            if let Some(base) = &spec.relative_to {
                // A fixed offset from an earlier object: no overlap check to redraw it.
                let base = self.index_of(base);
                let xy = placed[base].0 + sample_xy(rng, &spec.placement);
                placed.push((xy, radius));
                inits.push(self.body_init(spec, xy, rng));
                continue;
            }
            let mut xy = sample_xy(rng, &spec.placement);
            for _ in 0..200 {
                if placed
                    .iter()
                    .all(|(p, r)| (*p - xy).length() > r + radius + 0.01)
                {
                    break;
                }
                xy = sample_xy(rng, &spec.placement);
            }
            placed.push((xy, radius));
            inits.push(self.body_init(spec, xy, rng));
        }
        inits
    }

    /// An object resting on its support at table point `xy`, its yaw drawn from `rng`.
    fn body_init(&self, spec: &ObjectSpec, xy: Vec3, rng: &mut ChaCha8Rng) -> BodyInit {
        let yaw = uniform(rng, spec.yaw_deg).to_radians();
        let z =
            self.variant.background.support_height_at_m(xy.x, xy.y) + spec.shape.half_height_m();
        BodyInit {
            parts: spec
                .parts
                .iter()
                .map(|p| (p.shape, Vec3::from(p.offset_m)))
                .collect(),
            world_from_body: Pose::from_parts(
                Vec3::new(xy.x, xy.y, z),
                Rotation::from_rotation_z(yaw),
            ),
            density_kg_m3: spec.density_kg_m3,
            friction: spec.friction,
            fixed: spec.fixed,
        }
    }

    fn check_action(&self, action: &Action) -> Result<()> {
        let reason = if action.space() != self.task.action_space {
            Some(format!(
                "expected a {:?} action, got {:?}",
                self.task.action_space,
                action.space()
            ))
        } else if action.to_vec().iter().any(|v| !v.is_finite()) {
            Some(format!("non-finite component in {action:?}"))
        } else {
            None
        };
        match reason {
            Some(reason) => Err(SimError::BadAction {
                task: self.task.name.clone(),
                variant: self.variant.name.clone(),
                reason,
            }),
            None => Ok(()),
        }
    }

    fn next_wrist_target(&self, action: &Action) -> Pose {
        let a = action.clamped();
        let delta_position_m = Vec3::from(a.delta_position) * MAX_STEP_M;
        let translation = (self.world_from_wrist_target.translation + delta_position_m)
            .clamp(Vec3::from(WORKSPACE_MIN), Vec3::from(WORKSPACE_MAX));
        let rotation = match (self.task.action_space, a.delta_rotation) {
            (ActionSpace::PositionRotation, Some(r)) => {
                let [roll, pitch, yaw] = r.map(|v| v * MAX_ROTATION_STEP_RAD);
                let delta = Rotation::from_euler(rapier3d::glamx::EulerRot::ZYX, yaw, pitch, roll);
                (delta * self.world_from_wrist_target.rotation).normalize()
            }
            _ => self.world_from_wrist_target.rotation,
        };
        Pose::from_parts(translation, rotation)
    }
}

impl Env for SimEnv {
    type Error = SimError;

    fn action_space(&self) -> ActionSpace {
        self.task.action_space
    }

    fn reset(&mut self, seed: u64) -> Result<Observation> {
        self.sample_world(seed);
        self.previous_action = None;
        self.steps = 0;
        self.subtasks_done.fill(false);
        self.observe()
    }

    fn step(&mut self, action: &Action) -> Result<StepOutcome> {
        self.check_action(action)?;
        self.world_from_wrist_target = self.next_wrist_target(action);
        self.physics
            .advance(self.world_from_wrist_target, action.closes());
        self.steps += 1;
        if !self.physics.is_finite() {
            return Err(SimError::PhysicsDiverged {
                task: self.task.name.clone(),
                variant: self.variant.name.clone(),
                step: self.steps,
            });
        }
        self.previous_action = Some(*action);
        for (i, sub) in self.task.subtasks.iter().enumerate() {
            self.subtasks_done[i] |= self.meets(&sub.success);
        }
        let observation = self.observe()?;
        Ok(StepOutcome {
            observation,
            success: self.judge(),
        })
    }

    fn success(&self) -> bool {
        self.judge()
    }

    fn subtasks_done(&self) -> Vec<bool> {
        self.subtasks_done.clone()
    }
}

fn push_parts(prims: &mut Vec<Prim>, parts: &[Part], world_from_body: &Pose) {
    for part in parts {
        let center_in_world = world_from_body.transform_point(part.center_in_body);
        let world_from_part = Pose::from_parts(center_in_world, world_from_body.rotation);
        prims.push(Prim::new(part.shape, &world_from_part, part.color, true));
    }
}

fn uniform(rng: &mut ChaCha8Rng, [lo, hi]: [f32; 2]) -> f32 {
    if hi > lo {
        rng.random_range(lo..hi)
    } else {
        lo
    }
}

fn sample_xy(rng: &mut ChaCha8Rng, range: &PlacementRange) -> Vec3 {
    Vec3::new(uniform(rng, range.x_m), uniform(rng, range.y_m), 0.0)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::task::Catalog;
    use handoff_core::GRIPPER_CLOSE;

    fn env(task: &str, variant: &str, embodiment: Embodiment) -> SimEnv {
        let catalog = Catalog::builtin().unwrap();
        SimEnv::new(catalog.task(task).unwrap(), variant, embodiment).unwrap()
    }

    /// A task's `control_hz` sets how long a step lasts: the robot's fingers, which close at a
    /// fixed speed, close 5/4 as far in one step at 4 Hz as at 5 Hz.
    #[test]
    fn a_control_step_lasts_one_period_of_the_task_rate() {
        let catalog = Catalog::builtin().unwrap();
        let closed_after_one_step = |hz: u32| {
            let mut task = catalog.task("cube_grasping").unwrap().clone();
            task.control_hz = hz;
            let mut env = SimEnv::new(&task, "white", Embodiment::Robot).unwrap();
            env.reset(3).unwrap();
            let open = env.state().finger_offset_m;
            env.step(&Action::position([0.0; 3], GRIPPER_CLOSE))
                .unwrap();
            open - env.state().finger_offset_m
        };
        let (at4, at5) = (closed_after_one_step(4), closed_after_one_step(5));
        assert!(at5 > 0.0, "the fingers moved at 5 Hz");
        assert!(
            (at4 / at5 - 1.25).abs() < 0.02,
            "one step closed {at4} m at 4 Hz, {at5} m at 5 Hz"
        );
    }

    #[test]
    fn same_seed_gives_the_same_bytes() {
        let mut a = env("reaching", "both_distractors", Embodiment::Robot);
        let mut b = env("reaching", "both_distractors", Embodiment::Robot);
        let action = Action::position([0.5, -0.3, -0.8], -1.0);
        assert_eq!(a.reset(11).unwrap(), b.reset(11).unwrap());
        for _ in 0..4 {
            assert_eq!(
                a.step(&action).unwrap().observation,
                b.step(&action).unwrap().observation
            );
        }
        assert_eq!(a.state(), b.state());
        let other = a.reset(12).unwrap();
        assert_ne!(other, b.reset(11).unwrap());
    }

    #[test]
    fn embodiment_appears_only_in_the_top_third() {
        for embodiment in [Embodiment::Robot, Embodiment::Human] {
            let mut e = env("cube_grasping", "white", embodiment);
            e.reset(3).unwrap();
            for (i, gripper) in [1.0, 1.0, -1.0, -1.0, 1.0].into_iter().enumerate() {
                e.step(&Action::position([0.0, 0.0, -1.0], gripper))
                    .unwrap();
                let mask = e.embodiment_mask();
                let n = IMAGE_SIZE as usize;
                let top: usize = mask[..33 * n].iter().filter(|m| **m).count();
                let below: usize = mask[36 * n..].iter().filter(|m| **m).count();
                assert!(
                    top > 150,
                    "{embodiment:?} step {i}: only {top} hand pixels in the top third"
                );
                assert_eq!(
                    below, 0,
                    "{embodiment:?} step {i}: hand pixels below row 36"
                );
            }
        }
    }

    #[test]
    fn target_mask_holds_the_target_wherever_it_is_listed() {
        // Reaching's blue-cube variant with the red cube (the target) listed second.
        let text = include_str!("../../../configs/tasks/reaching.toml");
        let red = text
            .lines()
            .find(|l| l.contains("{ name = \"red_cube\""))
            .unwrap();
        let blue = text
            .lines()
            .find(|l| l.contains("{ name = \"blue_cube\""))
            .unwrap();
        let swapped = text.replacen(&format!("{red}\n{blue}"), &format!("{blue}\n{red}"), 1);
        assert_ne!(swapped, text);
        let task = TaskSpec::from_toml_str(&swapped, std::path::Path::new("swapped.toml")).unwrap();
        let mut e = SimEnv::new(&task, "blue_cube", Embodiment::Robot).unwrap();
        let mut seen = 0;
        for seed in 0..10 {
            let image = e.reset(seed).unwrap().image;
            let mask = e.target_mask();
            let shown: Vec<&[u8]> = image
                .pixels()
                .chunks_exact(3)
                .zip(&mask)
                .filter_map(|(rgb, m)| m.then_some(rgb))
                .collect();
            let red = shown
                .iter()
                .filter(|p| p[0] as u32 > 2 * p[1] as u32 && p[0] as u32 > 2 * p[2] as u32)
                .count();
            // Edge pixels blend with the cloth; the blue cube's would be none.
            assert!(
                red * 4 >= shown.len() * 3,
                "seed {seed}: {red} of {} target pixels are red",
                shown.len()
            );
            seen += usize::from(shown.len() > 50);
        }
        assert!(seen >= 3, "the red cube shows in only {seen} of 10 starts");
    }

    #[test]
    fn actions_of_the_wrong_space_are_rejected() {
        let mut e = env("reaching", "no_distractors", Embodiment::Robot);
        let bad = Action {
            delta_position: [0.0; 3],
            delta_rotation: Some([0.0; 3]),
            gripper: 1.0,
        };
        let err = e.step(&bad).unwrap_err().to_string();
        assert!(
            err.contains("reaching") && err.contains("PositionRotation"),
            "{err}"
        );
        let nan = Action::position([f32::NAN, 0.0, 0.0], 1.0);
        assert!(e.step(&nan).is_err());
    }

    #[test]
    fn six_dof_tasks_rotate_the_wrist_and_its_camera() {
        let text = include_str!("../../../configs/tasks/reaching.toml").replacen(
            "action_space = \"position\"",
            "action_space = \"position_rotation\"",
            1,
        );
        let task = TaskSpec::from_toml_str(&text, std::path::Path::new("six_dof.toml")).unwrap();
        let mut e = SimEnv::new(&task, "no_distractors", Embodiment::Robot).unwrap();
        let before = e.reset(4).unwrap();
        let turn = Action {
            delta_position: [0.0; 3],
            delta_rotation: Some([0.0, 0.0, 1.0]),
            gripper: 1.0,
        };
        let after = e.step(&turn).unwrap().observation;
        let forward = e.physics.world_from_wrist().rotation * Vec3::X;
        let yaw = forward.y.atan2(forward.x);
        assert!((yaw - MAX_ROTATION_STEP_RAD).abs() < 1e-3, "yaw {yaw}");
        assert_ne!(before.image, after.image);
        let mask = e.embodiment_mask();
        assert!(
            mask[40 * IMAGE_SIZE as usize..].iter().all(|m| !m),
            "the hand turns with its camera"
        );
    }

    #[test]
    fn grasp_state_follows_the_previous_action() {
        let mut e = env("cube_grasping", "white", Embodiment::Robot);
        assert_eq!(e.reset(1).unwrap().grasp_state, 1.0);
        let closed = e.step(&Action::position([0.0; 3], -1.0)).unwrap();
        assert_eq!(closed.observation.grasp_state, -1.0);
    }

    #[test]
    fn workspace_clamps_the_end_effector() {
        let mut e = env("cube_grasping", "white", Embodiment::Robot);
        e.reset(2).unwrap();
        for _ in 0..20 {
            e.step(&Action::position([1.0, 1.0, 1.0], 1.0)).unwrap();
        }
        let tcp = e.state().tcp_in_world_m;
        assert!(
            (tcp[0] - WORKSPACE_MAX[0]).abs() < 1e-3 && (tcp[2] - WORKSPACE_MAX[2]).abs() < 1e-3,
            "{tcp:?}"
        );
    }

    #[test]
    fn objects_start_inside_their_ranges_without_overlap() {
        let mut e = env("reaching", "both_distractors", Embodiment::Robot);
        for seed in 0..20 {
            e.reset(seed).unwrap();
            let s = e.state();
            for o in &s.objects {
                assert!(
                    o.position_m[0].abs() <= 0.25 && o.position_m[1].abs() <= 0.25,
                    "{o:?}"
                );
                assert!((o.position_m[2] - o.half_extents_m[2]).abs() < 1e-4);
            }
            for (i, a) in s.objects.iter().enumerate() {
                for b in &s.objects[i + 1..] {
                    let d = (a.position_m[0] - b.position_m[0])
                        .hypot(a.position_m[1] - b.position_m[1]);
                    assert!(
                        d > 0.05,
                        "seed {seed}: {} and {} overlap ({d})",
                        a.name,
                        b.name
                    );
                }
            }
        }
    }

    #[test]
    fn relative_objects_keep_their_offset_and_fixed_ones_stay() {
        let mut e = env("cube_pick_and_place", "white", Embodiment::Robot);
        for seed in 0..10 {
            e.reset(seed).unwrap();
            let s = e.state();
            let (cube, plate) = (&s.objects[0], &s.objects[1]);
            assert!(
                (plate.position_m[0] - cube.position_m[0]).abs() < 1e-5,
                "{s:?}"
            );
            assert!(
                (plate.position_m[1] - cube.position_m[1] + 0.16).abs() < 1e-5,
                "{s:?}"
            );
            assert!(plate.fixed && !cube.fixed);
            assert_eq!(s.onto, Some(1));
        }
        // Pushing down on the plate moves nothing.
        let start = e.state().objects[1].position_m;
        for _ in 0..10 {
            e.step(&Action::position([0.0, -0.6, -1.0], GRIPPER_CLOSE))
                .unwrap();
        }
        assert_eq!(e.state().objects[1].position_m, start);
    }

    #[test]
    fn a_place_counts_once_let_go_on_top_and_its_grasp_as_a_subtask() {
        use crate::collect::record_demo;
        use crate::demo::StyleGap;
        let mut e = env("cube_stacking", "blue_floral", Embodiment::Robot);
        let episode = record_demo(&mut e, 3, StyleGap::FULL).unwrap();
        assert_eq!(episode.success, Some(true));
        assert_eq!(e.subtasks_done(), [true]);
        let s = e.state();
        let (red, blue) = (&s.objects[0], &s.objects[1]);
        assert!(
            (red.position_m[2] - blue.position_m[2] - 0.05).abs() < 0.01,
            "{s:?}"
        );
        // Held above the blue cube, still closed: not placed; a new episode forgets the grasp.
        e.reset(3).unwrap();
        assert_eq!(e.subtasks_done(), [false]);
        assert!(!e.success());
        let step = e.step(&Action::position([0.0; 3], GRIPPER_CLOSE)).unwrap();
        assert!(!step.success);
        assert_eq!(e.subtasks_done(), [false]);
    }
}
