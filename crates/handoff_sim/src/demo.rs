//! Scripted demonstrators that act from privileged state.
//!
//! The robot expert moves at full speed along straight lines: above the target, down, close,
//! lift (grasping; then over the support, down, open for a placement) or straight to just above
//! the target (reaching), climbing first over any fixed obstacle in the way. The human demonstrator solves
//! the same tasks in its own style: a bell-shaped speed profile (slow start, slow finish), the
//! occasional pause, hand tremor, a diagonal descent, a pinch about halfway up the object, a
//! little off centre (so the closing fingers push the object into place), and a longer squeeze
//! before lifting. [`Habits`] hold the approach, aim, height and squeeze; play varies them. Both
//! notice a missed grasp (the object stays down while the hand rises), open and try again.
//!
//! How far the person's style sits from the robot expert's is a knob, the [`StyleGap`]: 0 is a
//! person who moves exactly like the scripted expert (the paper's demonstrators were the same
//! people who teleoperated the robot), 1 (the default) the full style above; in between, every
//! habit, the pace, the slow-down near the goal, the pauses and the tremor are interpolated.
use crate::env::{ObjectState, PrivilegedState, MAX_ROTATION_STEP_RAD, MAX_STEP_M};
use crate::task::SuccessSpec;
use handoff_core::seed::{derive_seed, SeedStream};
use handoff_core::{Action, Embodiment, GRIPPER_CLOSE, GRIPPER_OPEN};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rapier3d::glamx::EulerRot;
use rapier3d::math::Rotation;

/// How differently the simulated person demonstrates from the robot expert, within [0, 1]:
/// 0 moves exactly like the expert, 1 is the full human style (slower, bell-shaped speed,
/// pauses, tremor, diagonal descent, a higher, off-centre pinch, a longer squeeze).
#[derive(Clone, Copy, Debug, PartialEq, PartialOrd)]
pub struct StyleGap(f32);

impl StyleGap {
    /// The full human style (the default).
    pub const FULL: StyleGap = StyleGap(1.0);
    /// No gap: the person demonstrates as the robot expert does.
    pub const NONE: StyleGap = StyleGap(0.0);

    /// A gap of `value`; `None` unless it is finite and within [0, 1].
    pub fn new(value: f32) -> Option<StyleGap> {
        (value.is_finite() && (0.0..=1.0).contains(&value)).then_some(StyleGap(value))
    }

    /// The value, within [0, 1].
    pub fn value(self) -> f32 {
        self.0
    }

    /// The value to record in a dataset's metadata or a stage key: none at the default full
    /// gap, so data collected without the knob reads and keys as it always did.
    pub fn recorded(self) -> Option<f32> {
        (self != StyleGap::FULL).then_some(self.0)
    }

    /// `robot` at gap 0, `human` at gap 1, linear between (exact at both ends).
    fn mix(self, robot: f32, human: f32) -> f32 {
        robot * (1.0 - self.0) + human * self.0
    }
}

impl Default for StyleGap {
    fn default() -> Self {
        StyleGap::FULL
    }
}

/// Who is demonstrating.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum DemoStyle {
    /// A scripted robot expert: fast, straight, noiseless.
    Robot,
    /// A simulated person, this far from the expert's style.
    Human(StyleGap),
}

impl DemoStyle {
    /// The style of whoever holds the camera: the scripted expert for the robot, the
    /// simulated person with `gap` for the human hand.
    pub fn of(embodiment: Embodiment, gap: StyleGap) -> DemoStyle {
        match embodiment {
            Embodiment::Robot => DemoStyle::Robot,
            Embodiment::Human => DemoStyle::Human(gap),
        }
    }

    /// The gap to the expert's style (0 for the expert itself).
    fn gap(self) -> StyleGap {
        match self {
            DemoStyle::Robot => StyleGap::NONE,
            DemoStyle::Human(gap) => gap,
        }
    }
}

/// Phases of a grasp.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Phase {
    Approach,
    Descend,
    Squeeze(u8),
    Lift,
    /// Holding the object up, moving it over the transfer region (`transfer` tasks).
    Carry,
    /// The grasp missed: open and back off before approaching again.
    Reopen(u8),
    /// Holding the object over its support, lowering it onto it (`place` tasks).
    Lower,
    /// Opening the gripper with the object on its support.
    Release(u8),
    /// Backing off upwards, open, after a release.
    Retreat(u8),
}

/// A scripted demonstrator for the `reach`, `lift`, `transfer` and `place` criteria.
#[derive(Clone, Debug)]
pub struct Demonstrator {
    style: DemoStyle,
    success: SuccessSpec,
    phase: Phase,
    rng: ChaCha8Rng,
    pause_left: u8,
    /// Fraction of full speed this demonstrator moves at (1 for the expert).
    pace: f32,
    habits: Habits,
    /// This attempt's aiming error (x, y), metres.
    aim_offset: [f32; 2],
    /// Where a held object's centre hangs from the fingertips (x, y), smoothed, metres.
    hold_offset_m: [f32; 2],
    /// The fingers' offset at the last grasping step, metres: a squeeze lasts until they stop.
    last_finger_offset_m: f32,
}

/// How a demonstrator approaches and closes on an object.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Habits {
    /// Control steps spent closing the gripper, holding still, before lifting (at least: a
    /// squeeze also lasts until the fingers have stopped closing).
    pub squeeze_steps: u8,
    /// Control steps spent opening the gripper, holding still, before backing off a placed
    /// object.
    pub release_steps: u8,
    /// Descend diagonally towards the object, this many metres of height per metre still to go
    /// sideways, instead of holding height until above it (0).
    pub approach_slope: f32,
    /// Largest aiming error (x, y), metres: each attempt closes this far, at most, from the
    /// object's centre, so the closing fingers push the object into the grip (it visibly slides
    /// and turns into place).
    pub aim_error_m: [f32; 2],
    /// Fingertip height above the object's bottom when closing, metres: the robot's long
    /// fingers go low; a person pinches a cube about halfway up.
    pub grasp_height_m: f32,
}

impl Habits {
    /// The habits of a style: the robot expert closes after a straight approach for as long as
    /// its slow fingers take (four or five steps) and releases for one; the person (at the
    /// full gap) squeezes for four steps after a diagonal approach, about as long as the
    /// gripper needs although the hand shuts within one, pinching higher and a little off
    /// centre, and releases for two. In between, each is interpolated (three squeeze steps and
    /// two release steps at gap 0.5).
    pub fn of(style: DemoStyle) -> Habits {
        let gap = style.gap();
        Habits {
            squeeze_steps: gap.mix(1.0, PERSON_SQUEEZE_STEPS).round() as u8,
            release_steps: 1 + u8::from(gap.value() >= 0.5),
            approach_slope: gap.mix(0.0, 0.6),
            aim_error_m: [gap.mix(0.0, 0.005), gap.mix(0.0, 0.010)],
            grasp_height_m: gap.mix(0.012, 0.022),
        }
    }
}

/// How long the person holds a pinch before lifting, control steps (at the full gap). A
/// person's hand shuts within a step; the robot expert, waiting for its fingers, lifts four or
/// five steps after closing. With the person lifting after two, a policy trained on both
/// lifted before the gripper had closed and lost 14-17 points on the robot demos' own table
/// (simulator revision 6).
const PERSON_SQUEEZE_STEPS: f32 = 4.0;
/// How far above the target's top the fingertips stop when reaching, metres.
const REACH_CLEARANCE_M: f32 = 0.012;
/// Height above the object's top at which the approach ends, metres.
const HOVER_M: f32 = 0.05;
/// Rise beyond the criterion's `min_lift_m` before a transfer carries the object sideways, metres.
const CARRY_MARGIN_M: f32 = 0.03;
/// How far the bottom of an object to place clears its support's top while carried, metres.
const PLACE_CLEARANCE_M: f32 = 0.03;
/// Height of an object's bottom above its support at which it is let go, metres.
const RELEASE_HEIGHT_M: f32 = 0.008;
/// Finger travel per control step below which a squeeze has closed, metres.
const FINGERS_SETTLED_M: f32 = 0.001;
/// How much wider than shut on nothing the fingers stand while they hold something, metres.
const HOLDING_MARGIN_M: f32 = 0.004;
/// Height of an object's bottom above an open box's rim at which it is dropped in, metres.
const DROP_HEIGHT_M: f32 = 0.02;

/// The fingertip height above the object's bottom for a grasp: the habit's, but no higher than
/// the object allows (`max_grip_height_m` of the task file: a towel is pinched low).
fn pinch_height_m(habit_m: f32, object: &ObjectState) -> f32 {
    object
        .max_grip_height_m
        .map_or(habit_m, |max| habit_m.min(max))
}

impl Demonstrator {
    /// A demonstrator of `style` for a task judged by `success`, with its own random stream
    /// ([`SeedStream::Demonstrator`] of `seed`).
    pub fn new(style: DemoStyle, success: &SuccessSpec, seed: u64) -> Demonstrator {
        let mut rng = ChaCha8Rng::seed_from_u64(derive_seed(seed, SeedStream::Demonstrator));
        let pace = match style {
            DemoStyle::Robot => 1.0,
            DemoStyle::Human(gap) => gap.mix(1.0, rng.random_range(0.6..0.85)),
        };
        let habits = Habits::of(style);
        let mut demonstrator = Demonstrator {
            style,
            success: success.clone(),
            phase: Phase::Approach,
            rng,
            pause_left: 0,
            pace,
            habits,
            aim_offset: [0.0; 2],
            hold_offset_m: [0.0; 2],
            last_finger_offset_m: f32::INFINITY,
        };
        demonstrator.new_aim();
        demonstrator
    }

    /// The same demonstrator with other approach, aim and squeeze habits (play varies them).
    pub fn with_habits(mut self, habits: Habits) -> Demonstrator {
        self.habits = habits;
        self.new_aim();
        self
    }

    /// Draws the aiming error of the next grasp attempt.
    fn new_aim(&mut self) {
        let [ex, ey] = self.habits.aim_error_m;
        let mut draw = |e: f32| {
            if e > 0.0 {
                self.rng.random_range(-e..e)
            } else {
                0.0
            }
        };
        self.aim_offset = [draw(ex), draw(ey)];
    }

    /// The next action given the world's privileged state. In a 6-DoF task (the state says how
    /// the wrist is turned) the action also turns the wrist back upright, where every grasp and
    /// placement is made.
    pub fn act(&mut self, state: &PrivilegedState) -> Action {
        let mut action = match self.success {
            SuccessSpec::Reach { .. } => self.reach(state),
            SuccessSpec::Lift { .. } | SuccessSpec::Transfer { .. } => self.grasp(state),
            SuccessSpec::Place { .. } => self.place(state),
        };
        if let Some(rotation) = state.wrist_rotation {
            let gap = self.style.gap().value();
            let turn = upright_turn(rotation).map(|r| {
                (self.pace * r + self.rng.random_range(-0.06..0.06) * gap).clamp(-1.0, 1.0)
            });
            action.delta_rotation = Some(turn);
        }
        action
    }

    /// A grasp, then: lift until the object clears its support, carry it over the support,
    /// lower it onto it, open and back off (trying again from the approach if it did not stay).
    fn place(&mut self, state: &PrivilegedState) -> Action {
        let Some(onto) = state.onto else {
            return self.grasp(state);
        };
        let object = &state.objects[state.target];
        let support = &state.objects[onto];
        let tcp = state.tcp_in_world_m;
        let bottom = object.position_m[2] - object.half_extents_m[2];
        let support_top = support.position_m[2] + support.half_extents_m[2];
        // Where the object hangs from the fingertips, smoothed: a held object swings in the
        // pinch, and chasing each swing would never line it up.
        let hanging = [object.position_m[0] - tcp[0], object.position_m[1] - tcp[1]];
        self.hold_offset_m = match self.phase {
            Phase::Lift | Phase::Carry | Phase::Lower => {
                [0, 1].map(|i| 0.7 * self.hold_offset_m[i] + 0.3 * hanging[i])
            }
            _ => hanging,
        };
        // Where the object's centre goes: over the support's centre, off by half this
        // attempt's aiming error (a person lines up a stack by eye, better than a pinch).
        let off = [0, 1].map(|i| {
            support.position_m[i] + 0.5 * self.aim_offset[i] - tcp[i] - self.hold_offset_m[i]
        });
        // Into an open box: let go a little above its rim, so the object drops inside.
        let release_height_m = match self.success {
            SuccessSpec::Place { inside: true, .. } => DROP_HEIGHT_M,
            _ => RELEASE_HEIGHT_M,
        };
        // Let go of, or slipped out: far from the fingertips. A tall toy held low swings its
        // centre further while the fingers still close on it, so that counts only once they
        // have shut on nothing or it is out of any hand's reach.
        let away = distance(object.position_m, tcp);
        let holding = state.finger_offset_m > state.closed_finger_offset_m + HOLDING_MARGIN_M;
        let dropped = away > 0.05 && !(holding && away < 0.10);
        let above = bottom - support_top;
        self.phase = self.next_place_phase(off[0].hypot(off[1]), above, release_height_m, dropped);
        match self.phase {
            Phase::Carry => {
                let to = [tcp[0] + off[0], tcp[1] + off[1], tcp[2]];
                Action::position(self.move_towards(tcp, to), GRIPPER_CLOSE)
            }
            Phase::Lower => {
                let down = bottom - (support_top + 0.5 * release_height_m);
                let to = [tcp[0] + off[0], tcp[1] + off[1], tcp[2] - down];
                Action::position(self.move_towards(tcp, to), GRIPPER_CLOSE)
            }
            Phase::Release(_) => Action::position([0.0; 3], GRIPPER_OPEN),
            Phase::Retreat(_) => Action::position([0.0, 0.0, 0.5], GRIPPER_OPEN),
            _ => self.grasp(state),
        }
    }

    fn reach(&mut self, state: &PrivilegedState) -> Action {
        let object = &state.objects[state.target];
        let top = object.position_m[2] + object.half_extents_m[2];
        let goal = [
            object.position_m[0],
            object.position_m[1],
            top + REACH_CLEARANCE_M,
        ];
        let delta = self.move_towards(state.tcp_in_world_m, goal);
        Action::position(delta, GRIPPER_OPEN)
    }

    fn grasp(&mut self, state: &PrivilegedState) -> Action {
        let object = &state.objects[state.target];
        let [cx, cy, z] = object.position_m;
        let (x, y) = (cx + self.aim_offset[0], cy + self.aim_offset[1]);
        let bottom = z - object.half_extents_m[2];
        let top = z + object.half_extents_m[2];
        let tcp = state.tcp_in_world_m;
        let horizontal = (x - tcp[0]).hypot(y - tcp[1]);
        let grasp_height = pinch_height_m(self.habits.grasp_height_m, object);
        let missed = tcp[2] > bottom + grasp_height + 0.03 && z < object.rest_height_m + 0.01;
        let carry_to = self.carry_goal(z - object.rest_height_m);
        // Still closing: the fingers moved in since the last step (a gripper takes a while).
        let closing = self.last_finger_offset_m - state.finger_offset_m > FINGERS_SETTLED_M;
        self.last_finger_offset_m = state.finger_offset_m;
        let phase = self.next_phase(
            horizontal,
            tcp[2],
            bottom + grasp_height,
            top,
            missed,
            closing,
        );
        let phase = match (phase, carry_to) {
            (Phase::Lift, Some(_)) => Phase::Carry,
            (Phase::Carry, None) => Phase::Lift,
            (phase, _) => phase,
        };
        if matches!(self.phase, Phase::Reopen(_)) && phase == Phase::Approach {
            self.new_aim();
        }
        self.phase = phase;
        let grasp_z = (bottom + grasp_height).max(0.014);
        match self.phase {
            Phase::Approach => {
                let hover = top + HOVER_M;
                // A diagonal descent, or holding height until above the object.
                let z_goal = if self.habits.approach_slope > 0.0 {
                    hover + self.habits.approach_slope * horizontal
                } else {
                    tcp[2].max(hover)
                };
                // Over whatever fixed object (a wall) stands in the way: climb first.
                let clear = clearance_z(state, tcp, [x, y]);
                let goal = if tcp[2] < clear - 0.01 {
                    [tcp[0], tcp[1], clear]
                } else {
                    [x, y, z_goal.max(clear)]
                };
                Action::position(self.move_towards(tcp, goal), GRIPPER_OPEN)
            }
            Phase::Descend => {
                Action::position(self.move_towards(tcp, [x, y, grasp_z]), GRIPPER_OPEN)
            }
            Phase::Squeeze(_) => Action::position([0.0; 3], GRIPPER_CLOSE),
            Phase::Reopen(_) => Action::position([0.0, 0.0, 0.5], GRIPPER_OPEN),
            Phase::Lift => {
                let goal = [tcp[0], tcp[1], tcp[2] + MAX_STEP_M];
                let mut delta = self.move_towards(tcp, goal);
                delta[0] *= 0.2;
                delta[1] *= 0.2;
                Action::position(delta, GRIPPER_CLOSE)
            }
            Phase::Carry => {
                let [gx, gy] = carry_to.unwrap_or([tcp[0], tcp[1]]);
                Action::position(self.move_towards(tcp, [gx, gy, tcp[2]]), GRIPPER_CLOSE)
            }
            // Only `place` enters these phases, and it acts in them itself.
            Phase::Lower | Phase::Release(_) | Phase::Retreat(_) => {
                Action::position([0.0; 3], GRIPPER_OPEN)
            }
        }
    }

    /// Where to carry the object once it is `lift_m` up: the transfer region's centre (plus
    /// this attempt's aiming error), for a `transfer` task with the object high enough to clear
    /// what it rested on; `None` otherwise.
    fn carry_goal(&self, lift_m: f32) -> Option<[f32; 2]> {
        let SuccessSpec::Transfer {
            min_lift_m, region, ..
        } = &self.success
        else {
            return None;
        };
        if !matches!(self.phase, Phase::Lift | Phase::Carry) || lift_m < min_lift_m + CARRY_MARGIN_M
        {
            return None;
        }
        let mid = |[lo, hi]: [f32; 2]| 0.5 * (lo + hi);
        Some([
            mid(region.x_m) + self.aim_offset[0],
            mid(region.y_m) + self.aim_offset[1],
        ])
    }

    /// The phase after this one while placing, given how far the held object is from over its
    /// support (`horizontal`), how high its bottom is above the support's top (`above`), the
    /// height to let go at, and whether it has left the fingers.
    fn next_place_phase(
        &mut self,
        horizontal: f32,
        above: f32,
        release_height_m: f32,
        dropped: bool,
    ) -> Phase {
        let release_steps = self.habits.release_steps.max(1);
        match self.phase {
            Phase::Lift | Phase::Carry | Phase::Lower if dropped => Phase::Reopen(0),
            Phase::Lift if above > PLACE_CLEARANCE_M => Phase::Carry,
            Phase::Carry if horizontal < 0.006 => Phase::Lower,
            Phase::Lower if above <= release_height_m => Phase::Release(0),
            Phase::Release(n) if n + 1 >= release_steps => Phase::Retreat(0),
            Phase::Release(n) => Phase::Release(n + 1),
            Phase::Retreat(n) if n >= 2 => {
                self.new_aim();
                Phase::Approach
            }
            Phase::Retreat(n) => Phase::Retreat(n + 1),
            phase => phase,
        }
    }

    fn next_phase(
        &self,
        horizontal: f32,
        tcp_z: f32,
        grasp_z: f32,
        top: f32,
        missed: bool,
        closing: bool,
    ) -> Phase {
        let squeeze_steps = self.habits.squeeze_steps.max(1);
        match self.phase {
            Phase::Approach if horizontal < 0.008 => Phase::Descend,
            Phase::Descend if horizontal > 0.02 && tcp_z > top => Phase::Approach,
            Phase::Descend if tcp_z <= grasp_z.max(0.014) + 0.004 => {
                if horizontal < 0.012 {
                    Phase::Squeeze(0)
                } else {
                    Phase::Approach
                }
            }
            Phase::Squeeze(n) if n + 1 >= squeeze_steps && !closing => Phase::Lift,
            Phase::Squeeze(n) => Phase::Squeeze(n.saturating_add(1)),
            Phase::Lift | Phase::Carry if missed => Phase::Reopen(0),
            Phase::Reopen(n) if n >= 1 => Phase::Approach,
            Phase::Reopen(n) => Phase::Reopen(n + 1),
            other => other,
        }
    }

    /// A delta-position action (in action units) moving `from` towards `to` in this style.
    fn move_towards(&mut self, from: [f32; 3], to: [f32; 3]) -> [f32; 3] {
        let error = [to[0] - from[0], to[1] - from[1], to[2] - from[2]];
        let distance = (error[0] * error[0] + error[1] * error[1] + error[2] * error[2]).sqrt();
        if distance < 1e-6 {
            return [0.0; 3];
        }
        let step_m = match self.style {
            DemoStyle::Robot => distance.min(MAX_STEP_M),
            DemoStyle::Human(gap) => self.human_step(distance, gap),
        };
        let scale = step_m / distance / MAX_STEP_M;
        let mut delta = error.map(|e| e * scale);
        if let DemoStyle::Human(gap) = self.style {
            for d in &mut delta {
                *d += self.rng.random_range(-0.06..0.06) * gap.value();
            }
        }
        clamp_max_norm(delta)
    }

    /// The person's step length: bell-shaped in the remaining distance, with pauses (at the
    /// full gap; the expert's straight full-speed step at gap 0).
    fn human_step(&mut self, distance: f32, gap: StyleGap) -> f32 {
        if self.pause_left > 0 {
            self.pause_left -= 1;
            return 0.0;
        }
        if distance > 0.06 && self.rng.random_bool(0.08 * f64::from(gap.value())) {
            self.pause_left = self.rng.random_range(0..2);
            return 0.0;
        }
        // Slow down near the goal (about 45 % of the gap per step), never faster than its pace.
        let near = gap.mix(1.0, 0.45) * distance + gap.mix(0.0, 0.002);
        near.min(self.pace * MAX_STEP_M).min(distance)
    }
}

/// How far above a fixed obstacle's top the fingertips pass, metres.
const OBSTACLE_MARGIN_M: f32 = 0.05;

/// The height the fingertips must keep to pass from `from` to `to` (x, y) over the fixed
/// objects in between (a wall; not the target, nor what it goes onto): the tallest one's top
/// plus a margin, or 0 where none is in the way.
fn clearance_z(state: &PrivilegedState, from: [f32; 3], to: [f32; 2]) -> f32 {
    state
        .objects
        .iter()
        .enumerate()
        .filter(|(i, o)| o.fixed && *i != state.target && Some(*i) != state.onto)
        .filter(|(_, o)| {
            let reach = o.half_extents_m[0].hypot(o.half_extents_m[1]) + OBSTACLE_MARGIN_M;
            segment_distance([from[0], from[1]], to, [o.position_m[0], o.position_m[1]]) < reach
        })
        .map(|(_, o)| o.position_m[2] + o.half_extents_m[2] + OBSTACLE_MARGIN_M)
        .fold(0.0, f32::max)
}

/// Distance from point `p` to the segment `a`–`b` in the plane.
fn segment_distance(a: [f32; 2], b: [f32; 2], p: [f32; 2]) -> f32 {
    let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
    let length2 = dx * dx + dy * dy;
    let t = if length2 > 0.0 {
        (((p[0] - a[0]) * dx + (p[1] - a[1]) * dy) / length2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    (a[0] + t * dx - p[0]).hypot(a[1] + t * dy - p[1])
}

/// The rotation action (roll, pitch, yaw in units of the largest step) that turns a wrist at
/// `rotation` (a quaternion x, y, z, w) back upright, each component within [-1, 1].
pub(crate) fn upright_turn(rotation: [f32; 4]) -> [f32; 3] {
    let current = Rotation::from_array(rotation).normalize();
    // The env applies a turn on the left (`turn * current`), so the turn upright is the inverse.
    let (yaw, pitch, roll) = current.inverse().to_euler(EulerRot::ZYX);
    [roll, pitch, yaw].map(|a| (a / MAX_ROTATION_STEP_RAD).clamp(-1.0, 1.0))
}

fn distance(a: [f32; 3], b: [f32; 3]) -> f32 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
}

/// Scales `delta` so no component exceeds 1 in magnitude.
fn clamp_max_norm(delta: [f32; 3]) -> [f32; 3] {
    let largest = delta.iter().fold(0.0f32, |m, v| m.max(v.abs()));
    if largest > 1.0 {
        delta.map(|v| v / largest)
    } else {
        delta
    }
}
