//! The rapier3d world: a table, movable objects, an optional fixed plate and a floating wrist with
//! two force-driven fingers.
//!
//! World frame: x forward, y left, z up, table top at z = 0. The wrist is kinematic and follows
//! a straight line to its target during each control period; the fingers are dynamic bodies on
//! prismatic joints whose force-based motors squeeze with a bounded force, so a grasp holds by
//! friction alone.
use crate::embodiment::{HandModel, Part};
use crate::shape::Shape;
use crate::task::Plate;
use rapier3d::math::{Pose, Vec3};
use rapier3d::prelude::{
    ColliderBuilder, ImpulseJointHandle, JointAxis, MotorModel, PhysicsWorld,
    PrismaticJointBuilder, RigidBodyBuilder, RigidBodyHandle,
};

/// Physics time step, seconds (revision 9; was 5 ms). Each step runs four solver iterations of
/// 2.5 ms, finer than rapier's default of four in 1/60 s, and a 5 Hz control step costs 20
/// physics steps instead of 40 (toy packing's 4 Hz, 25).
pub const PHYSICS_DT_S: f32 = 0.01;
/// Natural frequency of the contacts between moving bodies, Hz (rapier's default is 30; a
/// contact with a fixed body, the table or a plate, is twice as stiff, as in rapier). rapier's
/// soft contacts give way under a steady push by more the longer the step. The expert grasping a
/// cube (seed 0) pressed it 3.1 mm into the table at 5 ms and 30 Hz (revision 8), and its squeeze
/// took five control steps to settle. At 10 ms and 30 Hz it took seven, longer than a person
/// holds a pinch. At 10 ms and 45 Hz it presses the cube 0.5 mm in and settles in three.
const CONTACT_HZ: f32 = 45.0;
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

/// A movable object to insert.
#[derive(Clone, Debug, PartialEq)]
pub(crate) struct BodyInit {
    /// Its solids: each shape and where it sits in the body's frame.
    pub parts: Vec<(Shape, Vec3)>,
    pub world_from_body: Pose,
    pub density_kg_m3: f32,
    pub friction: f32,
    /// Fixed to the table (a plate to place things on).
    pub fixed: bool,
}

/// The simulated world of one episode.
pub(crate) struct Physics {
    world: PhysicsWorld,
    wrist: RigidBodyHandle,
    fingers: [RigidBodyHandle; 2],
    joints: [ImpulseJointHandle; 2],
    objects: Vec<RigidBodyHandle>,
    substeps: usize,
    open_offset_m: f32,
    closed_offset_m: f32,
    /// Where the finger motors aim now: it travels towards the commanded grip at
    /// `finger_speed_m_s`, so the fingers close and open at a gripper's pace.
    grip_target_m: f32,
    finger_speed_m_s: f32,
}

impl Physics {
    /// Builds the world with the wrist's TCP at `tcp_in_world`, upright, fingers open,
    /// stepping `control_dt_s` per [`Physics::advance`].
    pub fn new(
        hand: &HandModel,
        objects: &[BodyInit],
        plate: Option<Plate>,
        tcp_in_world: Vec3,
        control_dt_s: f32,
    ) -> Physics {
        let world_from_tcp = Pose::from_translation(tcp_in_world);
        Physics::new_posed(hand, objects, plate, world_from_tcp, control_dt_s)
    }

    /// [`Physics::new`] with the wrist at `world_from_tcp` (turned, for 6-DoF tasks).
    pub fn new_posed(
        hand: &HandModel,
        objects: &[BodyInit],
        plate: Option<Plate>,
        world_from_tcp: Pose,
        control_dt_s: f32,
    ) -> Physics {
        let mut world = PhysicsWorld::new();
        world.gravity = Vec3::new(0.0, 0.0, -9.81);
        world.integration_parameters.dt = PHYSICS_DT_S;
        world.integration_parameters.length_unit = 0.05;
        // Four solver iterations per step: with one (at 5 ms), the finger joints and contacts gave
        // way under a slow squeeze and a turned cube popped out of the closing fingers.
        world.integration_parameters.num_solver_iterations = 4;
        world
            .integration_parameters
            .contact_softness
            .natural_frequency = CONTACT_HZ;
        world
            .integration_parameters
            .static_contact_softness
            .natural_frequency = 2.0 * CONTACT_HZ;
        insert_table(&mut world, plate);
        let objects = objects
            .iter()
            .map(|o| insert_object(&mut world, o))
            .collect();
        let wrist = insert_wrist(&mut world, hand, world_from_tcp);
        let (fingers, joints) = insert_fingers(&mut world, hand, wrist, world_from_tcp);
        let substeps = (control_dt_s / PHYSICS_DT_S).round().max(1.0) as usize;
        Physics {
            world,
            wrist,
            fingers,
            joints,
            objects,
            substeps,
            open_offset_m: hand.open_offset_m,
            closed_offset_m: hand.closed_offset_m,
            grip_target_m: hand.open_offset_m,
            finger_speed_m_s: hand.finger_speed_m_s,
        }
    }

    /// Runs one control period: the wrist moves in a straight line from where it is to
    /// `world_from_wrist_target` (position and orientation), and the fingers are driven open or
    /// closed.
    pub fn advance(&mut self, world_from_wrist_target: Pose, close: bool) {
        let start = *self.world_from_wrist();
        let target = world_from_wrist_target;
        for i in 1..=self.substeps {
            self.set_grip(close);
            let s = i as f32 / self.substeps as f32;
            let translation = start.translation.lerp(target.translation, s);
            let rotation = start.rotation.slerp(target.rotation, s);
            self.world
                .bodies
                .get_mut(self.wrist)
                .expect("the wrist body is inserted at construction and never removed")
                .set_next_kinematic_position(Pose::from_parts(translation, rotation));
            self.world.step();
        }
    }

    /// Moves the finger motors' target one physics step towards open or closed.
    fn set_grip(&mut self, close: bool) {
        // Closing aims past the touching point so the motor force, not its position, holds the
        // grasp; opening starts from where the fingers are, not from that aim.
        let (from, goal) = if close {
            (self.grip_target_m, self.closed_offset_m - 0.02)
        } else {
            (
                self.grip_target_m.max(self.finger_offset_m()),
                self.open_offset_m,
            )
        };
        let step = self.finger_speed_m_s * PHYSICS_DT_S;
        let target_m = from + (goal - from).clamp(-step, step);
        if target_m == self.grip_target_m {
            return;
        }
        self.grip_target_m = target_m;
        for joint in self.joints {
            self.world
                .impulse_joints
                .get_mut(joint, true)
                .expect("the finger joints are inserted at construction and never removed")
                .data
                .set_motor_position(
                    JointAxis::LinX,
                    self.grip_target_m,
                    MOTOR_STIFFNESS,
                    MOTOR_DAMPING,
                );
        }
    }

    /// The wrist pose in the world (its origin is the TCP).
    pub fn world_from_wrist(&self) -> &Pose {
        self.world_from_body(self.wrist)
    }

    /// The world poses of the +y finger and the −y finger (thumb) bodies.
    pub fn world_from_fingers(&self) -> [Pose; 2] {
        self.fingers.map(|f| *self.world_from_body(f))
    }

    /// The world pose of object `i` (in insertion order).
    ///
    /// # Panics
    /// When there is no object `i`: callers index the objects they inserted.
    pub fn world_from_object(&self, i: usize) -> Pose {
        let handle = self.objects.get(i).unwrap_or_else(|| {
            panic!(
                "object {i} does not exist: the world holds {} objects",
                self.objects.len()
            )
        });
        *self.world_from_body(*handle)
    }

    /// The current finger opening: offset of each finger body from the wrist axis, metres.
    pub fn finger_offset_m(&self) -> f32 {
        let world_from_wrist = self.world_from_wrist();
        let [a, b] = self.world_from_fingers();
        let y_in_wrist = |p: &Pose| world_from_wrist.inverse_transform_point(p.translation).y;
        0.5 * (y_in_wrist(&a) - y_in_wrist(&b))
    }

    /// True when every body's state is finite.
    pub fn is_finite(&self) -> bool {
        self.world
            .bodies
            .iter()
            .all(|(_, b)| b.translation().is_finite() && b.rotation().is_finite())
    }

    /// The world pose of a body this world inserted (bodies are never removed).
    fn world_from_body(&self, handle: RigidBodyHandle) -> &Pose {
        self.world
            .bodies
            .get(handle)
            .unwrap_or_else(|| panic!("rigid body {handle:?} is missing from the world"))
            .position()
    }
}

/// A collider of `shape`, centred on its body's origin (rapier's cylinders stand along y: ours
/// are turned upright, along z).
fn collider(shape: &Shape) -> ColliderBuilder {
    match *shape {
        Shape::Box {
            half_extents_m: [x, y, z],
        } => ColliderBuilder::cuboid(x, y, z),
        Shape::Sphere { radius_m } => ColliderBuilder::ball(radius_m),
        Shape::Cylinder {
            radius_m,
            half_height_m,
        } => ColliderBuilder::cylinder(half_height_m, radius_m).rotation(Vec3::new(
            std::f32::consts::FRAC_PI_2,
            0.0,
            0.0,
        )),
    }
}

fn insert_table(world: &mut PhysicsWorld, plate: Option<Plate>) {
    let table = world.insert_body(RigidBodyBuilder::fixed());
    let top = ColliderBuilder::cuboid(1.0, 1.0, 0.05)
        .translation(Vec3::new(0.0, 0.0, -0.05))
        .friction(0.8);
    world.insert_collider(top, Some(table));
    if let Some(p) = plate {
        let disc = collider(&p.shape())
            .translation(Vec3::new(p.center_m[0], p.center_m[1], 0.5 * p.thickness_m))
            .friction(0.8);
        world.insert_collider(disc, Some(table));
    }
}

fn insert_object(world: &mut PhysicsWorld, init: &BodyInit) -> RigidBodyHandle {
    let body = if init.fixed {
        RigidBodyBuilder::fixed()
    } else {
        RigidBodyBuilder::dynamic()
    };
    let body = body
        .pose(init.world_from_body)
        .linear_damping(0.05)
        .angular_damping(0.2);
    let part = |(shape, offset): &(Shape, Vec3)| {
        let c = collider(shape)
            .density(init.density_kg_m3)
            .friction(init.friction);
        if *offset == Vec3::ZERO {
            c
        } else {
            c.translation(*offset)
        }
    };
    let (first, rest) = init
        .parts
        .split_first()
        .expect("task validation gives every object a part");
    let handle = world.insert(body, part(first)).0;
    for p in rest {
        world.insert_collider(part(p), Some(handle));
    }
    handle
}

fn insert_wrist(
    world: &mut PhysicsWorld,
    hand: &HandModel,
    world_from_tcp: Pose,
) -> RigidBodyHandle {
    let wrist =
        world.insert_body(RigidBodyBuilder::kinematic_position_based().pose(world_from_tcp));
    for part in &hand.palm {
        world.insert_collider(part_collider(part, 1000.0), Some(wrist));
    }
    wrist
}

fn insert_fingers(
    world: &mut PhysicsWorld,
    hand: &HandModel,
    wrist: RigidBodyHandle,
    world_from_tcp: Pose,
) -> ([RigidBodyHandle; 2], [ImpulseJointHandle; 2]) {
    let sides = [(1.0f32, &hand.finger), (-1.0f32, &hand.thumb)];
    let mut bodies = [wrist; 2];
    let mut joints = Vec::with_capacity(2);
    for (i, (sign, parts)) in sides.into_iter().enumerate() {
        let local = Vec3::new(0.0, sign * hand.open_offset_m, hand.finger_height_m);
        let origin = world_from_tcp.transform_point(local);
        let body = world.insert_body(
            RigidBodyBuilder::dynamic()
                .pose(Pose::from_parts(origin, world_from_tcp.rotation))
                .gravity_scale(0.0)
                .can_sleep(false),
        );
        // One box around all of a finger's parts: the contact is the same where it matters (the
        // inner face) and the narrow phase has a single shape per finger to test.
        let hull = bounding_box(parts);
        let volume_m3 = hull.shape.volume_m3();
        world.insert_collider(
            part_collider(&hull, hand.finger_mass_kg / volume_m3).friction(FINGER_FRICTION),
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

fn part_collider(part: &Part, density_kg_m3: f32) -> ColliderBuilder {
    collider(&part.shape)
        .translation(part.center_in_body)
        .density(density_kg_m3)
}

/// The box part that bounds `parts` (in their common body frame), coloured like the first.
///
/// # Panics
/// When `parts` is empty: every finger has at least one part.
fn bounding_box(parts: &[Part]) -> Part {
    let first = parts.first().expect("a finger has at least one part");
    let (mut lo, mut hi) = (Vec3::splat(f32::INFINITY), Vec3::splat(f32::NEG_INFINITY));
    for part in parts {
        let half = part.shape.half_extents();
        lo = lo.min(part.center_in_body - half);
        hi = hi.max(part.center_in_body + half);
    }
    Part {
        shape: Shape::Box {
            half_extents_m: ((hi - lo) * 0.5).to_array(),
        },
        center_in_body: (hi + lo) * 0.5,
        color: first.color,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use handoff_core::Embodiment;

    fn cube_at(x: f32, y: f32, z: f32) -> BodyInit {
        BodyInit {
            parts: vec![(
                Shape::Box {
                    half_extents_m: [0.025; 3],
                },
                Vec3::ZERO,
            )],
            world_from_body: Pose::from_translation(Vec3::new(x, y, z)),
            density_kg_m3: 600.0,
            friction: 0.9,
            fixed: false,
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
            lowest = lowest.min(physics.world_from_object(0).translation.z);
        }
        let z = physics.world_from_object(0).translation.z;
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
        let top = physics.world_from_object(1).translation.z;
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
            let cube = physics.world_from_object(0).translation;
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
            let dropped = physics.world_from_object(0).translation.z;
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
            (physics.finger_offset_m() - model.open_offset_m).abs() < 0.003,
            "{}",
            physics.finger_offset_m()
        );
        // A gripper's pace: 4 cm of travel at 5 cm/s takes four 0.2 s control periods.
        physics.advance(Pose::from_translation(tcp), true);
        let after_one = physics.finger_offset_m();
        let expected = model.open_offset_m - model.finger_speed_m_s * 0.2;
        assert!(
            (after_one - expected).abs() < 0.003,
            "{after_one} after one period"
        );
        for _ in 0..4 {
            physics.advance(Pose::from_translation(tcp), true);
        }
        assert!(
            (physics.finger_offset_m() - model.closed_offset_m).abs() < 0.003,
            "{}",
            physics.finger_offset_m()
        );
        // Opening starts from where the fingers are, not from the motor's aim past them.
        physics.advance(Pose::from_translation(tcp), false);
        let opened = physics.finger_offset_m() - model.closed_offset_m;
        assert!(
            (opened - model.finger_speed_m_s * 0.2).abs() < 0.003,
            "opened {opened} in one period"
        );
    }
}
