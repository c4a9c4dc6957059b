//! Task-agnostic play (appendix A.4): a random sequence of behaviour primitives in one long,
//! continuous episode: waving the end-effector around, reaching towards each object, grasping
//! and lifting, carrying (sometimes over another object, to stack it), releasing and dropping,
//! pausing, opening and closing the gripper.
use crate::demo::{DemoStyle, Demonstrator, Habits};
use crate::env::{PrivilegedState, MAX_STEP_M};
use crate::physics::{WORKSPACE_MAX, WORKSPACE_MIN};
use crate::task::SuccessSpec;
use handoff_core::seed::{derive_seed, SeedStream};
use handoff_core::{Action, GRIPPER_CLOSE, GRIPPER_OPEN};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Share of 6-DoF play primitives during which the teleoperator holds the wrist tilted.
const TURNING: f64 = 0.4;
/// Largest steady turn (and so tilt) per axis of a tilting primitive (action units).
const MAX_TURN: f32 = 0.6;
/// Per-step jitter of every turn (action units).
const TURN_JITTER: f32 = 0.05;

/// One behaviour primitive with its parameters and remaining budget of steps.
#[derive(Clone, Debug)]
enum Primitive {
    /// Move to a random point with the gripper as it is.
    Wave { goal: [f32; 3] },
    /// Move to just above an object.
    Reach {
        object: usize,
        expert: Box<Demonstrator>,
    },
    /// Approach, descend, close and lift an object to `lift_to_m`.
    Grasp {
        object: usize,
        expert: Box<Demonstrator>,
        lift_to_m: f32,
    },
    /// Move to a random point keeping the gripper closed (carry whatever is held).
    Carry { goal: [f32; 3] },
    /// Open the gripper where it is (drops what is held).
    Release,
    /// Hold still.
    Pause,
    /// Close the gripper on nothing (or on whatever is there).
    Squeeze,
}

/// A generator of play actions from privileged state.
#[derive(Clone, Debug)]
pub struct PlayGenerator {
    rng: ChaCha8Rng,
    current: Primitive,
    steps_left: u32,
    speed: f32,
    closed: bool,
    /// The current primitive's wrist turn (6-DoF tasks), drawn at its first step.
    turn: Option<[f32; 3]>,
}

impl PlayGenerator {
    /// A generator with its own random stream ([`SeedStream::Play`] of `seed`).
    pub fn new(seed: u64) -> PlayGenerator {
        PlayGenerator {
            rng: ChaCha8Rng::seed_from_u64(derive_seed(seed, SeedStream::Play)),
            current: Primitive::Pause,
            steps_left: 0,
            speed: 1.0,
            closed: false,
            turn: None,
        }
    }

    /// The next play action.
    pub fn act(&mut self, state: &PrivilegedState) -> Action {
        if self.steps_left == 0 || self.finished(state) {
            self.choose(state);
        }
        self.steps_left = self.steps_left.saturating_sub(1);
        let action = self.primitive_action(state);
        self.closed = action.closes();
        let action = self.with_noise(action);
        match state.wrist_rotation {
            Some(rotation) => self.with_turn(action, rotation),
            None => action,
        }
    }

    /// A 6-DoF play action. Like a person at a 6-DoF teleoperation device, the teleoperator
    /// holds the wrist upright through most primitives and tilts it through some: each step
    /// turns it back upright as the demonstrators do (at the start of an episode too), and a
    /// tilting primitive adds a steady turn about a random axis, so the wrist turns at its first
    /// step, stays tilted while the correction cancels the turn, and turns back after it; a
    /// little jitter either way (the primitives' own turn, where they have one, is kept). The
    /// turn is drawn here, not in `choose`, so 3-DoF play keeps its random stream.
    fn with_turn(&mut self, action: Action, rotation: [f32; 4]) -> Action {
        let upright = crate::demo::upright_turn(rotation);
        let base = action.delta_rotation.unwrap_or(upright);
        let steady = match self.turn {
            Some(turn) => turn,
            None => {
                let turn = if self.rng.random_bool(TURNING) {
                    std::array::from_fn(|_| self.rng.random_range(-MAX_TURN..MAX_TURN))
                } else {
                    [0.0; 3]
                };
                *self.turn.insert(turn)
            }
        };
        let mut turn = [0.0; 3];
        for ((t, b), s) in turn.iter_mut().zip(base).zip(steady) {
            *t = (b + s + self.rng.random_range(-TURN_JITTER..TURN_JITTER)).clamp(-1.0, 1.0);
        }
        Action {
            delta_rotation: Some(turn),
            ..action
        }
    }

    fn finished(&self, state: &PrivilegedState) -> bool {
        match &self.current {
            Primitive::Wave { goal } | Primitive::Carry { goal } => {
                distance(state.tcp_in_world_m, *goal) < 0.01
            }
            Primitive::Grasp {
                object, lift_to_m, ..
            } => {
                let o = &state.objects[*object];
                self.closed
                    && o.position_m[2] > o.rest_height_m + 0.02
                    && state.tcp_in_world_m[2] >= *lift_to_m
            }
            Primitive::Reach { object, .. } => {
                let o = &state.objects[*object];
                let top = o.position_m[2] + o.half_extents_m[2];
                distance(
                    state.tcp_in_world_m,
                    [o.position_m[0], o.position_m[1], top + 0.012],
                ) < 0.012
            }
            Primitive::Release | Primitive::Pause | Primitive::Squeeze => false,
        }
    }

    fn choose(&mut self, state: &PrivilegedState) {
        let holding = self.closed && is_holding(state);
        // What can be grasped (a fixed plate cannot) and what can be put things on.
        let destinations: Vec<usize> = (0..state.objects.len())
            .filter(|&i| within_reach(state.objects[i].position_m))
            .collect();
        let reachable: Vec<usize> = destinations
            .iter()
            .copied()
            .filter(|&i| !state.objects[i].fixed)
            .collect();
        let mut roll: f32 = self.rng.random();
        if reachable.is_empty() && !holding {
            roll = 0.0;
        }
        // Drawn even when nothing is reachable, so the stream does not depend on reachability;
        // only reaches and grasps use it, and they need a reachable object (`roll` is 0 without).
        let object = reachable
            .get(self.rng.random_range(0..reachable.len().max(1)))
            .copied();
        let reachable_object =
            || object.expect("reach and grasp are chosen only with an object in reach");
        self.speed = self.rng.random_range(0.4..1.0);
        let stack_goal = held_object(state).and_then(|held| stack_goal(state, held, &destinations));
        let (primitive, steps) = if holding {
            match (roll, stack_goal) {
                (r, Some(goal)) if r < 0.25 => (Primitive::Carry { goal }, 14),
                (r, _) if r < 0.45 => (
                    Primitive::Carry {
                        goal: self.random_point(0.05),
                    },
                    14,
                ),
                (r, _) if r < 0.8 => (Primitive::Release, self.rng.random_range(1..4)),
                (r, _) if r < 0.9 => (
                    Primitive::Wave {
                        goal: self.random_point(0.08),
                    },
                    10,
                ),
                _ => (Primitive::Pause, self.rng.random_range(1..4)),
            }
        } else {
            match roll {
                r if r < 0.22 => (
                    Primitive::Wave {
                        goal: self.random_point(0.04),
                    },
                    14,
                ),
                r if r < 0.42 => (
                    Primitive::Reach {
                        object: reachable_object(),
                        expert: self.expert(true),
                    },
                    16,
                ),
                r if r < 0.84 => {
                    let lift_to_m = self.rng.random_range(0.09..0.25);
                    (
                        Primitive::Grasp {
                            object: reachable_object(),
                            expert: self.expert(false),
                            lift_to_m,
                        },
                        36,
                    )
                }
                r if r < 0.92 => (Primitive::Pause, self.rng.random_range(1..4)),
                r if r < 0.96 => (Primitive::Squeeze, self.rng.random_range(1..3)),
                _ => (Primitive::Release, self.rng.random_range(1..3)),
            }
        };
        self.current = primitive;
        self.steps_left = steps;
        self.turn = None;
    }

    /// A robot-style scripted expert used as the hand-eye routine of a reach or a grasp; the
    /// object it works on is set per step from the primitive.
    fn expert(&mut self, reach: bool) -> Box<Demonstrator> {
        let name = String::new();
        let success = if reach {
            SuccessSpec::Reach {
                object: name,
                max_distance_m: 0.02,
            }
        } else {
            SuccessSpec::Lift {
                object: name,
                min_lift_m: 0.05,
            }
        };
        // Teleoperators vary: some descend diagonally, some close a little off centre, some hold
        // the gripper closed a moment before lifting.
        let squeeze_steps = self.rng.random_range(1..=3);
        let habits = Habits {
            squeeze_steps,
            release_steps: squeeze_steps,
            approach_slope: if self.rng.random_bool(0.5) { 0.6 } else { 0.0 },
            aim_error_m: [
                self.rng.random_range(0.0..0.005),
                self.rng.random_range(0.0..0.008),
            ],
            grasp_height_m: self.rng.random_range(0.010..0.026),
        };
        Box::new(
            Demonstrator::new(DemoStyle::Robot, &success, self.rng.random()).with_habits(habits),
        )
    }

    /// A random goal well inside the workspace (so dropped objects stay within reach).
    fn random_point(&mut self, z_min: f32) -> [f32; 3] {
        let margin = 0.12;
        let mut axis = |i: usize, lo: f32| self.rng.random_range(lo..WORKSPACE_MAX[i] - margin);
        [
            axis(0, WORKSPACE_MIN[0] + margin),
            axis(1, WORKSPACE_MIN[1] + margin),
            axis(2, z_min),
        ]
    }

    fn primitive_action(&mut self, state: &PrivilegedState) -> Action {
        let gripper = if self.closed {
            GRIPPER_CLOSE
        } else {
            GRIPPER_OPEN
        };
        let speed = self.speed;
        match &mut self.current {
            Primitive::Wave { goal } => {
                Action::position(towards(state.tcp_in_world_m, *goal, speed), gripper)
            }
            Primitive::Carry { goal } => {
                Action::position(towards(state.tcp_in_world_m, *goal, speed), GRIPPER_CLOSE)
            }
            Primitive::Reach { object, expert } | Primitive::Grasp { object, expert, .. } => {
                let mut aimed = state.clone();
                aimed.target = *object;
                let a = expert.act(&aimed);
                Action::position(a.delta_position.map(|v| v * speed.max(0.5)), a.gripper)
            }
            Primitive::Release => Action::position([0.0; 3], GRIPPER_OPEN),
            Primitive::Pause => Action::position([0.0; 3], gripper),
            Primitive::Squeeze => Action::position([0.0; 3], GRIPPER_CLOSE),
        }
    }

    /// Teleoperator noise on the motion (the gripper command stays binary).
    fn with_noise(&mut self, action: Action) -> Action {
        let mut noisy = action;
        for d in &mut noisy.delta_position {
            *d = (*d + self.rng.random_range(-0.08..0.08)).clamp(-1.0, 1.0);
        }
        noisy
    }
}

/// True when the gripper can get around an object at `position` without leaving the workspace.
fn within_reach(position: [f32; 3]) -> bool {
    let inside =
        |i: usize| position[i] > WORKSPACE_MIN[i] + 0.03 && position[i] < WORKSPACE_MAX[i] - 0.03;
    inside(0) && inside(1)
}

/// The lifted object nearest the fingertips, if any.
fn held_object(state: &PrivilegedState) -> Option<usize> {
    (0..state.objects.len())
        .filter(|&i| state.objects[i].position_m[2] > state.objects[i].rest_height_m + 0.015)
        .min_by(|&a, &b| {
            distance(state.objects[a].position_m, state.tcp_in_world_m)
                .total_cmp(&distance(state.objects[b].position_m, state.tcp_in_world_m))
        })
}

/// A fingertip goal that puts the held object just above another object in reach (to stack it
/// or put it on a plate).
fn stack_goal(state: &PrivilegedState, held: usize, in_reach: &[usize]) -> Option<[f32; 3]> {
    let below = in_reach.iter().copied().find(|&i| i != held)?;
    let o = &state.objects[below];
    let held_bottom_below_tcp = state.tcp_in_world_m[2]
        - (state.objects[held].position_m[2] - state.objects[held].half_extents_m[2]);
    let top = o.position_m[2] + o.half_extents_m[2];
    Some([
        o.position_m[0],
        o.position_m[1],
        top + held_bottom_below_tcp.max(0.0) + 0.015,
    ])
}

/// True when an object is lifted off its rest height near the fingertips.
fn is_holding(state: &PrivilegedState) -> bool {
    state.objects.iter().any(|o| {
        o.position_m[2] > o.rest_height_m + 0.015
            && distance(o.position_m, state.tcp_in_world_m) < 0.06
    })
}

fn distance(a: [f32; 3], b: [f32; 3]) -> f32 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
}

/// A delta-position action moving `from` towards `to` at `speed` (fraction of the maximum step).
fn towards(from: [f32; 3], to: [f32; 3], speed: f32) -> [f32; 3] {
    let d = distance(from, to);
    if d < 1e-6 {
        return [0.0; 3];
    }
    let step = d.min(speed * MAX_STEP_M);
    let scale = step / d / MAX_STEP_M;
    [
        (to[0] - from[0]) * scale,
        (to[1] - from[1]) * scale,
        (to[2] - from[2]) * scale,
    ]
}
