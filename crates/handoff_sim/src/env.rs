//! [`SimEnv`]: one task variant, one embodiment, driven by end-effector deltas at 5 Hz.
use crate::embodiment::{HandModel, Part, PartShape};
use crate::error::{Result, SimError};
use crate::physics::{BodyInit, BodyShape, Physics, PlateInit, WORKSPACE_MAX, WORKSPACE_MIN};
use crate::render::{texture, Camera, Geometry, Prim, Renderer, ResponseLut, Scene, TableLook};
use crate::task::{
    Background, ObjectSpec, PlacementRange, ShapeKind, SuccessSpec, TaskSpec, VariantSpec,
};
use handoff_core::{
    grasp_state_from_previous, Action, ActionSpace, Embodiment, Env, Observation, StepOutcome,
    IMAGE_SIZE,
};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rapier3d::math::{Pose, Rotation, Vec3};

/// Control rate of every task, Hz (the paper's 5 Hz).
pub const CONTROL_HZ: f32 = 5.0;
/// Length of one control step, seconds.
pub const CONTROL_PERIOD_S: f32 = 1.0 / CONTROL_HZ;
/// End-effector translation of a full (±1) action component, metres per control step.
pub const MAX_STEP_M: f32 = 0.045;
/// End-effector rotation of a full (±1) action component, radians per control step (6-DoF tasks).
pub const MAX_ROTATION_STEP_RAD: f32 = 0.2;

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
}

/// Privileged state, for scripted demonstrators and success checks.
#[derive(Clone, Debug, PartialEq)]
pub struct PrivilegedState {
    /// The point between the fingertips (x, y, z), metres.
    pub tcp_m: [f32; 3],
    /// Offset of each finger from the wrist axis, metres (small when closed).
    pub finger_offset_m: f32,
    /// The movable objects, in task-file order.
    pub objects: Vec<ObjectState>,
    /// Index in `objects` of the object the success criterion is about.
    pub target: usize,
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
    table: TableLook,
    lut: ResponseLut,
    renderer: Renderer,
    physics: Physics,
    shapes: Vec<BodyShape>,
    rest_heights: Vec<f32>,
    wrist_target: Pose,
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
        let hand = HandModel::of(embodiment);
        let table = table_look(&variant.background);
        let lut = ResponseLut::new(&hand.camera.response);
        let shapes: Vec<BodyShape> = variant.objects.iter().map(body_shape).collect();
        let mut env = SimEnv {
            task: task.clone(),
            physics: Physics::new(&hand, &[], None, Vec3::new(0.0, 0.0, 0.2), CONTROL_PERIOD_S),
            variant,
            embodiment,
            hand,
            target,
            table,
            lut,
            renderer: Renderer::new(IMAGE_SIZE as usize),
            rest_heights: vec![0.0; shapes.len()],
            shapes,
            wrist_target: Pose::IDENTITY,
            previous_action: None,
            steps: 0,
            scene: Scene {
                prims: Vec::new(),
                table: TableLook::Plain(Vec3::ONE),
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
        let objects = (0..self.shapes.len())
            .map(|i| self.object_state(i))
            .collect();
        PrivilegedState {
            tcp_m: self.physics.wrist_pose().translation.to_array(),
            finger_offset_m: self.physics.finger_offset(),
            objects,
            target: self.target,
            support_height_m: support_height(&self.variant.background),
        }
    }

    /// Whether each pixel of the last image shows the embodiment (row-major), for tests and masks.
    pub fn embodiment_mask(&self) -> Vec<bool> {
        self.renderer.hand_mask(&self.scene)
    }

    fn object_state(&self, i: usize) -> ObjectState {
        let pose = self.physics.object_pose(i);
        let half = match self.shapes[i] {
            BodyShape::Box(h) => h,
            BodyShape::Cylinder {
                radius,
                half_height,
            } => Vec3::new(radius, radius, half_height),
        };
        let forward = pose.rotation * Vec3::X;
        ObjectState {
            name: self.variant.objects[i].name.clone(),
            position_m: pose.translation.to_array(),
            yaw_rad: forward.y.atan2(forward.x),
            half_extents_m: half.to_array(),
            rest_height_m: self.rest_heights[i],
        }
    }

    fn judge(&self) -> bool {
        let pose = self.physics.object_pose(self.target);
        match &self.task.success {
            SuccessSpec::Reach { max_distance_m, .. } => {
                let tcp = self.physics.wrist_pose().translation;
                distance_to_shape(&pose, &self.shapes[self.target], tcp) <= *max_distance_m
            }
            SuccessSpec::Lift { min_lift_m, .. } => {
                pose.translation.z - self.rest_heights[self.target] >= *min_lift_m
            }
        }
    }

    fn observe(&mut self) -> Result<Observation> {
        self.scene = self.build_scene();
        let camera = Camera::on_wrist(self.physics.wrist_pose(), &self.hand.camera);
        let image = self
            .renderer
            .render(&self.scene, &camera, &self.lut)
            .map_err(|source| SimError::Frame {
                task: self.task.name.clone(),
                variant: self.variant.name.clone(),
                source,
            })?;
        Ok(Observation {
            image,
            grasp_state: grasp_state_from_previous(self.previous_action.as_ref()),
        })
    }

    fn build_scene(&self) -> Scene {
        let mut prims = Vec::with_capacity(self.shapes.len() + 12);
        for (i, shape) in self.shapes.iter().enumerate() {
            let color = Vec3::from(self.variant.objects[i].color);
            prims.push(Prim::new(
                geometry_of(shape),
                &self.physics.object_pose(i),
                color,
                false,
            ));
        }
        if let Background::Plate {
            color,
            radius_m,
            thickness_m,
            center_m,
            ..
        } = &self.variant.background
        {
            let pose =
                Pose::from_translation(Vec3::new(center_m[0], center_m[1], 0.5 * thickness_m));
            let disc = Geometry::Cylinder {
                radius: *radius_m,
                half_height: 0.5 * thickness_m,
            };
            prims.push(Prim::new(disc, &pose, Vec3::from(*color), false).without_shadow());
        }
        let [finger, thumb] = self.physics.finger_poses();
        push_parts(&mut prims, &self.hand.palm, self.physics.wrist_pose());
        push_parts(&mut prims, &self.hand.finger, &finger);
        push_parts(&mut prims, &self.hand.thumb, &thumb);
        Scene {
            prims,
            table: self.table.clone(),
        }
    }

    fn sample_world(&mut self, seed: u64) {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let start = &self.task.start;
        let z = start.z_m.unwrap_or([0.2, 0.2]);
        let tcp = Vec3::new(
            uniform(&mut rng, start.x_m),
            uniform(&mut rng, start.y_m),
            uniform(&mut rng, z),
        );
        let inits = self.place_objects(&mut rng);
        self.rest_heights = inits.iter().map(|o| o.pose.translation.z).collect();
        self.physics = Physics::new(
            &self.hand,
            &inits,
            plate_of(&self.variant.background),
            tcp,
            CONTROL_PERIOD_S,
        );
        self.wrist_target = Pose::from_translation(tcp);
    }

    fn place_objects(&self, rng: &mut ChaCha8Rng) -> Vec<BodyInit> {
        let mut placed: Vec<(Vec3, f32)> = Vec::new();
        let mut inits = Vec::with_capacity(self.shapes.len());
        for (spec, shape) in self.variant.objects.iter().zip(&self.shapes) {
            let radius = shape.footprint_radius();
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
            let yaw = uniform(rng, spec.yaw_deg).to_radians();
            let z = support_at(&self.variant.background, xy) + shape.half_height();
            let pose = Pose::from_parts(Vec3::new(xy.x, xy.y, z), Rotation::from_rotation_z(yaw));
            inits.push(BodyInit {
                shape: *shape,
                pose,
                density: spec.density_kg_m3,
                friction: spec.friction,
            });
        }
        inits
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
        let delta = Vec3::from(a.delta_position) * MAX_STEP_M;
        let translation = (self.wrist_target.translation + delta)
            .clamp(Vec3::from(WORKSPACE_MIN), Vec3::from(WORKSPACE_MAX));
        let rotation = match (self.task.action_space, a.delta_rotation) {
            (ActionSpace::PositionRotation, Some(r)) => {
                let [roll, pitch, yaw] = r.map(|v| v * MAX_ROTATION_STEP_RAD);
                let delta = Rotation::from_euler(rapier3d::glamx::EulerRot::ZYX, yaw, pitch, roll);
                (delta * self.wrist_target.rotation).normalize()
            }
            _ => self.wrist_target.rotation,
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
        self.observe()
    }

    fn step(&mut self, action: &Action) -> Result<StepOutcome> {
        self.check_action(action)?;
        self.wrist_target = self.next_wrist_target(action);
        self.physics.advance(self.wrist_target, action.closes());
        self.steps += 1;
        if !self.physics.is_finite() {
            return Err(SimError::PhysicsDiverged {
                task: self.task.name.clone(),
                variant: self.variant.name.clone(),
                step: self.steps,
            });
        }
        self.previous_action = Some(*action);
        let observation = self.observe()?;
        Ok(StepOutcome {
            observation,
            success: self.judge(),
        })
    }

    fn success(&self) -> bool {
        self.judge()
    }
}

fn push_parts(prims: &mut Vec<Prim>, parts: &[Part], body: &Pose) {
    for part in parts {
        let pose = Pose::from_parts(body.transform_point(part.offset), body.rotation);
        let geometry = match part.shape {
            PartShape::Box(h) => Geometry::Box(h),
            PartShape::Sphere(r) => Geometry::Sphere(r),
        };
        prims.push(Prim::new(geometry, &pose, part.color, true));
    }
}

fn body_shape(spec: &ObjectSpec) -> BodyShape {
    let half = Vec3::from(spec.size_m) * 0.5;
    match spec.shape {
        ShapeKind::Box => BodyShape::Box(half),
        ShapeKind::Cylinder => BodyShape::Cylinder {
            radius: half.x,
            half_height: half.z,
        },
    }
}

fn geometry_of(shape: &BodyShape) -> Geometry {
    match *shape {
        BodyShape::Box(h) => Geometry::Box(h),
        BodyShape::Cylinder {
            radius,
            half_height,
        } => Geometry::Cylinder {
            radius,
            half_height,
        },
    }
}

fn table_look(background: &Background) -> TableLook {
    match background {
        Background::Plain { color } => TableLook::plain(Vec3::from(*color)),
        Background::Floral { palette } => TableLook::Textured(texture::floral(*palette)),
        Background::Plate { table_color, .. } => TableLook::plain(Vec3::from(*table_color)),
    }
}

fn plate_of(background: &Background) -> Option<PlateInit> {
    match background {
        Background::Plate {
            radius_m,
            thickness_m,
            center_m,
            ..
        } => Some(PlateInit {
            center: *center_m,
            radius: *radius_m,
            thickness: *thickness_m,
        }),
        Background::Plain { .. } | Background::Floral { .. } => None,
    }
}

/// Height of the support surface at table point `xy`.
fn support_at(background: &Background, xy: Vec3) -> f32 {
    match background {
        Background::Plate {
            radius_m,
            thickness_m,
            center_m,
            ..
        } => {
            let d = (xy.x - center_m[0]).hypot(xy.y - center_m[1]);
            if d <= *radius_m {
                *thickness_m
            } else {
                0.0
            }
        }
        Background::Plain { .. } | Background::Floral { .. } => 0.0,
    }
}

fn support_height(background: &Background) -> f32 {
    match background {
        Background::Plate { thickness_m, .. } => *thickness_m,
        Background::Plain { .. } | Background::Floral { .. } => 0.0,
    }
}

/// Distance from `point` to the surface of `shape` at `pose` (0 inside).
fn distance_to_shape(pose: &Pose, shape: &BodyShape, point: Vec3) -> f32 {
    let local = pose.inverse_transform_point(point);
    match *shape {
        BodyShape::Box(h) => (local.abs() - h).max(Vec3::ZERO).length(),
        BodyShape::Cylinder {
            radius,
            half_height,
        } => {
            let radial = (local.x.hypot(local.y) - radius).max(0.0);
            let axial = (local.z.abs() - half_height).max(0.0);
            radial.hypot(axial)
        }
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

    fn env(task: &str, variant: &str, embodiment: Embodiment) -> SimEnv {
        let catalog = Catalog::builtin().unwrap();
        SimEnv::new(catalog.task(task).unwrap(), variant, embodiment).unwrap()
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
        let yaw = (e.physics.wrist_pose().rotation * Vec3::X)
            .y
            .atan2((e.physics.wrist_pose().rotation * Vec3::X).x);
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
        let tcp = e.state().tcp_m;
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
}
