//! The inference thread: it owns the [`TrainedPolicy`] (burn's modules stay on one thread) and
//! answers requests from a channel, gathering the ones that arrive together into one forward pass.
//!
//! Batching rule: the first request waiting opens a batch; requests already queued join it at
//! once; the batch then waits for more, up to [`BatchConfig::max_wait`] after the first request
//! arrived, but only while it holds fewer requests than there are open connections (each
//! connection has at most one request in flight, so a lone client never waits), and runs as soon
//! as it holds [`BatchConfig::max_batch`].
use crate::error::{Result, ServeError};
use handoff_core::{Action, Observation, GRIPPER_CLOSE, GRIPPER_OPEN};
use handoff_learn::TrainedPolicy;
use std::panic::AssertUnwindSafe;
use std::path::Path;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{mpsc, Arc};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};
use tokio::sync::oneshot;

/// How concurrent requests are batched.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BatchConfig {
    /// The largest forward pass (1: no batching).
    pub max_batch: usize,
    /// How long the first request of a batch may wait for others.
    pub max_wait: Duration,
}

impl Default for BatchConfig {
    /// Up to 8 requests, 2 ms.
    fn default() -> Self {
        BatchConfig {
            max_batch: 8,
            max_wait: Duration::from_millis(2),
        }
    }
}

impl BatchConfig {
    /// Refuses a zero batch or a wait over one second.
    pub fn validated(self) -> Result<Self> {
        if self.max_batch == 0 || self.max_batch > 1024 {
            return Err(ServeError::Config {
                field: "max_batch",
                reason: format!("{} is not within 1..=1024", self.max_batch),
            });
        }
        if self.max_wait > Duration::from_secs(1) {
            return Err(ServeError::Config {
                field: "max_wait",
                reason: format!("{:?} is more than one second", self.max_wait),
            });
        }
        Ok(self)
    }
}

/// What the inference thread answers one request with.
#[derive(Clone, Debug)]
pub(crate) struct Inferred {
    pub action: Action,
    pub batch_size: usize,
    pub queued: Duration,
    pub forward: Duration,
}

pub(crate) type JobReply = std::result::Result<Inferred, String>;

struct Job {
    observation: Observation,
    queued_at: Instant,
    reply: oneshot::Sender<JobReply>,
}

/// What the server needs to know about the loaded policy.
pub(crate) struct PolicyInfo {
    pub card: handoff_learn::ModelCard,
    pub trained_tasks: Option<Vec<String>>,
    /// The control rate its training data was recorded at, where the run records one.
    pub trained_hz: Option<u32>,
}

/// The handle on the inference thread; dropping every clone of [`Submitter`] and calling
/// [`InferenceThread::join`] stops it.
pub(crate) struct InferenceThread {
    thread: JoinHandle<()>,
}

/// Sends requests to the inference thread.
#[derive(Clone)]
pub(crate) struct Submitter {
    jobs: mpsc::Sender<Job>,
}

impl Submitter {
    /// Queues `observation` and waits for its action.
    pub async fn infer(&self, observation: Observation) -> JobReply {
        let (reply, answer) = oneshot::channel();
        let job = Job {
            observation,
            queued_at: Instant::now(),
            reply,
        };
        self.jobs
            .send(job)
            .map_err(|_| "the inference thread has stopped".to_string())?;
        answer
            .await
            .map_err(|_| "the inference thread dropped the request".to_string())?
    }
}

impl InferenceThread {
    /// Loads the policy of `run_dir` on a new thread; `open_connections` is read by the
    /// batching rule.
    pub fn start(
        run_dir: &Path,
        config: BatchConfig,
        open_connections: Arc<AtomicUsize>,
    ) -> Result<(InferenceThread, Submitter, PolicyInfo)> {
        let (jobs, queue) = mpsc::channel();
        let (loaded, info) = mpsc::sync_channel(1);
        let run = run_dir.to_path_buf();
        let thread = std::thread::Builder::new()
            .name("handoff-inference".into())
            .spawn(move || match load(&run) {
                Ok(policy) => {
                    let _ = loaded.send(Ok(policy_info(&policy)));
                    serve(&policy, &queue, config, &open_connections);
                }
                Err(e) => {
                    let _ = loaded.send(Err(e));
                }
            })
            .map_err(ServeError::io("starting the inference thread"))?;
        let info = info.recv().map_err(|_| ServeError::Inference {
            reason: "the inference thread stopped while loading the policy".into(),
        })??;
        Ok((InferenceThread { thread }, Submitter { jobs }, info))
    }

    /// Waits for the thread to end (after every [`Submitter`] is dropped).
    pub fn join(self) {
        if self.thread.join().is_err() {
            eprintln!("handoff serve: the inference thread panicked");
        }
    }
}

fn load(run: &Path) -> Result<TrainedPolicy> {
    TrainedPolicy::load(run).map_err(|source| ServeError::Policy {
        run: run.to_path_buf(),
        source,
    })
}

fn policy_info(policy: &TrainedPolicy) -> PolicyInfo {
    PolicyInfo {
        card: policy.card().clone(),
        trained_tasks: policy
            .trained_tasks()
            .map(|t| t.into_iter().map(String::from).collect()),
        trained_hz: policy.training_data().and_then(|t| t.control_hz()),
    }
}

fn serve(
    policy: &TrainedPolicy,
    queue: &mpsc::Receiver<Job>,
    config: BatchConfig,
    open: &AtomicUsize,
) {
    while let Ok(first) = queue.recv() {
        let batch = gather(first, queue, config, open);
        answer(policy, batch);
    }
}

/// The batch opened by `first` (see the module docs for the rule).
fn gather(
    first: Job,
    queue: &mpsc::Receiver<Job>,
    config: BatchConfig,
    open: &AtomicUsize,
) -> Vec<Job> {
    let deadline = first.queued_at + config.max_wait;
    let mut batch = vec![first];
    while batch.len() < config.max_batch {
        if let Ok(job) = queue.try_recv() {
            batch.push(job);
            continue;
        }
        let now = Instant::now();
        if batch.len() >= open.load(Ordering::Relaxed) || now >= deadline {
            break;
        }
        match queue.recv_timeout(deadline - now) {
            Ok(job) => batch.push(job),
            Err(_) => break,
        }
    }
    batch
}

fn answer(policy: &TrainedPolicy, batch: Vec<Job>) {
    let start = Instant::now();
    let observations: Vec<&Observation> = batch.iter().map(|j| &j.observation).collect();
    let actions = std::panic::catch_unwind(AssertUnwindSafe(|| actions(policy, &observations)))
        .unwrap_or_else(|_| Err("the forward pass panicked".into()));
    let forward = start.elapsed();
    let batch_size = batch.len();
    match actions {
        Ok(actions) => {
            for (job, action) in batch.into_iter().zip(actions) {
                let queued = start.saturating_duration_since(job.queued_at);
                let _ = job.reply.send(Ok(Inferred {
                    action,
                    batch_size,
                    queued,
                    forward,
                }));
            }
        }
        Err(reason) => {
            for job in batch {
                let _ = job.reply.send(Err(reason.clone()));
            }
        }
    }
}

/// The actions `TrainedPolicy::act` would take, for a batch: the mean clamped to [-1, 1], the
/// gripper binarized (negative: close).
fn actions(
    policy: &TrainedPolicy,
    observations: &[&Observation],
) -> std::result::Result<Vec<Action>, String> {
    let means = policy.means(observations).map_err(|e| e.to_string())?;
    if means.len() != observations.len() {
        return Err(format!(
            "{} means for {} observations",
            means.len(),
            observations.len()
        ));
    }
    let space = policy.card().action_space;
    means
        .iter()
        .map(|mean| Action::from_slice(space, &act_like_evaluation(mean)))
        .collect::<std::result::Result<_, _>>()
        .map_err(|e| format!("the policy output is not an action: {e}"))
}

/// `mean` clamped to [-1, 1] with its last (gripper) component binarized.
fn act_like_evaluation(mean: &[f32]) -> Vec<f32> {
    let mut action: Vec<f32> = mean.iter().map(|v| v.clamp(-1.0, 1.0)).collect();
    if let Some(g) = action.last_mut() {
        *g = if *g < 0.0 {
            GRIPPER_CLOSE
        } else {
            GRIPPER_OPEN
        };
    }
    action
}

#[cfg(test)]
mod tests {
    use super::*;

    fn job(queued_at: Instant) -> (Job, oneshot::Receiver<JobReply>) {
        let (reply, rx) = oneshot::channel();
        let observation = Observation {
            image: handoff_core::Frame::black(1, 1),
            grasp_state: 1.0,
        };
        let job = Job {
            observation,
            queued_at,
            reply,
        };
        (job, rx)
    }

    #[test]
    fn the_gripper_is_binarized_and_the_rest_clamped() {
        assert_eq!(
            act_like_evaluation(&[2.0, -0.5, -3.0, -0.1]),
            [1.0, -0.5, -1.0, -1.0]
        );
        assert_eq!(
            act_like_evaluation(&[0.0, 0.0, 0.0, 0.0]),
            [0.0, 0.0, 0.0, 1.0]
        );
    }

    #[test]
    fn a_lone_connection_never_waits_for_the_deadline() {
        let (tx, rx) = mpsc::channel();
        let config = BatchConfig {
            max_batch: 8,
            max_wait: Duration::from_secs(5),
        };
        let start = Instant::now();
        let (first, _r) = job(start);
        let batch = gather(first, &rx, config, &AtomicUsize::new(1));
        assert_eq!(batch.len(), 1);
        assert!(start.elapsed() < Duration::from_secs(1));
        drop(tx);
    }

    #[test]
    fn queued_requests_join_up_to_the_bound_and_the_wait_ends_at_the_deadline() {
        let (tx, rx) = mpsc::channel();
        let now = Instant::now();
        let mut replies = Vec::new();
        for _ in 0..5 {
            let (j, r) = job(now);
            tx.send(j).unwrap();
            replies.push(r);
        }
        let config = BatchConfig {
            max_batch: 4,
            max_wait: Duration::from_millis(20),
        };
        let (first, _r) = job(now);
        assert_eq!(gather(first, &rx, config, &AtomicUsize::new(10)).len(), 4);
        // Two left in the queue, ten connections open: waits for the deadline, then runs with 2.
        let first = rx.recv().unwrap();
        let batch = gather(first, &rx, config, &AtomicUsize::new(10));
        assert_eq!(batch.len(), 2);
        assert!(now.elapsed() >= Duration::from_millis(20));
    }
}
