//! `handoff import video|lerobot|robomimic` and `handoff export lerobot`: real recordings in,
//! LeRobot datasets with video out.
use anyhow::{Context, Result};
use handoff_core::{ActionSpace, Dataset, WriteMode};
use handoff_import::ffmpeg::Codec;
use handoff_import::video::VideoImport;
use handoff_import::Mapping;
use indicatif::{ProgressBar, ProgressStyle};
use std::path::{Path, PathBuf};
use std::time::Instant;

/// Arguments of `handoff import`.
#[derive(clap::Args)]
pub struct Args {
    #[command(subcommand)]
    source: Source,
}

#[derive(clap::Subcommand)]
enum Source {
    /// Video files (mp4/mov/mkv: H.264, HEVC, AV1) or folders of numbered images from a forearm
    /// camera → a human-demo dataset (no actions; `handoff label` adds them).
    Video(VideoArgs),
    /// A LeRobot v3.0 or v2.1 dataset (video or image features) → a handoff dataset, through a mapping file.
    Lerobot(LerobotArgs),
    /// robomimic / robosuite HDF5 → a handoff robot dataset.
    Robomimic(RobomimicArgs),
}

/// Where and how to write the result.
#[derive(clap::Args)]
struct Output {
    /// Output dataset folder.
    #[arg(long)]
    out: PathBuf,
    /// Replace an existing dataset at `--out` (only a dataset handoff wrote).
    #[arg(long)]
    overwrite: bool,
}

impl Output {
    fn mode(&self) -> WriteMode {
        if self.overwrite {
            WriteMode::Overwrite
        } else {
            WriteMode::CreateNew
        }
    }
}

#[derive(clap::Args)]
struct VideoArgs {
    /// Video files or image folders, one episode each (or none, with --cuts).
    sources: Vec<PathBuf>,
    /// A cut list (TOML: `[[episode]]` with `source`, `start`, `end`, optional `variant`) naming
    /// the episodes instead.
    #[arg(long)]
    cuts: Option<PathBuf>,
    /// Dataset rate in Hz (the paper's 5 Hz).
    #[arg(long, default_value_t = 5)]
    fps: u32,
    /// Frame rate of image folders.
    #[arg(long)]
    image_fps: Option<f64>,
    /// Task name, e.g. `cube_grasping`.
    #[arg(long)]
    task: String,
    /// Variant (environment) name for episodes the cut list gives none.
    #[arg(long, default_value = "real")]
    variant: String,
    /// Camera name recorded in the metadata.
    #[arg(long, default_value = "human_forearm")]
    camera: String,
    /// The camera's vertical field of view in degrees (metadata).
    #[arg(long, default_value_t = 70.0)]
    fov_deg: f32,
    /// Action space the labels will have.
    #[arg(long, value_enum, default_value = "position")]
    action_space: SpaceArg,
    /// Accept a variable frame rate (resampled by timestamp); gaps longer than a step stay errors.
    #[arg(long)]
    variable_rate: bool,
    #[command(flatten)]
    output: Output,
}

#[derive(clap::Args)]
struct LerobotArgs {
    /// The LeRobot dataset folder (its root, holding meta/info.json).
    dataset: PathBuf,
    /// Mapping file (TOML): camera key, action and gripper columns, rate.
    #[arg(long)]
    mapping: PathBuf,
    #[command(flatten)]
    output: Output,
}

#[derive(clap::Args)]
struct RobomimicArgs {
    /// The HDF5 file.
    file: PathBuf,
    /// Camera: reads `obs/<camera>_image`.
    #[arg(long, default_value = "robot0_eye_in_hand")]
    camera: String,
    /// Dataset rate in Hz.
    #[arg(long, default_value_t = 5)]
    fps: u32,
    /// 3-DoF (position) or 6-DoF (position_rotation) actions.
    #[arg(long, value_enum, default_value = "position")]
    action_space: SpaceArg,
    /// Task name (default: the env name in `env_args`).
    #[arg(long)]
    task: Option<String>,
    /// Variant name.
    #[arg(long, default_value = "real")]
    variant: String,
    /// The demos are play (inverse-model data) rather than task demos.
    #[arg(long)]
    play: bool,
    /// Flip images upside down (robosuite's OpenGL row order).
    #[arg(long)]
    flip: bool,
    /// Controller rate, when `env_args` has no `control_freq`.
    #[arg(long)]
    source_fps: Option<f64>,
    #[command(flatten)]
    output: Output,
}

/// Action space on the command line.
#[derive(Clone, Copy, clap::ValueEnum)]
enum SpaceArg {
    /// Delta position + gripper.
    Position,
    /// Delta position, delta rotation + gripper (6-DoF).
    PositionRotation,
}

impl From<SpaceArg> for ActionSpace {
    fn from(s: SpaceArg) -> Self {
        match s {
            SpaceArg::Position => ActionSpace::Position,
            SpaceArg::PositionRotation => ActionSpace::PositionRotation,
        }
    }
}

/// Converts, writes and summarizes.
pub fn run(args: Args) -> Result<()> {
    match args.source {
        Source::Video(a) => run_video(a),
        Source::Lerobot(a) => run_lerobot(a),
        Source::Robomimic(a) => run_robomimic(a),
    }
}

fn run_video(a: VideoArgs) -> Result<()> {
    let mut inputs: Vec<&Path> = a.sources.iter().map(PathBuf::as_path).collect();
    inputs.extend(a.cuts.as_deref());
    Dataset::check_target(&a.output.out, a.output.mode(), &inputs)?;
    let opts = VideoImport {
        sources: a.sources.clone(),
        cuts: a.cuts.clone(),
        fps: a.fps,
        image_fps: a.image_fps,
        task: a.task.clone(),
        variant: a.variant.clone(),
        camera: a.camera.clone(),
        fov_deg: a.fov_deg,
        action_space: a.action_space.into(),
        variable_rate: a.variable_rate,
    };
    let started = Instant::now();
    let bar = ProgressBar::new(0);
    let style = "{spinner} decoding {msg} [{bar:40}] {pos}/{len} steps ({per_sec}, eta {eta})";
    bar.set_style(
        ProgressStyle::with_template(style).unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    let ds = handoff_import::video::import_video(&opts, &mut |p| {
        bar.set_message(format!("episode {}/{}", p.episode + 1, p.episodes));
        bar.set_length(p.steps as u64);
        bar.set_position(p.step as u64);
    });
    bar.finish_and_clear();
    let ds = ds?;
    finish(&ds, &a.output, &inputs, started, "")
}

fn run_lerobot(a: LerobotArgs) -> Result<()> {
    let inputs = [a.dataset.as_path(), a.mapping.as_path()];
    Dataset::check_target(&a.output.out, a.output.mode(), &inputs)?;
    let mapping = Mapping::read(&a.mapping)?;
    let started = Instant::now();
    let (ds, stats) = with_progress("converting", |p| {
        handoff_import::lerobot::import_lerobot(&a.dataset, &mapping, &a.mapping, p)
    })?;
    let clamped = match stats.clamped {
        0 => String::new(),
        n => format!("; {n} action components beyond the mapping's max step were clamped to ±1"),
    };
    let note = format!(" from {} source frames{clamped}", stats.source_frames);
    finish(&ds, &a.output, &inputs, started, &note)
}

#[cfg(feature = "robomimic")]
fn run_robomimic(a: RobomimicArgs) -> Result<()> {
    let inputs = [a.file.as_path()];
    Dataset::check_target(&a.output.out, a.output.mode(), &inputs)?;
    let opts = handoff_import::robomimic::RobomimicImport {
        file: a.file.clone(),
        camera: a.camera.clone(),
        fps: a.fps,
        action_space: a.action_space.into(),
        task: a.task.clone(),
        variant: a.variant.clone(),
        kind: if a.play {
            handoff_core::EpisodeKind::Play
        } else {
            handoff_core::EpisodeKind::Demo
        },
        flip: a.flip,
        source_fps: a.source_fps,
    };
    let started = Instant::now();
    let ds = with_progress("converting", |p| {
        handoff_import::robomimic::import_robomimic(&opts, p)
    })?;
    finish(&ds, &a.output, &inputs, started, "")
}

#[cfg(not(feature = "robomimic"))]
fn run_robomimic(_: RobomimicArgs) -> Result<()> {
    anyhow::bail!("this handoff was built without the `robomimic` feature (HDF5); rebuild with default features")
}

/// Runs `f` with a progress callback `(episodes done, total)` drawn as a bar.
fn with_progress<T>(what: &str, f: impl FnOnce(&mut dyn FnMut(usize, usize)) -> T) -> T {
    let bar = ProgressBar::new(0);
    let template =
        format!("{{spinner}} {what} [{{bar:40}}] {{pos}}/{{len}} episodes (eta {{eta}})");
    bar.set_style(
        ProgressStyle::with_template(&template).unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    let out = f(&mut |done, total| {
        bar.set_length(total as u64);
        bar.set_position(done as u64);
    });
    bar.finish_and_clear();
    out
}

fn finish(
    ds: &Dataset,
    output: &Output,
    inputs: &[&Path],
    started: Instant,
    note: &str,
) -> Result<()> {
    ds.write_with_inputs(&output.out, output.mode(), inputs)
        .with_context(|| format!("writing {}", output.out.display()))?;
    let info = &ds.info;
    println!(
        "wrote {}: {} episodes, {} steps at {} Hz ({:?} {:?}, task {}, camera {}){note}, in {:.1} s",
        output.out.display(),
        ds.episodes.len(),
        ds.num_frames(),
        info.fps,
        info.embodiment,
        info.kind,
        info.task,
        info.camera.name,
        started.elapsed().as_secs_f64()
    );
    println!(
        "look at it: handoff show {} --episodes 0",
        output.out.display()
    );
    Ok(())
}

/// Arguments of `handoff export`.
#[derive(clap::Args)]
pub struct ExportArgs {
    #[command(subcommand)]
    target: Target,
}

#[derive(clap::Subcommand)]
enum Target {
    /// A handoff dataset → LeRobot v3.0 with the wrist camera as an mp4 video feature.
    Lerobot(ExportLerobotArgs),
}

#[derive(clap::Args)]
struct ExportLerobotArgs {
    /// The handoff dataset folder.
    data: PathBuf,
    /// Video codec: av1 (LeRobot's default, SVT-AV1) or h264.
    #[arg(long, value_enum, default_value = "av1")]
    codec: CodecArg,
    #[command(flatten)]
    output: Output,
}

#[derive(Clone, Copy, clap::ValueEnum)]
enum CodecArg {
    /// AV1 (libsvtav1), as LeRobot writes.
    Av1,
    /// H.264 (libx264).
    H264,
}

/// Exports a dataset.
pub fn run_export(args: ExportArgs) -> Result<()> {
    let Target::Lerobot(a) = args.target;
    let started = Instant::now();
    let ds = Dataset::read(&a.data).with_context(|| format!("reading {}", a.data.display()))?;
    let codec = match a.codec {
        CodecArg::Av1 => Codec::Av1,
        CodecArg::H264 => Codec::H264,
    };
    handoff_import::export::export_lerobot(&ds, &a.data, &a.output.out, codec, a.output.mode())?;
    println!(
        "wrote {}: {} episodes, {} frames as {} video, in {:.1} s (LeRobot: LeRobotDataset(repo_id, root=...))",
        a.output.out.display(),
        ds.episodes.len(),
        ds.num_frames(),
        codec.name(),
        started.elapsed().as_secs_f64()
    );
    Ok(())
}
