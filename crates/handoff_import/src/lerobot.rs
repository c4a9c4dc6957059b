//! `handoff import lerobot`: a LeRobot v3.0 dataset as LeRobot writes it (video or image
//! features, any number of cameras, `action` and `observation.state` vectors of any width)
//! into a handoff dataset, through a [`Mapping`] file.
//!
//! The v3.0 layout read here:
//!
//! ```text
//! meta/info.json                           fps, features, data_path and video_path templates
//! meta/episodes/chunk-*/file-*.parquet     per episode: length, data file, and per camera its
//!                                          video file and from/to timestamps in it
//! data/chunk-*/file-*.parquet              per frame: vectors, episode_index, frame_index
//! videos/<key>/chunk-*/file-*.mp4          several episodes per file, one after the other
//! ```
use crate::error::{ImportError, Result};
use crate::ffmpeg::{self, Decode};
use crate::mapping::{self, Mapping, SourceRows};
use crate::resample::{square_frame, step_frames, step_spans};
use crate::table::{column, image_bytes, numbers, read_parquet, strings, vectors};
use handoff_core::{
    grasp_state_from_previous, Action, CameraInfo, Dataset, DatasetInfo, Episode, EpisodeSource,
    Frame, Observation, Provenance, Step, GRIPPER_OPEN, IMAGE_SIZE,
};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// The parts of `meta/info.json` the import reads.
#[derive(Clone, Debug)]
struct SourceInfo {
    fps: f64,
    data_path: String,
    video_path: Option<String>,
    /// Feature key → (dtype, shape).
    features: BTreeMap<String, (String, Vec<usize>)>,
}

/// One row of `meta/episodes`.
#[derive(Clone, Debug)]
struct SourceEpisode {
    index: usize,
    length: usize,
    task: String,
    data_file: (usize, usize),
    /// The camera's video file (chunk, file) and the episode's time range in it.
    video: Option<((usize, usize), f64, f64)>,
}

/// One episode's per-frame values from the data files, in frame order.
#[derive(Default)]
struct EpisodeRows {
    motion: Vec<Vec<f64>>,
    gripper: Vec<Vec<f64>>,
    images: Vec<Vec<u8>>,
}

/// Summary of a conversion, for the command to print.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct ImportStats {
    /// Source frames read.
    pub source_frames: usize,
    /// Action components clamped into [-1, 1] (moves larger than the mapping's max step).
    pub clamped: usize,
}

/// Converts the LeRobot dataset at `root` with `mapping`; `on_episode(done, total)` reports progress.
pub fn import_lerobot(
    root: &Path,
    mapping: &Mapping,
    mapping_path: &Path,
    on_episode: &mut dyn FnMut(usize, usize),
) -> Result<(Dataset, ImportStats)> {
    let info = read_info(root)?;
    check_mapping(&info, mapping, mapping_path)?;
    let episodes = read_episodes(
        root,
        &mapping.camera,
        info.video_path.is_some() && is_video(&info, &mapping.camera),
    )?;
    let rows = read_rows(root, &info, mapping, &episodes)?;
    let mut stats = ImportStats::default();
    let (mut out, mut sources) = (Vec::new(), Vec::new());
    for (i, ep) in episodes.iter().enumerate() {
        let ep_rows = rows.get(&ep.index).ok_or_else(|| {
            ImportError::field(
                root,
                "data",
                format!("episode {} has no rows in its data file", ep.index),
            )
        })?;
        let (episode, source) = convert_episode(root, &info, mapping, ep, ep_rows, &mut stats)?;
        out.push(episode);
        sources.push(source);
        on_episode(i + 1, episodes.len());
    }
    let dataset = Dataset {
        info: dataset_info(mapping, &out, sources),
        episodes: out,
    };
    Ok((dataset, stats))
}

fn read_info(root: &Path) -> Result<SourceInfo> {
    let path = root.join("meta/info.json");
    let text = std::fs::read_to_string(&path).map_err(|e| ImportError::io(&path, e))?;
    let json: serde_json::Value = serde_json::from_str(&text)
        .map_err(|e| ImportError::field(&path, "info.json", format!("not JSON: {e}")))?;
    let version = json["codebase_version"].as_str().unwrap_or("");
    if version != "v3.0" {
        let reason = format!("is {version:?}; handoff reads LeRobot v3.0 (convert older datasets with LeRobot's `convert_dataset_v21_to_v30`)");
        return Err(ImportError::field(&path, "codebase_version", reason));
    }
    let fps = json["fps"]
        .as_f64()
        .filter(|f| *f > 0.0)
        .ok_or_else(|| ImportError::field(&path, "fps", "missing or not positive"))?;
    let data_path = json["data_path"]
        .as_str()
        .ok_or_else(|| ImportError::field(&path, "data_path", "missing"))?;
    let features = json["features"]
        .as_object()
        .ok_or_else(|| ImportError::field(&path, "features", "missing"))?;
    let features = features
        .iter()
        .map(|(key, f)| {
            let dtype = f["dtype"].as_str().unwrap_or("").to_string();
            let shape = f["shape"]
                .as_array()
                .map(|s| {
                    s.iter()
                        .filter_map(|d| d.as_u64())
                        .map(|d| d as usize)
                        .collect()
                })
                .unwrap_or_default();
            (key.clone(), (dtype, shape))
        })
        .collect();
    Ok(SourceInfo {
        fps,
        data_path: data_path.to_string(),
        video_path: json["video_path"].as_str().map(String::from),
        features,
    })
}

fn is_video(info: &SourceInfo, key: &str) -> bool {
    info.features
        .get(key)
        .is_some_and(|(dtype, _)| dtype == "video")
}

/// Every key the mapping names exists with a shape that holds the named components.
fn check_mapping(info: &SourceInfo, mapping: &Mapping, path: &Path) -> Result<()> {
    let has = |key: &str, field: &str| -> Result<&(String, Vec<usize>)> {
        info.features.get(key).ok_or_else(|| {
            let keys: Vec<&str> = info.features.keys().map(String::as_str).collect();
            ImportError::field(
                path,
                field,
                format!(
                    "the dataset has no feature `{key}` (it has: {})",
                    keys.join(", ")
                ),
            )
        })
    };
    let (dtype, _) = has(&mapping.camera, "camera")?;
    if dtype != "video" && dtype != "image" {
        return Err(ImportError::field(
            path,
            "camera",
            format!("`{}` is a {dtype} feature, not a camera", mapping.camera),
        ));
    }
    let width = |key: &str, field: &str, needed: usize| -> Result<()> {
        let (_, shape) = has(key, field)?;
        match shape.first() {
            Some(&n) if n > needed => Ok(()),
            _ => Err(ImportError::field(
                path,
                field,
                format!("`{key}` has shape {shape:?}, too narrow for component {needed}"),
            )),
        }
    };
    if let Some(action) = &mapping.action {
        let max = action.components().into_iter().max().unwrap_or(0);
        width(&action.key, "action.key", max)?;
    }
    if let Some(gripper) = &mapping.gripper {
        width(&gripper.key, "gripper.key", gripper.index)?;
    }
    Ok(())
}

/// Every `*.parquet` under `dir`, sorted by path.
fn parquet_files(dir: &Path) -> Result<Vec<PathBuf>> {
    let mut files = Vec::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for entry in std::fs::read_dir(&d).map_err(|e| ImportError::io(&d, e))? {
            let p = entry.map_err(|e| ImportError::io(&d, e))?.path();
            if p.is_dir() {
                stack.push(p);
            } else if p.extension().is_some_and(|e| e == "parquet") {
                files.push(p);
            }
        }
    }
    files.sort();
    Ok(files)
}

fn read_episodes(root: &Path, camera: &str, video: bool) -> Result<Vec<SourceEpisode>> {
    let mut episodes = Vec::new();
    for path in parquet_files(&root.join("meta/episodes"))? {
        for batch in read_parquet(&path)? {
            episodes.extend(episodes_of(&batch, &path, camera, video)?);
        }
    }
    if episodes.is_empty() {
        return Err(ImportError::field(
            root.join("meta/episodes"),
            "episodes",
            "the dataset lists no episodes",
        ));
    }
    episodes.sort_by_key(|e| e.index);
    Ok(episodes)
}

fn episodes_of(
    batch: &arrow::array::RecordBatch,
    path: &Path,
    camera: &str,
    video: bool,
) -> Result<Vec<SourceEpisode>> {
    let ints = |name: &str| -> Result<Vec<usize>> {
        let values = numbers(column(batch, path, name)?, path, name)?;
        values
            .into_iter()
            .map(|v| {
                (v.is_finite() && v >= 0.0)
                    .then_some(v as usize)
                    .ok_or_else(|| ImportError::field(path, name, format!("{v} is not an index")))
            })
            .collect()
    };
    let floats = |name: &str| numbers(column(batch, path, name)?, path, name);
    let (index, length) = (ints("episode_index")?, ints("length")?);
    let (chunk, file) = (ints("data/chunk_index")?, ints("data/file_index")?);
    let tasks = match batch.column_by_name("tasks") {
        Some(c) => strings(c, path, "tasks")?,
        None => vec![String::new(); batch.num_rows()],
    };
    let video_cols = if video {
        let key = |s: &str| format!("videos/{camera}/{s}");
        Some((
            ints(&key("chunk_index"))?,
            ints(&key("file_index"))?,
            floats(&key("from_timestamp"))?,
            floats(&key("to_timestamp"))?,
        ))
    } else {
        None
    };
    Ok((0..batch.num_rows())
        .map(|r| SourceEpisode {
            index: index[r],
            length: length[r],
            task: tasks[r].clone(),
            data_file: (chunk[r], file[r]),
            video: video_cols
                .as_ref()
                .map(|(c, f, from, to)| ((c[r], f[r]), from[r], to[r])),
        })
        .collect())
}

/// Formats LeRobot's path templates: `{name}` and `{name:03d}`.
fn format_template(template: &str, values: &[(&str, String)]) -> String {
    let mut out = String::new();
    let mut rest = template;
    while let Some(open) = rest.find('{') {
        out.push_str(&rest[..open]);
        let Some(close) = rest[open..].find('}') else {
            break;
        };
        let spec = &rest[open + 1..open + close];
        let (name, format) = spec.split_once(':').unwrap_or((spec, ""));
        let value = values
            .iter()
            .find(|(n, _)| *n == name)
            .map(|(_, v)| v.clone())
            .unwrap_or_default();
        let width: usize = format
            .trim_end_matches('d')
            .trim_start_matches('0')
            .parse()
            .unwrap_or(0);
        out.push_str(&format!("{value:0>width$}"));
        rest = &rest[open + close + 1..];
    }
    out.push_str(rest);
    out
}

/// Reads every data file the episodes use, once, keeping the mapped columns per episode.
fn read_rows(
    root: &Path,
    info: &SourceInfo,
    mapping: &Mapping,
    episodes: &[SourceEpisode],
) -> Result<BTreeMap<usize, EpisodeRows>> {
    let mut files: Vec<(usize, usize)> = episodes.iter().map(|e| e.data_file).collect();
    files.sort();
    files.dedup();
    let mut rows: BTreeMap<usize, Vec<(usize, EpisodeRow)>> = BTreeMap::new();
    for (chunk, file) in files {
        let rel = format_template(
            &info.data_path,
            &[
                ("chunk_index", chunk.to_string()),
                ("file_index", file.to_string()),
            ],
        );
        let path = root.join(rel);
        for batch in read_parquet(&path)? {
            for (episode, frame, row) in rows_of(&batch, &path, info, mapping)? {
                rows.entry(episode).or_default().push((frame, row));
            }
        }
    }
    Ok(rows
        .into_iter()
        .map(|(episode, mut frames)| {
            frames.sort_by_key(|(f, _)| *f);
            let mut out = EpisodeRows::default();
            for (_, row) in frames {
                out.motion.push(row.motion);
                out.gripper.push(row.gripper);
                out.images.extend(row.image);
            }
            (episode, out)
        })
        .collect())
}

struct EpisodeRow {
    motion: Vec<f64>,
    gripper: Vec<f64>,
    image: Option<Vec<u8>>,
}

fn rows_of(
    batch: &arrow::array::RecordBatch,
    path: &Path,
    info: &SourceInfo,
    mapping: &Mapping,
) -> Result<Vec<(usize, usize, EpisodeRow)>> {
    let n = batch.num_rows();
    let ints = |name: &str| numbers(column(batch, path, name)?, path, name);
    let (episode, frame) = (ints("episode_index")?, ints("frame_index")?);
    let vecs = |key: Option<&String>| -> Result<Vec<Vec<f64>>> {
        match key {
            Some(k) => vectors(column(batch, path, k)?, path, k),
            None => Ok(vec![Vec::new(); n]),
        }
    };
    let motion = vecs(mapping.action.as_ref().map(|a| &a.key))?;
    let gripper = vecs(mapping.gripper.as_ref().map(|g| &g.key))?;
    let mut images: Vec<Option<Vec<u8>>> = vec![None; n];
    if !is_video(info, &mapping.camera) {
        let bytes = image_bytes(column(batch, path, &mapping.camera)?, path, &mapping.camera)?;
        images = bytes.into_iter().map(Some).collect();
    }
    Ok((0..n)
        .map(|r| {
            let row = EpisodeRow {
                motion: motion[r].clone(),
                gripper: gripper[r].clone(),
                image: images[r].take(),
            };
            (episode[r] as usize, frame[r] as usize, row)
        })
        .collect())
}

fn convert_episode(
    root: &Path,
    info: &SourceInfo,
    mapping: &Mapping,
    ep: &SourceEpisode,
    rows: &EpisodeRows,
    stats: &mut ImportStats,
) -> Result<(Episode, EpisodeSource)> {
    let n = rows.motion.len();
    if n != ep.length {
        let reason = format!(
            "meta/episodes says {} frames, the data files hold {n}",
            ep.length
        );
        return Err(ImportError::field(
            root,
            &format!("episode {}", ep.index),
            reason,
        ));
    }
    let picked = step_frames(n, info.fps, mapping.fps as f64);
    let frames = episode_frames(root, info, mapping, ep, rows, &picked)?;
    let steps_n = frames.len().min(picked.len());
    let spans = step_spans(&picked[..steps_n], n);
    let actions = match (&mapping.action, &mapping.gripper) {
        (Some(action), Some(gripper)) => {
            let src = SourceRows {
                path: root,
                episode: ep.index,
                motion: &rows.motion,
                gripper: &rows.gripper,
            };
            let (actions, clamped) = mapping::convert(&src, action, gripper, &spans)?;
            stats.clamped += clamped;
            Some(actions)
        }
        _ => None,
    };
    stats.source_frames += n;
    let episode = Episode {
        task: mapping.task.clone().unwrap_or_else(|| ep.task.clone()),
        variant: mapping.variant.clone(),
        steps: steps(frames.into_iter().take(steps_n).collect(), actions),
        success: None,
    };
    let (start_s, end_s) = ep
        .video
        .map_or((0.0, n as f64 / info.fps), |(_, from, to)| (from, to));
    let source = EpisodeSource {
        file: root.display().to_string(),
        key: Some(format!("episode_index={}", ep.index)),
        start_s,
        end_s,
        source_fps: info.fps,
    };
    Ok((episode, source))
}

/// Steps from frames and optional actions; robot grasp state = previous commanded gripper.
pub(crate) fn steps(frames: Vec<Frame>, actions: Option<Vec<Action>>) -> Vec<Step> {
    frames
        .into_iter()
        .enumerate()
        .map(|(t, image)| {
            let previous = t
                .checked_sub(1)
                .and_then(|p| actions.as_ref().map(|a| &a[p]));
            let grasp_state = if actions.is_some() {
                grasp_state_from_previous(previous)
            } else {
                GRIPPER_OPEN
            };
            Step {
                observation: Observation { image, grasp_state },
                action: actions.as_ref().map(|a| a[t]),
                true_action: None,
            }
        })
        .collect()
}

fn episode_frames(
    root: &Path,
    info: &SourceInfo,
    mapping: &Mapping,
    ep: &SourceEpisode,
    rows: &EpisodeRows,
    picked: &[usize],
) -> Result<Vec<Frame>> {
    let Some(((chunk, file), from, to)) = ep.video else {
        return picked
            .iter()
            .map(|&j| {
                let what = format!("{}: episode {} frame {j}", mapping.camera, ep.index);
                let image =
                    image::load_from_memory(&rows.images[j]).map_err(|e| ImportError::Image {
                        path: root.join(&what),
                        reason: e.to_string(),
                    })?;
                Ok(square_frame(image.to_rgb8(), IMAGE_SIZE))
            })
            .collect();
    };
    let template = info.video_path.as_deref().unwrap_or_default();
    let rel = format_template(
        template,
        &[
            ("video_key", mapping.camera.clone()),
            ("chunk_index", chunk.to_string()),
            ("file_index", file.to_string()),
        ],
    );
    let path = root.join(rel);
    let frames = ffmpeg::decode(&Decode {
        path: &path,
        start_s: from,
        duration_s: Some(to - from),
        fps: mapping.fps as f64,
        source_fps: info.fps,
        size: IMAGE_SIZE,
    })?;
    if frames.len() + 1 < picked.len() {
        let reason = format!("episode {} ({from:.3}–{to:.3} s) decoded to {} frames where its {} data rows promise {}: truncated?", ep.index, frames.len(), ep.length, picked.len());
        return Err(ImportError::video(&path, reason));
    }
    Ok(frames)
}

fn dataset_info(
    mapping: &Mapping,
    episodes: &[Episode],
    sources: Vec<EpisodeSource>,
) -> DatasetInfo {
    let task = mapping
        .task
        .clone()
        .unwrap_or_else(|| episodes.first().map(|e| e.task.clone()).unwrap_or_default());
    DatasetInfo {
        fps: mapping.fps,
        action_space: mapping.action_space,
        embodiment: mapping.embodiment,
        kind: mapping.kind,
        task,
        variants: vec![mapping.variant.clone()],
        camera: CameraInfo {
            name: mapping.camera.clone(),
            fov_deg: mapping.fov_deg,
            width: IMAGE_SIZE,
            height: IMAGE_SIZE,
        },
        provenance: Some(Provenance {
            importer: "handoff import lerobot".into(),
            episodes: sources,
        }),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn templates_format_like_python() {
        let p = format_template(
            "videos/{video_key}/chunk-{chunk_index:03d}/file-{file_index:03d}.mp4",
            &[
                ("video_key", "observation.images.wrist".into()),
                ("chunk_index", "0".into()),
                ("file_index", "12".into()),
            ],
        );
        assert_eq!(p, "videos/observation.images.wrist/chunk-000/file-012.mp4");
    }
}
