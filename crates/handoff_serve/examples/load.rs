//! Load test of `handoff serve` on loopback, bounded in clients, time and requests.
//!
//! ```text
//! cargo run -p handoff_serve --example load -- [--policy RUN] [--clients 32] [--seconds 30]
//!     [--rate-hz 5] [--max-batch 8] [--max-wait-ms 2]
//! ```
//!
//! Without `--policy` it trains a BC run of the `cpu` preset's network sizes for 2 steps on
//! synthetic 100×100 frames (the weights do not matter for speed). It then measures:
//! 1. bare batch-1 inference (`TrainedPolicy::act`, in process);
//! 2. one client alone, end to end over loopback (median of 300 requests);
//! 3. `--clients` clients at once for `--seconds` s, each asking at `--rate-hz` as a robot does
//!    (default 5 Hz, the simulator's control rate, starts spread over one period; 0: as fast as
//!    replies come, i.e. the server's throughput): every reply is checked against the action
//!    `TrainedPolicy` takes for that observation; dropped and mismatched replies are counted
//!    (the program fails on any), p50 / p99 latency and throughput are printed.
use handoff_core::{
    Action, ActionSpace, CameraInfo, Dataset, DatasetInfo, Embodiment, Episode, EpisodeKind, Frame,
    Observation, Policy, Step,
};
use handoff_learn::{train_bc, BcTrainConfig, InputDataset, Preset, RunOptions, TrainedPolicy};
use handoff_serve::{BackgroundServer, BatchConfig, Client, ServeConfig};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

/// A batched forward pass rounds differently from a batch of one (the kernels sum in another
/// order): a reply matches when every component is within this of the batch-1 action (the
/// gripper, ±1, must be equal). A reply meant for another observation differs far more.
const TOLERANCE: f32 = 1e-4;
/// At most this many requests per client, whatever `--seconds` says.
const MAX_REQUESTS_PER_CLIENT: usize = 200_000;
const SIZE: u32 = 100;

struct Args {
    policy: Option<PathBuf>,
    clients: usize,
    seconds: f64,
    rate_hz: f64,
    batching: BatchConfig,
}

fn args() -> Args {
    let mut args = Args {
        policy: None,
        clients: 32,
        seconds: 30.0,
        rate_hz: 5.0,
        batching: BatchConfig::default(),
    };
    let mut it = std::env::args().skip(1);
    while let Some(flag) = it.next() {
        let value = it.next().unwrap_or_else(|| panic!("{flag} needs a value"));
        let number = || {
            value
                .parse::<f64>()
                .unwrap_or_else(|_| panic!("{flag} {value}"))
        };
        match flag.as_str() {
            "--policy" => args.policy = Some(PathBuf::from(&value)),
            "--clients" => args.clients = number() as usize,
            "--seconds" => args.seconds = number().min(120.0),
            "--rate-hz" => args.rate_hz = number(),
            "--max-batch" => args.batching.max_batch = number() as usize,
            "--max-wait-ms" => args.batching.max_wait = Duration::from_secs_f64(number() / 1e3),
            _ => panic!("unknown flag {flag}"),
        }
    }
    args
}

fn main() {
    let args = args();
    let tmp = tempfile::tempdir().expect("temp dir");
    let run = match &args.policy {
        Some(run) => run.clone(),
        None => cpu_sized_run(tmp.path()),
    };
    let mut policy = TrainedPolicy::load(&run).expect("loading the policy");
    let pool = observations(64);
    let expected: Vec<Vec<f32>> = pool
        .iter()
        .map(|o| policy.act(o).expect("act").to_vec())
        .collect();
    let bare = bare_inference(&mut policy, &pool);
    let mut config = ServeConfig::new("127.0.0.1:0".parse().unwrap(), 5.0);
    config.batching = args.batching;
    config.max_connections = args.clients + 4;
    let server = BackgroundServer::start(&run, config).expect("starting the server");
    let addr = server.addr().to_string();
    let alone = single_client(&addr, &pool, &expected);
    println!(
        "bare batch-1 inference (TrainedPolicy::act): median {:.3} ms",
        bare
    );
    println!(
        "one client alone, end to end on loopback: median {:.3} ms, p99 {:.3} ms ({:.2}x bare)",
        alone.0,
        alone.1,
        alone.0 / bare
    );
    let mut load = concurrent(&addr, &args, &pool, &expected);
    let report = server.stop().expect("stopping the server");
    load.print(&args);
    println!(
        "server: {} connections, {} requests answered, {} refused",
        report.connections, report.requests, report.refused_messages
    );
    if load.dropped > 0 || load.mismatched > 0 {
        eprintln!(
            "FAILED: {} dropped, {} mismatched",
            load.dropped, load.mismatched
        );
        std::process::exit(1);
    }
}

/// Median ms of `TrainedPolicy::act` on one observation.
fn bare_inference(policy: &mut TrainedPolicy, pool: &[Observation]) -> f64 {
    let mut times: Vec<f64> = (0..300)
        .map(|i| {
            let start = Instant::now();
            policy.act(&pool[i % pool.len()]).expect("act");
            ms(start.elapsed())
        })
        .collect();
    percentile(&mut times, 0.5)
}

/// Median and p99 ms of one client's requests, alone.
fn single_client(addr: &str, pool: &[Observation], expected: &[Vec<f32>]) -> (f64, f64) {
    let mut client = Client::connect(addr, None).expect("connecting");
    let mut times = Vec::new();
    for i in 0..300 {
        let o = &pool[i % pool.len()];
        let start = Instant::now();
        let reply = client.infer(&o.image, Some(o.grasp_state)).expect("reply");
        times.push(ms(start.elapsed()));
        assert_eq!(reply.action, expected[i % pool.len()], "mismatched reply");
    }
    client.close().expect("closing");
    (percentile(&mut times, 0.5), percentile(&mut times, 0.99))
}

#[derive(Default)]
struct Load {
    latencies_ms: Vec<f64>,
    batch_sizes: Vec<usize>,
    dropped: usize,
    mismatched: usize,
    max_difference: f32,
    seconds: f64,
}

impl Load {
    fn print(&mut self, args: &Args) {
        let n = self.latencies_ms.len();
        let p50 = percentile(&mut self.latencies_ms, 0.5);
        let p99 = percentile(&mut self.latencies_ms, 0.99);
        let mean_batch = self.batch_sizes.iter().sum::<usize>() as f64 / n.max(1) as f64;
        println!(
            "{} clients at {} for {:.1} s (max batch {}, max wait {:?}): {n} replies, {:.0} req/s, p50 {p50:.3} ms, p99 {p99:.3} ms, mean batch {mean_batch:.2}, {} dropped, {} mismatched (largest difference from batch-1 {:.1e})",
            args.clients,
            match args.rate_hz > 0.0 {
                true => format!("{} Hz each", args.rate_hz),
                false => "full speed".to_string(),
            },
            self.seconds,
            args.batching.max_batch,
            args.batching.max_wait,
            n as f64 / self.seconds,
            self.dropped,
            self.mismatched,
            self.max_difference
        );
    }
}

/// `args.clients` clients at once, each asking in a loop until the time is up.
fn concurrent(addr: &str, args: &Args, pool: &[Observation], expected: &[Vec<f32>]) -> Load {
    let clients: Vec<Client> = (0..args.clients)
        .map(|_| Client::connect(addr, None).expect("connecting"))
        .collect();
    let start = Instant::now();
    let deadline = start + Duration::from_secs_f64(args.seconds);
    let parts: Vec<Load> = std::thread::scope(|scope| {
        let handles: Vec<_> = clients
            .into_iter()
            .enumerate()
            .map(|(c, client)| {
                let pace = Pace::new(args.rate_hz, c, args.clients, start);
                scope.spawn(move || one_client(client, c, pace, deadline, pool, expected))
            })
            .collect();
        handles
            .into_iter()
            .map(|h| h.join().expect("client thread"))
            .collect()
    });
    let mut total = Load {
        seconds: start.elapsed().as_secs_f64(),
        ..Load::default()
    };
    for part in parts {
        total.latencies_ms.extend(part.latencies_ms);
        total.batch_sizes.extend(part.batch_sizes);
        total.dropped += part.dropped;
        total.mismatched += part.mismatched;
        total.max_difference = total.max_difference.max(part.max_difference);
    }
    total
}

fn one_client(
    mut client: Client,
    c: usize,
    mut pace: Pace,
    deadline: Instant,
    pool: &[Observation],
    expected: &[Vec<f32>],
) -> Load {
    let mut load = Load::default();
    for i in 0..MAX_REQUESTS_PER_CLIENT {
        pace.wait();
        if Instant::now() >= deadline {
            break;
        }
        let k = (c * 7 + i) % pool.len();
        let o = &pool[k];
        let start = Instant::now();
        match client.infer(&o.image, Some(o.grasp_state)) {
            Ok(reply) => {
                load.latencies_ms.push(ms(start.elapsed()));
                load.batch_sizes.push(reply.timing.batch_size);
                let diff = max_difference(&reply.action, &expected[k]);
                load.max_difference = load.max_difference.max(diff);
                if diff > TOLERANCE {
                    load.mismatched += 1;
                }
            }
            Err(e) => {
                eprintln!("client {c}: {e}");
                load.dropped += 1;
                break;
            }
        }
    }
    let _ = client.close();
    load
}

/// The largest component difference; infinite when the gripper or the length differs.
fn max_difference(got: &[f32], want: &[f32]) -> f32 {
    if got.len() != want.len() || got.last() != want.last() {
        return f32::INFINITY;
    }
    got.iter()
        .zip(want)
        .map(|(a, b)| (a - b).abs())
        .fold(0.0, f32::max)
}

/// When a paced client sends its next request.
struct Pace {
    period: Option<Duration>,
    next: Instant,
}

impl Pace {
    /// Client `c` of `n` at `rate_hz` (0: unpaced), its first request `c / n` of a period in.
    fn new(rate_hz: f64, c: usize, n: usize, start: Instant) -> Self {
        let period = (rate_hz > 0.0).then(|| Duration::from_secs_f64(1.0 / rate_hz));
        let offset = period.map_or(Duration::ZERO, |p| p.mul_f64(c as f64 / n as f64));
        Pace {
            period,
            next: start + offset,
        }
    }

    fn wait(&mut self) {
        if let Some(period) = self.period {
            std::thread::sleep(self.next.saturating_duration_since(Instant::now()));
            self.next += period;
        }
    }
}

fn ms(d: Duration) -> f64 {
    d.as_secs_f64() * 1e3
}

fn percentile(values: &mut [f64], q: f64) -> f64 {
    if values.is_empty() {
        return f64::NAN;
    }
    values.sort_by(f64::total_cmp);
    values[((values.len() - 1) as f64 * q).round() as usize]
}

/// Distinct synthetic 100×100 observations, both grasp states.
fn observations(n: usize) -> Vec<Observation> {
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    (0..n)
        .map(|i| Observation {
            image: frame(&mut rng),
            grasp_state: if i % 2 == 0 { 1.0 } else { -1.0 },
        })
        .collect()
}

fn frame(rng: &mut ChaCha8Rng) -> Frame {
    let mut f = Frame::new(SIZE, SIZE, vec![90; (SIZE * SIZE * 3) as usize]).expect("frame");
    let (x0, y0) = (rng.random_range(0..80), rng.random_range(30..80));
    let colour = [rng.random(), rng.random(), rng.random()];
    for y in y0..y0 + 20 {
        for x in x0..x0 + 20 {
            f.set(x, y, colour);
        }
    }
    f
}

/// A BC run with the `cpu` preset's network, trained 2 steps on synthetic demos.
fn cpu_sized_run(dir: &Path) -> PathBuf {
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let episodes = (0..4)
        .map(|_| Episode {
            task: "synthetic".into(),
            variant: "grey".into(),
            steps: (0..20).map(|_| step(&mut rng)).collect(),
            success: Some(true),
        })
        .collect();
    let info = DatasetInfo {
        provenance: None,
        style_gap: None,
        after_subtask: None,
        fps: 5,
        action_space: ActionSpace::Position,
        embodiment: Embodiment::Robot,
        kind: EpisodeKind::Demo,
        task: "synthetic".into(),
        variants: vec!["grey".into()],
        camera: CameraInfo {
            name: "synthetic".into(),
            fov_deg: 60.0,
            width: SIZE,
            height: SIZE,
        },
    };
    let data = [InputDataset::new(
        "memory/synthetic",
        Dataset { info, episodes },
    )];
    let config = BcTrainConfig::preset(Preset::Cpu).expect("cpu preset");
    let run = dir.join("bc_cpu");
    let opts = RunOptions {
        steps_override: Some(2),
        ..RunOptions::default()
    };
    train_bc(&config, &data, &run, opts).expect("training the cpu-sized run");
    run
}

fn step(rng: &mut ChaCha8Rng) -> Step {
    let v = |rng: &mut ChaCha8Rng| rng.random_range(-1.0f32..1.0);
    let gripper = if rng.random::<bool>() { 1.0 } else { -1.0 };
    Step {
        observation: Observation {
            image: frame(rng),
            grasp_state: 1.0,
        },
        action: Some(Action::position([v(rng), v(rng), v(rng)], gripper)),
        true_action: None,
    }
}
