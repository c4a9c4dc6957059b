//! `handoff import robomimic`: robomimic / robosuite HDF5 into a handoff robot dataset.
//!
//! The layout read (robomimic's documented one):
//!
//! ```text
//! data                          attrs: env_args (JSON: env_kwargs.control_freq, ...)
//! data/demo_N/actions           [T, 7] OSC deltas in [-1, 1] (x y z, axis-angle rotation), gripper -1 open / +1 close
//! data/demo_N/obs/<camera>_image  [T, H, W, 3] uint8
//! ```
//!
//! Resampling from the controller rate to `fps` averages the normalized deltas a step spans
//! (the step's move in units of `ratio ×` the controller's maximum step, so it stays in
//! [-1, 1]); the gripper is the command at the step's first source frame.
use crate::error::{ImportError, Result};
use crate::lerobot::steps;
use crate::mapping::{self, ActionForm, ActionRule, GripperRule, SourceRows};
use crate::resample::{square_frame, step_frames, step_spans};
use handoff_core::{
    ActionSpace, CameraInfo, Dataset, DatasetInfo, Embodiment, Episode, EpisodeKind, EpisodeSource,
    Frame, Provenance, IMAGE_SIZE,
};
use std::path::{Path, PathBuf};

/// What `handoff import robomimic` converts, and how.
#[derive(Clone, Debug)]
pub struct RobomimicImport {
    /// The HDF5 file.
    pub file: PathBuf,
    /// Camera name (`robot0_eye_in_hand`): the dataset `obs/<camera>_image`.
    pub camera: String,
    /// Dataset rate in Hz.
    pub fps: u32,
    /// 3-DoF (`position`) or 6-DoF (`position_rotation`) actions.
    pub action_space: ActionSpace,
    /// Task name recorded on every episode (default: the env name of `env_args`).
    pub task: Option<String>,
    /// Variant name.
    pub variant: String,
    /// Demos or play.
    pub kind: EpisodeKind,
    /// Flip images upside down (robosuite renders in OpenGL's bottom-up row order).
    pub flip: bool,
    /// Controller rate when `env_args` lacks `control_freq`.
    pub source_fps: Option<f64>,
}

fn h5<'a>(path: &'a Path, key: &str) -> impl Fn(hdf5::Error) -> ImportError + 'a {
    let key = key.to_string();
    move |e| ImportError::field(path, &key, e.to_string())
}

/// Converts the file; `on_episode(done, total)` reports progress.
pub fn import_robomimic(
    opts: &RobomimicImport,
    on_episode: &mut dyn FnMut(usize, usize),
) -> Result<Dataset> {
    let path = opts.file.as_path();
    if !path.is_file() {
        return Err(ImportError::io(
            path,
            std::io::Error::from(std::io::ErrorKind::NotFound),
        ));
    }
    let file = hdf5::File::open(path).map_err(h5(path, "file"))?;
    let data = file.group("data").map_err(h5(path, "data"))?;
    let env = env_args(path, &data)?;
    let source_fps = env["env_kwargs"]["control_freq"]
        .as_f64()
        .or(opts.source_fps)
        .ok_or_else(|| {
            ImportError::field(
                path,
                "data.attrs[env_args].env_kwargs.control_freq",
                "missing: pass --source-fps",
            )
        })?;
    let names = demo_names(path, &data)?;
    let mut episodes = Vec::with_capacity(names.len());
    let mut sources = Vec::with_capacity(names.len());
    for (i, (number, name)) in names.iter().enumerate() {
        let demo = data
            .group(name)
            .map_err(h5(path, &format!("data/{name}")))?;
        let episode = convert_demo(opts, &demo, *number, name, source_fps, &env)?;
        sources.push(EpisodeSource {
            file: path.display().to_string(),
            key: Some(format!("data/{name}")),
            start_s: 0.0,
            end_s: demo_len(&demo, path, name)? as f64 / source_fps,
            source_fps,
        });
        episodes.push(episode);
        on_episode(i + 1, names.len());
    }
    let task = episodes.first().map(|e| e.task.clone()).unwrap_or_default();
    Ok(Dataset {
        info: info(opts, task, sources),
        episodes,
    })
}

fn env_args(path: &Path, data: &hdf5::Group) -> Result<serde_json::Value> {
    let key = "data.attrs[env_args]";
    let attr = data.attr("env_args").map_err(h5(path, key))?;
    let text = attr
        .read_scalar::<hdf5::types::VarLenUnicode>()
        .map(|s| s.as_str().to_string())
        .or_else(|_| {
            attr.read_scalar::<hdf5::types::VarLenAscii>()
                .map(|s| s.as_str().to_string())
        })
        .map_err(h5(path, key))?;
    serde_json::from_str(&text).map_err(|e| ImportError::field(path, key, format!("not JSON: {e}")))
}

/// `demo_N` groups in number order.
fn demo_names(path: &Path, data: &hdf5::Group) -> Result<Vec<(usize, String)>> {
    let mut names: Vec<(usize, String)> = data
        .member_names()
        .map_err(h5(path, "data"))?
        .into_iter()
        .filter_map(|n| {
            n.strip_prefix("demo_")
                .and_then(|d| d.parse().ok())
                .map(|d| (d, n.clone()))
        })
        .collect();
    names.sort();
    if names.is_empty() {
        return Err(ImportError::field(path, "data", "holds no demo_N groups"));
    }
    Ok(names)
}

fn demo_len(demo: &hdf5::Group, path: &Path, name: &str) -> Result<usize> {
    let key = format!("data/{name}/actions");
    let actions = demo.dataset("actions").map_err(h5(path, &key))?;
    Ok(actions.shape().first().copied().unwrap_or(0))
}

fn convert_demo(
    opts: &RobomimicImport,
    demo: &hdf5::Group,
    number: usize,
    name: &str,
    source_fps: f64,
    env: &serde_json::Value,
) -> Result<Episode> {
    let path = opts.file.as_path();
    let actions = read_actions(path, demo, name)?;
    let picked = step_frames(actions.len(), source_fps, opts.fps as f64);
    let frames = read_frames(opts, demo, name, actions.len(), &picked)?;
    let spans = step_spans(&picked, actions.len());
    let rule = action_rule(
        opts.action_space,
        spans.iter().map(|s| s.len()).max().unwrap_or(1),
    );
    let gripper = GripperRule {
        key: "actions".into(),
        index: 6,
        range: [-1.0, 1.0],
        close_above: Some(0.0),
        close_below: None,
    };
    let rows = SourceRows {
        path,
        episode: number,
        motion: &actions,
        gripper: &actions,
    };
    let (mut converted, _) = mapping::convert(&rows, &rule, &gripper, &spans)?;
    rescale_last(&mut converted, &spans, &rule);
    let task = opts
        .task
        .clone()
        .unwrap_or_else(|| env["env_name"].as_str().unwrap_or("robomimic").to_string());
    Ok(Episode {
        task,
        variant: opts.variant.clone(),
        steps: steps(frames, Some(converted)),
        success: None,
    })
}

/// The sum of `ratio` normalized deltas over `ratio` is their mean: a full-speed source step
/// stays 1.0 (`max_step_m = ratio`, `unit_m = 1`).
fn action_rule(space: ActionSpace, ratio: usize) -> ActionRule {
    ActionRule {
        key: "actions".into(),
        form: ActionForm::Delta,
        position: [0, 1, 2],
        rotation: (space == ActionSpace::PositionRotation).then_some([3, 4, 5]),
        unit_m: 1.0,
        max_step_m: ratio as f64,
        max_step_rad: Some(ratio as f64),
    }
}

/// A last step that spans fewer source frames than the others is the mean of those it has.
fn rescale_last(
    actions: &mut [handoff_core::Action],
    spans: &[std::ops::Range<usize>],
    rule: &ActionRule,
) {
    let (Some(last), Some(span)) = (actions.last_mut(), spans.last()) else {
        return;
    };
    if span.is_empty() || span.len() as f64 == rule.max_step_m {
        return;
    }
    let scale = (rule.max_step_m / span.len() as f64) as f32;
    last.delta_position = last.delta_position.map(|v| (v * scale).clamp(-1.0, 1.0));
    last.delta_rotation = last
        .delta_rotation
        .map(|r| r.map(|v| (v * scale).clamp(-1.0, 1.0)));
}

fn read_actions(path: &Path, demo: &hdf5::Group, name: &str) -> Result<Vec<Vec<f64>>> {
    let key = format!("data/{name}/actions");
    let ds = demo.dataset("actions").map_err(h5(path, &key))?;
    let shape = ds.shape();
    if shape.len() != 2 || shape[1] < 7 || shape[0] == 0 {
        return Err(ImportError::field(
            path,
            &key,
            format!("has shape {shape:?}, not [T > 0, 7]"),
        ));
    }
    let flat = ds.read_raw::<f64>().map_err(h5(path, &key))?;
    Ok(flat.chunks(shape[1]).map(<[f64]>::to_vec).collect())
}

fn read_frames(
    opts: &RobomimicImport,
    demo: &hdf5::Group,
    name: &str,
    len: usize,
    picked: &[usize],
) -> Result<Vec<Frame>> {
    let path = opts.file.as_path();
    let key = format!("data/{name}/obs/{}_image", opts.camera);
    let obs = demo
        .group("obs")
        .map_err(h5(path, &format!("data/{name}/obs")))?;
    let ds = obs
        .dataset(&format!("{}_image", opts.camera))
        .map_err(|e| {
            let images: Vec<String> = obs
                .member_names()
                .unwrap_or_default()
                .into_iter()
                .filter(|n| n.ends_with("_image"))
                .collect();
            ImportError::field(
                path,
                &key,
                format!("{e} (image observations here: {})", images.join(", ")),
            )
        })?;
    let shape = ds.shape();
    if shape.len() != 4 || shape[3] != 3 || shape[0] != len {
        return Err(ImportError::field(
            path,
            &key,
            format!("has shape {shape:?}, not [{len}, H, W, 3]"),
        ));
    }
    let pixels = ds.read_raw::<u8>().map_err(h5(path, &key))?;
    let (h, w) = (shape[1] as u32, shape[2] as u32);
    let size = (h * w * 3) as usize;
    Ok(picked
        .iter()
        .map(|&j| {
            let raw = pixels[j * size..(j + 1) * size].to_vec();
            let mut image =
                image::RgbImage::from_raw(w, h, raw).expect("the slice holds h × w × 3 bytes");
            if opts.flip {
                image = image::imageops::flip_vertical(&image);
            }
            square_frame(image, IMAGE_SIZE)
        })
        .collect())
}

fn info(opts: &RobomimicImport, task: String, sources: Vec<EpisodeSource>) -> DatasetInfo {
    DatasetInfo {
        fps: opts.fps,
        action_space: opts.action_space,
        embodiment: Embodiment::Robot,
        kind: opts.kind,
        task,
        variants: vec![opts.variant.clone()],
        camera: CameraInfo {
            name: opts.camera.clone(),
            fov_deg: 75.0,
            width: IMAGE_SIZE,
            height: IMAGE_SIZE,
        },
        style_gap: None,
        after_subtask: None,
        provenance: Some(Provenance {
            importer: "handoff import robomimic".into(),
            episodes: sources,
        }),
    }
}
