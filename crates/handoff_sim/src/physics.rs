//! The rapier3d world: a table, movable objects, an optional fixed plate and a floating wrist with
//! two force-driven fingers.
//!
//! World frame: x forward, y left, z up, table top at z = 0. The wrist is kinematic and follows
//! a straight line to its target during each control period; the fingers are dynamic bodies on
//! prismatic joints whose force-based motors squeeze with a bounded force, so a grasp holds by
//! friction alone.
use crate::embodiment::{HandModel, Part, PartShape};
use rapier3d::math::{Pose, Vec3};
use rapier3d::prelude::{
    ColliderBuilder, ImpulseJointHandle, JointAxis, MotorModel, PhysicsWorld,
    PrismaticJointBuilder, RigidBodyBuilder, RigidBodyHandle,
};

/// Physics time step, seconds.
pub const PHYSICS_DT_S: f32 = 0.005;
/// Finger-motor stiffness, N/m (force-based).
const MOTOR_STIFFNESS: f32 = 3000.0;
/// Finger-motor damping, N·s/m (force-based).
const MOTOR_DAMPING: f32 = 40.0;
/// Friction of the finger pads.
const FINGER_FRICTION: f32 = 1.2;

/// Lower corner of the box the TCP is clamped to, metres (world frame).
pub const WORKSPACE_MIN: [f32; 3] = [-0.40, -0.40, 0.012];
/// Upper corner of the box the TCP is clamped to, metres (world frame).
pub const WORKSPACE_MAX: [f32; 3] = [0.40, 0.40, 0.36];

/// The geometry of a movable object, for physics and rendering.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) enum BodyShape {
    /// A box with these half extents.
    Box(Vec3),
    /// An upright cylinder (axis z).
    Cylinder {
        /// Radius, metres.
        radius: f32,
        /// Half height, metres.
        half_height: f32,
    },
}

impl BodyShape {
    /// Half the height of the shape (its centre's height when resting upright).
    pub fn half_height(&self) -> f32 {
        match *self {
            BodyShape::Box(h) => h.z,
            BodyShape::Cylinder { half_height, .. } => half_height,
        }
    }

    /// Radius of the shape's footprint on the table (bounding circle).
    pub fn footprint_radius(&self) -> f32 {
        match *self {
            BodyShape::Box(h) => (h.x * h.x + h.y * h.y).sqrt(),
            BodyShape::Cylinder { radius, .. } => radius,
        }
    }
}

/// A movable object to insert.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct BodyInit {
    pub shape: BodyShape,
    pub pose: Pose,
    pub density: f32,
    pub friction: f32,
}

/// A fixed round plate on the table.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct PlateInit {
    pub center: [f32; 2],
    pub radius: f32,
    pub thickness: f32,
}

/// The simulated world of one episode.
pub(crate) struct Physics {
    world: PhysicsWorld,
    wrist: RigidBodyHandle,
    fingers: [RigidBodyHandle; 2],
    joints: [ImpulseJointHandle; 2],
    objects: Vec<RigidBodyHandle>,
    substeps: usize,
    open_offset: f32,
    closed_offset: f32,
}

impl Physics {
    /// Builds the world with the wrist's TCP at `tcp`, fingers open.
    pub fn new(
        hand: &HandModel,
        objects: &[BodyInit],
        plate: Option<PlateInit>,
        tcp: Vec3,
        control_dt: f32,
    ) -> Physics {
        let mut world = PhysicsWorld::new();
        world.gravity = Vec3::new(0.0, 0.0, -9.81);
        world.integration_parameters.dt = PHYSICS_DT_S;
        world.integration_parameters.length_unit = 0.05;
        // One solver iteration per 5 ms step: the 40 steps of a control period are the substeps.
        world.integration_parameters.num_solver_iterations = 1;
        insert_table(&mut world, plate);
        let objects = objects
            .iter()
            .map(|o| insert_object(&mut world, o))
            .collect();
        let wrist = insert_wrist(&mut world, hand, tcp);
        let (fingers, joints) = insert_fingers(&mut world, hand, wrist, tcp);
        let substeps = (control_dt / PHYSICS_DT_S).round().max(1.0) as usize;
        Physics {
            world,
            wrist,
            fingers,
            joints,
            objects,
            substeps,
            open_offset: hand.open_offset_m,
            closed_offset: hand.closed_offset_m,
        }
    }

    /// Runs one control period: the wrist moves in a straight line from where it is to
    /// `target` (position and orientation), and the fingers are driven open or closed.
    pub fn advance(&mut self, target: Pose, close: bool) {
        self.set_grip(close);
        let start = *self.wrist_pose();
        for i in 1..=self.substeps {
            let s = i as f32 / self.substeps as f32;
            let translation = start.translation.lerp(target.translation, s);
            let rotation = start.rotation.slerp(target.rotation, s);
            if let Some(body) = self.world.bodies.get_mut(self.wrist) {
                body.set_next_kinematic_position(Pose::from_parts(translation, rotation));
            }
            self.world.step();
        }
    }

    fn set_grip(&mut self, close: bool) {
        // Closing aims past the touching point so the motor force, not its position, holds the grasp.
        let target = if close {
            self.closed_offset - 0.02
        } else {
            self.open_offset
        };
        for joint in self.joints {
            if let Some(j) = self.world.impulse_joints.get_mut(joint, true) {
                j.data
                    .set_motor_position(JointAxis::LinX, target, MOTOR_STIFFNESS, MOTOR_DAMPING);
            }
        }
    }

    /// The wrist (TCP) pose.
    pub fn wrist_pose(&self) -> &Pose {
        self.body_pose(self.wrist)
    }

    /// The poses of the +y finger and the −y finger (thumb) bodies.
    pub fn finger_poses(&self) -> [Pose; 2] {
        self.fingers.map(|f| *self.body_pose(f))
    }

    /// The pose of object `i` (in insertion order).
    pub fn object_pose(&self, i: usize) -> Pose {
        self.objects
            .get(i)
            .map(|h| *self.body_pose(*h))
            .unwrap_or(Pose::IDENTITY)
    }

    /// The current finger opening: offset of each finger body from the wrist axis, metres.
    pub fn finger_offset(&self) -> f32 {
        let wrist = self.wrist_pose();
        let [a, b] = self.finger_poses();
        let local = |p: &Pose| wrist.inverse_transform_point(p.translation).y;
        0.5 * (local(&a) - local(&b))
    }

    /// True when every body's state is finite.
    pub fn is_finite(&self) -> bool {
        self.world
            .bodies
            .iter()
            .all(|(_, b)| b.translation().is_finite() && b.rotation().is_finite())
    }

    fn body_pose(&self, handle: RigidBodyHandle) -> &Pose {
        static IDENTITY: Pose = Pose::IDENTITY;
        self.world
            .bodies
            .get(handle)
            .map(|b| b.position())
            .unwrap_or(&IDENTITY)
    }
}

fn insert_table(world: &mut PhysicsWorld, plate: Option<PlateInit>) {
    let table = world.insert_body(RigidBodyBuilder::fixed());
    let top = ColliderBuilder::cuboid(1.0, 1.0, 0.05)
        .translation(Vec3::new(0.0, 0.0, -0.05))
        .friction(0.8);
    world.insert_collider(top, Some(table));
    if let Some(p) = plate {
        let disc = ColliderBuilder::cylinder(0.5 * p.thickness, p.radius)
            .rotation(Vec3::new(std::f32::consts::FRAC_PI_2, 0.0, 0.0))
            .translation(Vec3::new(p.center[0], p.center[1], 0.5 * p.thickness))
            .friction(0.8);
        world.insert_collider(disc, Some(table));
    }
}

fn insert_object(world: &mut PhysicsWorld, init: &BodyInit) -> RigidBodyHandle {
    let body = RigidBodyBuilder::dynamic()
        .pose(init.pose)
        .linear_damping(0.05)
        .angular_damping(0.2);
    let collider = match init.shape {
        BodyShape::Box(h) => ColliderBuilder::cuboid(h.x, h.y, h.z),
        BodyShape::Cylinder {
            radius,
            half_height,
        } => ColliderBuilder::cylinder(half_height, radius).rotation(Vec3::new(
            std::f32::consts::FRAC_PI_2,
            0.0,
            0.0,
        )),
    };
    world
        .insert(body, collider.density(init.density).friction(init.friction))
        .0
}

fn insert_wrist(world: &mut PhysicsWorld, hand: &HandModel, tcp: Vec3) -> RigidBodyHandle {
    let wrist = world.insert_body(RigidBodyBuilder::kinematic_position_based().translation(tcp));
    for part in &hand.palm {
        world.insert_collider(part_collider(part, 1000.0), Some(wrist));
    }
    wrist
}

fn insert_fingers(
    world: &mut PhysicsWorld,
    hand: &HandModel,
    wrist: RigidBodyHandle,
    tcp: Vec3,
) -> ([RigidBodyHandle; 2], [ImpulseJointHandle; 2]) {
    let sides = [(1.0f32, &hand.finger), (-1.0f32, &hand.thumb)];
    let mut bodies = [wrist; 2];
    let mut joints = Vec::with_capacity(2);
    for (i, (sign, parts)) in sides.into_iter().enumerate() {
        let origin = tcp + Vec3::new(0.0, sign * hand.open_offset_m, hand.finger_height_m);
        let body = world.insert_body(
            RigidBodyBuilder::dynamic()
                .translation(origin)
                .gravity_scale(0.0)
                .can_sleep(false),
        );
        // One box around all of a finger's parts: the contact is the same where it matters (the
        // inner face) and the narrow phase has a single shape per finger to test.
        let hull = bounding_box(parts);
        let volume = part_volume(&hull);
        world.insert_collider(
            part_collider(&hull, hand.finger_mass_kg / volume).friction(FINGER_FRICTION),
            Some(body),
        );
        let joint = PrismaticJointBuilder::new(Vec3::new(0.0, sign, 0.0))
            .local_anchor1(Vec3::new(0.0, 0.0, hand.finger_height_m))
            .local_anchor2(Vec3::ZERO)
            .limits([hand.closed_offset_m, hand.open_offset_m])
            .motor_model(MotorModel::ForceBased)
            .motor_position(hand.open_offset_m, MOTOR_STIFFNESS, MOTOR_DAMPING)
            .motor_max_force(hand.max_force_n)
            .contacts_enabled(false);
        joints.push(world.insert_impulse_joint(wrist, body, joint));
        bodies[i] = body;
    }
    (bodies, [joints[0], joints[1]])
}

fn part_collider(part: &Part, density: f32) -> ColliderBuilder {
    let builder = match part.shape {
        PartShape::Box(h) => ColliderBuilder::cuboid(h.x, h.y, h.z),
        PartShape::Sphere(r) => ColliderBuilder::ball(r),
    };
    builder.translation(part.offset).density(density)
}

/// The box part that bounds `parts` (in their common body frame).
fn bounding_box(parts: &[Part]) -> Part {
    let (mut lo, mut hi) = (Vec3::splat(f32::INFINITY), Vec3::splat(f32::NEG_INFINITY));
    for part in parts {
        let half = match part.shape {
            PartShape::Box(h) => h,
            PartShape::Sphere(r) => Vec3::splat(r),
        };
        lo = lo.min(part.offset - half);
        hi = hi.max(part.offset + half);
    }
    let color = parts.first().map(|p| p.color).unwrap_or(Vec3::ONE);
    Part {
        shape: PartShape::Box((hi - lo) * 0.5),
        offset: (hi + lo) * 0.5,
        color,
    }
}

fn part_volume(part: &Part) -> f32 {
    match part.shape {
        PartShape::Box(h) => 8.0 * h.x * h.y * h.z,
        PartShape::Sphere(r) => 4.0 / 3.0 * std::f32::consts::PI * r * r * r,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use handoff_core::Embodiment;

    fn cube_at(x: f32, y: f32, z: f32) -> BodyInit {
        BodyInit {
            shape: BodyShape::Box(Vec3::splat(0.025)),
            pose: Pose::from_translation(Vec3::new(x, y, z)),
            density: 600.0,
            friction: 0.9,
        }
    }

    fn world_with_cube(embodiment: Embodiment, cube_z: f32, tcp: Vec3) -> Physics {
        Physics::new(
            &HandModel::of(embodiment),
            &[cube_at(0.0, 0.0, cube_z)],
            None,
            tcp,
            0.2,
        )
    }

    #[test]
    fn objects_fall_and_rest_on_the_table() {
        let far = Vec3::new(0.3, 0.3, 0.3);
        let mut physics = world_with_cube(Embodiment::Robot, 0.2, far);
        let mut lowest = f32::INFINITY;
        for _ in 0..10 {
            physics.advance(Pose::from_translation(far), false);
            lowest = lowest.min(physics.object_pose(0).translation.z);
        }
        let z = physics.object_pose(0).translation.z;
        assert!((z - 0.025).abs() < 0.002, "cube rests at z = {z}");
        assert!(lowest > 0.012, "cube tunnelled to {lowest}");
    }

    #[test]
    fn objects_stack() {
        let far = Vec3::new(0.3, 0.3, 0.3);
        let objects = [cube_at(0.0, 0.0, 0.025), cube_at(0.003, 0.0, 0.08)];
        let mut physics = Physics::new(&HandModel::of(Embodiment::Robot), &objects, None, far, 0.2);
        for _ in 0..10 {
            physics.advance(Pose::from_translation(far), false);
        }
        let top = physics.object_pose(1).translation.z;
        assert!((top - 0.075).abs() < 0.003, "top cube at z = {top}");
    }

    #[test]
    fn friction_grasp_holds_the_cube_while_lifting() {
        for embodiment in [Embodiment::Robot, Embodiment::Human] {
            let tcp = Vec3::new(0.0, 0.0, 0.015);
            let mut physics = world_with_cube(embodiment, 0.025, tcp);
            physics.advance(Pose::from_translation(tcp), true);
            physics.advance(Pose::from_translation(tcp), true);
            let mut target = tcp;
            for _ in 0..6 {
                target.z += 0.04;
                physics.advance(Pose::from_translation(target), true);
            }
            let cube = physics.object_pose(0).translation;
            assert!(
                cube.z > 0.2,
                "{embodiment:?}: cube at {cube:?}, wrist at {target:?}"
            );
            assert!(
                (cube.z - (target.z + 0.01)).abs() < 0.02,
                "{embodiment:?}: cube slipped to {cube:?}"
            );
            // Opening drops it.
            for _ in 0..5 {
                physics.advance(Pose::from_translation(target), false);
            }
            let dropped = physics.object_pose(0).translation.z;
            assert!(
                dropped < 0.03,
                "{embodiment:?}: cube did not drop: {dropped}"
            );
        }
    }

    #[test]
    fn fingers_open_and_close() {
        let tcp = Vec3::new(0.0, 0.0, 0.2);
        let mut physics = world_with_cube(Embodiment::Robot, 0.025, tcp);
        let model = HandModel::of(Embodiment::Robot);
        physics.advance(Pose::from_translation(tcp), false);
        assert!(
            (physics.finger_offset() - model.open_offset_m).abs() < 0.003,
            "{}",
            physics.finger_offset()
        );
        physics.advance(Pose::from_translation(tcp), true);
        assert!(
            (physics.finger_offset() - model.closed_offset_m).abs() < 0.003,
            "{}",
            physics.finger_offset()
        );
    }
}
