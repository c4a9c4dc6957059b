//! Collecting datasets: demonstrations and play, deterministic for a seed, on all cores.
//!
//! Episode `i` of a request runs variant `variants[i % len]` with a seed derived from the base
//! seed and `i` alone, so the episodes (and their frames, byte for byte) do not depend on the
//! number of threads or on scheduling. Workers take episode indices from a shared counter; the
//! calling thread puts finished episodes back in index order before handing them on.
use crate::demo::{DemoStyle, Demonstrator, StyleGap};
use crate::env::SimEnv;
use crate::error::{Result, SimError};
use crate::play::PlayGenerator;
use crate::task::{Catalog, TaskSpec};
use handoff_core::seed::{derive_seed, SeedStream};
use handoff_core::{Action, Embodiment, Env, Episode, EpisodeKind, Observation, Step};
use std::collections::BTreeMap;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::mpsc;

/// Default length of one play episode, control steps.
pub const PLAY_EPISODE_STEPS: usize = 200;
/// Attempts a demonstration gets (each with its own seed) before a failure is kept (at least 1).
const DEMO_ATTEMPTS: u64 = 4;
const _: () = assert!(DEMO_ATTEMPTS >= 1);

/// How much to collect.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Amount {
    /// This many episodes.
    Episodes(usize),
    /// At least this many steps in total: play is cut into episodes of the request's
    /// `play_episode_steps` (the last one shorter); demonstrations run until the total is reached.
    Steps(usize),
}

/// What to collect.
#[derive(Clone, Debug, PartialEq)]
pub struct CollectRequest {
    /// Task name in the catalog.
    pub task: String,
    /// Variants to cycle through, in order (empty: all of the task's variants).
    pub variants: Vec<String>,
    /// Who holds the camera: robot data carries `Step::action`, human data `Step::true_action`.
    pub embodiment: Embodiment,
    /// Demonstrations of the task or task-agnostic play.
    pub kind: EpisodeKind,
    /// How much.
    pub amount: Amount,
    /// Base seed: the same request and seed give identical episodes.
    pub seed: u64,
    /// Worker threads (0: one per available core).
    pub threads: usize,
    /// Length of each play episode, control steps.
    pub play_episode_steps: usize,
    /// How far the human demonstrator's style is from the robot expert's (human demos only).
    pub style_gap: StyleGap,
    /// Demos that begin only once a subtask is done, for some of the episodes (`None`: every
    /// demo is recorded whole).
    pub after_subtask: Option<AfterSubtask>,
}

/// Demos recorded only from the moment a subtask is done: the paper's human videos of "the
/// portions of the task that follow the grasp" (the person picks the object up, then starts
/// recording).
#[derive(Clone, Debug, PartialEq)]
pub struct AfterSubtask {
    /// The subtask's name in the task (for example `grasp`).
    pub subtask: String,
    /// The fraction of episodes that begin after it, within [0, 1], spread evenly over the
    /// episodes (the rest are recorded whole).
    pub fraction: f32,
}

impl AfterSubtask {
    /// Whether episode `index` is one that begins after the subtask.
    fn cuts(&self, index: usize) -> bool {
        let f = f64::from(self.fraction.clamp(0.0, 1.0));
        ((index + 1) as f64 * f).floor() > (index as f64 * f).floor()
    }
}

impl CollectRequest {
    /// A request with all cores, play episodes of [`PLAY_EPISODE_STEPS`] and the full human style.
    pub fn new(
        task: &str,
        variants: &[&str],
        embodiment: Embodiment,
        kind: EpisodeKind,
        amount: Amount,
        seed: u64,
    ) -> Self {
        CollectRequest {
            task: task.to_string(),
            variants: variants.iter().map(|v| v.to_string()).collect(),
            embodiment,
            kind,
            amount,
            seed,
            threads: 0,
            play_episode_steps: PLAY_EPISODE_STEPS,
            style_gap: StyleGap::FULL,
            after_subtask: None,
        }
    }
}

/// Collects the episodes of `req`, in order, calling `on_episode` (on the calling thread, in
/// order) as each one is ready. Demonstrations that fail are retried with fresh seeds; one
/// that still fails is kept with `success: Some(false)`.
pub fn collect(
    catalog: &Catalog,
    req: &CollectRequest,
    on_episode: &(dyn Fn(&Episode) + Sync),
) -> Result<Vec<Episode>> {
    let mut episodes = Vec::new();
    collect_each(catalog, req, &mut |episode| {
        on_episode(&episode);
        episodes.push(episode);
        Ok(())
    })?;
    Ok(episodes)
}

/// Streams the episodes of `req` to `sink` in order, without holding them all in memory;
/// returns how many were produced. An error from `sink` stops the collection and is returned.
pub fn collect_each(
    catalog: &Catalog,
    req: &CollectRequest,
    sink: &mut dyn FnMut(Episode) -> Result<()>,
) -> Result<usize> {
    let plan = Plan::new(catalog, req)?;
    let threads = match req.threads {
        // One thread where the platform cannot tell how many cores there are.
        0 => std::thread::available_parallelism()
            .map(|n| n.get())
            .unwrap_or(1),
        n => n,
    };
    let next = AtomicUsize::new(0);
    let stop = AtomicBool::new(false);
    let (tx, rx) = mpsc::channel::<(usize, Result<Episode>)>();
    std::thread::scope(|scope| {
        for _ in 0..threads.min(plan.episode_limit().max(1)) {
            let tx = tx.clone();
            let (plan, next, stop) = (&plan, &next, &stop);
            scope.spawn(move || worker(plan, next, stop, &tx));
        }
        drop(tx);
        let result = plan.emit_in_order(&rx, sink);
        stop.store(true, Ordering::Relaxed);
        result
    })
}

/// A validated request.
struct Plan<'a> {
    task: &'a TaskSpec,
    variants: Vec<String>,
    req: &'a CollectRequest,
}

impl<'a> Plan<'a> {
    fn new(catalog: &'a Catalog, req: &'a CollectRequest) -> Result<Plan<'a>> {
        let task = catalog.task(&req.task)?;
        let variants: Vec<String> = if req.variants.is_empty() {
            task.variant_names().iter().map(|v| v.to_string()).collect()
        } else {
            req.variants.clone()
        };
        for v in &variants {
            task.variant(v)?;
        }
        let bad = |field: &str, reason: &str| SimError::Request {
            task: req.task.clone(),
            field: field.into(),
            reason: reason.into(),
        };
        if req.play_episode_steps == 0 {
            return Err(bad("play_episode_steps", "must be at least 1"));
        }
        if matches!(req.amount, Amount::Episodes(0) | Amount::Steps(0)) {
            return Err(bad("amount", "must be at least 1"));
        }
        if let Some(after) = &req.after_subtask {
            if req.kind != EpisodeKind::Demo {
                return Err(bad("after_subtask", "applies to demos only"));
            }
            if !task.subtask_names().contains(&after.subtask.as_str()) {
                let known = task.subtask_names().join(", ");
                let reason = format!("no subtask `{}` (the task's: {known})", after.subtask);
                return Err(bad("after_subtask", &reason));
            }
            if !(0.0..=1.0).contains(&after.fraction) {
                return Err(bad("after_subtask.fraction", "must be within [0, 1]"));
            }
        }
        Ok(Plan {
            task,
            variants,
            req,
        })
    }

    /// The most episodes that may be needed (demonstrations by steps: unbounded).
    fn episode_limit(&self) -> usize {
        match (self.req.amount, self.req.kind) {
            (Amount::Episodes(n), _) => n,
            (Amount::Steps(n), EpisodeKind::Play) => n.div_ceil(self.req.play_episode_steps),
            (Amount::Steps(_), EpisodeKind::Demo) => usize::MAX,
        }
    }

    /// Steps of play episode `index`.
    fn play_steps(&self, index: usize) -> usize {
        match self.req.amount {
            Amount::Steps(n) => {
                (n - index * self.req.play_episode_steps).min(self.req.play_episode_steps)
            }
            Amount::Episodes(_) => self.req.play_episode_steps,
        }
    }

    fn emit_in_order(
        &self,
        rx: &mpsc::Receiver<(usize, Result<Episode>)>,
        sink: &mut dyn FnMut(Episode) -> Result<()>,
    ) -> Result<usize> {
        let mut pending = BTreeMap::new();
        let (mut emitted, mut total_steps) = (0usize, 0usize);
        for (index, episode) in rx.iter() {
            pending.insert(index, episode);
            while let Some(episode) = pending.remove(&emitted) {
                let episode = episode?;
                total_steps += episode.len();
                sink(episode)?;
                emitted += 1;
                if self.done(emitted, total_steps) {
                    return Ok(emitted);
                }
            }
        }
        Ok(emitted)
    }

    fn done(&self, emitted: usize, total_steps: usize) -> bool {
        match (self.req.amount, self.req.kind) {
            (Amount::Episodes(n), _) => emitted >= n,
            (Amount::Steps(n), EpisodeKind::Play) => {
                emitted >= n.div_ceil(self.req.play_episode_steps)
            }
            (Amount::Steps(n), EpisodeKind::Demo) => total_steps >= n,
        }
    }

    /// The index of the subtask episode `index` begins after, if it is one that does.
    fn subtask_to_skip(&self, index: usize) -> Option<usize> {
        let after = self.req.after_subtask.as_ref().filter(|a| a.cuts(index))?;
        self.task
            .subtask_names()
            .iter()
            .position(|n| *n == after.subtask)
    }

    fn run_episode(&self, env: &mut SimEnv, index: usize) -> Result<Episode> {
        let seed = episode_seed(self.req.seed, index as u64);
        match self.req.kind {
            EpisodeKind::Play => record_play(env, self.play_steps(index), seed),
            EpisodeKind::Demo => {
                let attempt_seed =
                    |attempt| derive_seed(seed, SeedStream::CollectionRetry { attempt });
                let from = self.subtask_to_skip(index);
                let gap = self.req.style_gap;
                for attempt in 0..DEMO_ATTEMPTS - 1 {
                    let episode = record_demo_from(env, attempt_seed(attempt), gap, from)?;
                    if episode.success == Some(true) {
                        return Ok(episode);
                    }
                }
                // The last attempt is kept whether it succeeds or not.
                record_demo_from(env, attempt_seed(DEMO_ATTEMPTS - 1), gap, from)
            }
        }
    }
}

fn worker(
    plan: &Plan<'_>,
    next: &AtomicUsize,
    stop: &AtomicBool,
    tx: &mpsc::Sender<(usize, Result<Episode>)>,
) {
    let mut envs: Vec<Option<SimEnv>> = (0..plan.variants.len()).map(|_| None).collect();
    loop {
        let index = next.fetch_add(1, Ordering::Relaxed);
        if index >= plan.episode_limit() || stop.load(Ordering::Relaxed) {
            return;
        }
        let slot = index % plan.variants.len();
        let result = match &mut envs[slot] {
            Some(env) => plan.run_episode(env, index),
            empty => {
                SimEnv::new(plan.task, &plan.variants[slot], plan.req.embodiment).and_then(|env| {
                    let env = empty.insert(env);
                    plan.run_episode(env, index)
                })
            }
        };
        if tx.send((index, result)).is_err() {
            return;
        }
    }
}

/// Runs one scripted demonstration from `seed` until success or the task's horizon (a human
/// demonstrator `gap` away from the expert's style; the robot's expert ignores it).
pub fn record_demo(env: &mut SimEnv, seed: u64, gap: StyleGap) -> Result<Episode> {
    record_demo_from(env, seed, gap, None)
}

/// [`record_demo`], keeping only the steps after the task's subtask `from` (an index into its
/// subtasks) is first done, where one is given and the rest holds at least two steps.
pub fn record_demo_from(
    env: &mut SimEnv,
    seed: u64,
    gap: StyleGap,
    from: Option<usize>,
) -> Result<Episode> {
    let style = DemoStyle::of(env.embodiment(), gap);
    let mut expert = Demonstrator::new(style, &env.task().success, seed);
    let mut observation = env.reset(seed)?;
    let mut steps = Vec::with_capacity(env.task().horizon);
    let mut success = false;
    let mut start = 0;
    let mut last = None;
    for _ in 0..env.task().horizon {
        let action = expert.act(&env.state());
        let outcome = env.step(&action)?;
        last = Some(action);
        steps.push(labelled_step(env.embodiment(), observation, action));
        observation = outcome.observation;
        if start == 0 && from.is_some_and(|i| env.subtasks_done().get(i) == Some(&true)) {
            start = steps.len();
        }
        if outcome.success {
            success = true;
            break;
        }
    }
    if start > 0 && steps.len() >= start + 2 {
        steps.drain(..start);
    }
    if let (Embodiment::Human, Some(last)) = (env.embodiment(), last) {
        steps.push(labelled_step(Embodiment::Human, observation, still(last)));
    }
    Ok(episode(env, steps, Some(success)))
}

/// What a person does once the demonstration is over: hold still, the hand as it was left.
/// A person's video runs on past the last move, so it ends with the frame after it: the
/// inverse model sees that move (a release that ends a placing task, most of all) between the
/// last two frames, where without the frame no pair would show it.
fn still(last: Action) -> Action {
    Action {
        delta_position: [0.0; 3],
        delta_rotation: last.delta_rotation.map(|_| [0.0; 3]),
        gripper: last.gripper,
    }
}

/// Runs `length` steps of play from `seed`.
pub fn record_play(env: &mut SimEnv, length: usize, seed: u64) -> Result<Episode> {
    let mut play = PlayGenerator::new(seed);
    let mut observation = env.reset(seed)?;
    let mut steps = Vec::with_capacity(length);
    for _ in 0..length {
        let action = play.act(&env.state());
        let outcome = env.step(&action)?;
        steps.push(labelled_step(env.embodiment(), observation, action));
        observation = outcome.observation;
    }
    Ok(episode(env, steps, None))
}

fn episode(env: &SimEnv, steps: Vec<Step>, success: Option<bool>) -> Episode {
    Episode {
        task: env.task().name.clone(),
        variant: env.variant_name().to_string(),
        steps,
        success,
    }
}

/// Robot steps carry the action; human video is unlabeled and keeps it only as `true_action`.
fn labelled_step(embodiment: Embodiment, observation: Observation, action: Action) -> Step {
    match embodiment {
        Embodiment::Robot => Step {
            observation,
            action: Some(action),
            true_action: None,
        },
        Embodiment::Human => Step {
            observation,
            action: None,
            true_action: Some(action),
        },
    }
}

/// The seed of episode `index` of a request with base seed `seed`
/// ([`SeedStream::CollectionEpisode`]).
pub fn episode_seed(seed: u64, index: u64) -> u64 {
    derive_seed(seed, SeedStream::CollectionEpisode { index })
}

/// The seed of episode `index` of the demonstrator measurement (`tests/demo_success.rs`) in the
/// variant at `variant_index` of its task's variant list; the examples that look into the
/// demonstrators replay the same episodes with it.
pub fn measurement_seed(variant_index: usize, index: u64) -> u64 {
    episode_seed(1234 + 7919 * variant_index as u64, index)
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::Mutex;

    #[test]
    fn collect_is_deterministic_and_independent_of_threads() {
        let catalog = Catalog::builtin().unwrap();
        let mut req = CollectRequest::new(
            "cube_grasping",
            &["white", "blue_plate"],
            Embodiment::Robot,
            EpisodeKind::Play,
            Amount::Steps(50),
            9,
        );
        req.play_episode_steps = 20;
        let seen = Mutex::new(Vec::new());
        let a = collect(&catalog, &req, &|e| {
            seen.lock().unwrap().push(e.variant.clone())
        })
        .unwrap();
        assert_eq!(
            a.iter().map(|e| e.len()).collect::<Vec<_>>(),
            vec![20, 20, 10]
        );
        assert_eq!(*seen.lock().unwrap(), vec!["white", "blue_plate", "white"]);
        req.threads = 1;
        let b = collect(&catalog, &req, &|_| {}).unwrap();
        assert_eq!(a, b);
        assert!(a[0]
            .steps
            .iter()
            .all(|s| s.action.is_some() && s.true_action.is_none()));
    }

    #[test]
    fn human_demos_are_unlabeled_and_succeed() {
        let catalog = Catalog::builtin().unwrap();
        let req = CollectRequest::new(
            "reaching",
            &["both_distractors"],
            Embodiment::Human,
            EpisodeKind::Demo,
            Amount::Episodes(2),
            3,
        );
        let episodes = collect(&catalog, &req, &|_| {}).unwrap();
        assert_eq!(episodes.len(), 2);
        for e in &episodes {
            assert_eq!(e.success, Some(true));
            assert!(e
                .steps
                .iter()
                .all(|s| s.action.is_none() && s.true_action.is_some()));
        }
    }

    /// A person's video ends with the frame after the last move: a placing demo's release lies
    /// between its last two frames, and the last frame holds still, the hand open.
    #[test]
    fn a_human_demo_ends_with_the_frame_after_its_last_move() {
        let catalog = Catalog::builtin().unwrap();
        for embodiment in [Embodiment::Human, Embodiment::Robot] {
            let req = CollectRequest::new(
                "cube_pick_and_place",
                &["white"],
                embodiment,
                EpisodeKind::Demo,
                Amount::Episodes(2),
                9,
            );
            for e in collect(&catalog, &req, &|_| {}).unwrap() {
                assert_eq!(e.success, Some(true));
                let act = |s: &Step| s.action.or(s.true_action).unwrap();
                let [.., before, release, last] = &e.steps[..] else {
                    panic!("{} steps", e.len())
                };
                assert!(act(before).closes(), "{embodiment:?}: carried closed");
                match embodiment {
                    Embodiment::Human => {
                        assert!(!act(release).closes(), "the release is the last move");
                        assert_eq!(act(last), Action::position([0.0; 3], 1.0));
                    }
                    // The robot's own last action is its release, recorded with it.
                    Embodiment::Robot => assert!(!act(last).closes() && act(release).closes()),
                }
            }
        }
    }

    #[test]
    fn demos_after_a_subtask_begin_with_it_done() {
        let catalog = Catalog::builtin().unwrap();
        let mut req = CollectRequest::new(
            "cube_stacking",
            &["blue_floral"],
            Embodiment::Human,
            EpisodeKind::Demo,
            Amount::Episodes(4),
            5,
        );
        let whole = collect(&catalog, &req, &|_| {}).unwrap();
        req.after_subtask = Some(AfterSubtask {
            subtask: "grasp".into(),
            fraction: 0.5,
        });
        let cut = collect(&catalog, &req, &|_| {}).unwrap();
        for (i, (w, c)) in whole.iter().zip(&cut).enumerate() {
            assert_eq!(c.success, Some(true));
            if i % 2 == 0 {
                assert_eq!(w, c, "episode {i} is whole");
            } else {
                // The same demo from the step after the lift: its last steps are the whole one's.
                assert!(
                    c.len() + 5 < w.len(),
                    "episode {i}: {} of {}",
                    c.len(),
                    w.len()
                );
                assert_eq!(c.steps[..], w.steps[w.len() - c.len()..]);
                assert_eq!(
                    c.steps[0].observation.grasp_state,
                    handoff_core::GRIPPER_CLOSE
                );
            }
        }
        for (subtask, fraction, kind) in [
            ("stack", 0.5, EpisodeKind::Demo),
            ("grasp", 1.5, EpisodeKind::Demo),
            ("grasp", 0.5, EpisodeKind::Play),
        ] {
            req.after_subtask = Some(AfterSubtask {
                subtask: subtask.into(),
                fraction,
            });
            req.kind = kind;
            let e = collect(&catalog, &req, &|_| {}).unwrap_err().to_string();
            assert!(e.contains("after_subtask"), "{e}");
        }
    }

    #[test]
    fn demo_steps_amount_stops_once_reached() {
        let catalog = Catalog::builtin().unwrap();
        let req = CollectRequest::new(
            "cube_grasping",
            &["white"],
            Embodiment::Robot,
            EpisodeKind::Demo,
            Amount::Steps(30),
            1,
        );
        let episodes = collect(&catalog, &req, &|_| {}).unwrap();
        let total: usize = episodes.iter().map(|e| e.len()).sum();
        let without_last = total - episodes.last().unwrap().len();
        assert!(
            total >= 30 && without_last < 30,
            "{total} steps in {} episodes",
            episodes.len()
        );
    }

    #[test]
    fn bad_requests_name_the_problem() {
        let catalog = Catalog::builtin().unwrap();
        let req = CollectRequest::new(
            "cube_grasping",
            &["purple"],
            Embodiment::Robot,
            EpisodeKind::Demo,
            Amount::Episodes(1),
            1,
        );
        let err = collect(&catalog, &req, &|_| {}).unwrap_err().to_string();
        assert!(err.contains("purple") && err.contains("white"), "{err}");
        let req = CollectRequest::new(
            "cube_grasping",
            &[],
            Embodiment::Robot,
            EpisodeKind::Demo,
            Amount::Episodes(0),
            1,
        );
        assert!(collect(&catalog, &req, &|_| {})
            .unwrap_err()
            .to_string()
            .contains("amount"));
    }
}
