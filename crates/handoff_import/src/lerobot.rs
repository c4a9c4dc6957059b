//! `handoff import lerobot`: a LeRobot v3.0 (or v2.1 / v2.0) dataset as LeRobot writes it (video or image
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
//!
//! v2.1 and v2.0 list episodes in `meta/episodes.jsonl` and give each episode its own data file
//! (`data/chunk-*/episode_*.parquet`) and video (`videos/chunk-*/<key>/episode_*.mp4`); the
//! paths come from the same `data_path` / `video_path` templates of `meta/info.json`.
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
    /// v3.0 (episodes share files) or v2.x (one file per episode).
    layout: Layout,
    /// Episodes per chunk folder (v2.x paths).
    chunks_size: usize,
    fps: f64,
    data_path: String,
    video_path: Option<String>,
    /// Feature key → (dtype, shape).
    features: BTreeMap<String, (String, Vec<usize>)>,
}

/// The two on-disk layouts LeRobot has written.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Layout {
    /// v3.0: `meta/episodes/*.parquet`; several episodes per data file and per video file.
    V3,
    /// v2.0 / v2.1: `meta/episodes.jsonl`; one data file and one video per episode.
    V2,
}

/// One row of `meta/episodes`.
#[derive(Clone, Debug)]
struct SourceEpisode {
    index: usize,
    length: usize,
    task: String,
    /// The data file holding its rows (relative to the root).
    data_file: PathBuf,
    /// The camera's video file (relative to the root) and the episode's time range in it.
    video: Option<(PathBuf, f64, f64)>,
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
    let episodes = read_episodes(root, &info, &mapping.camera)?;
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
    let layout = match json["codebase_version"].as_str().unwrap_or("") {
        "v3.0" => Layout::V3,
        "v2.0" | "v2.1" => Layout::V2,
        other => {
            let reason = format!("is {other:?}; handoff reads LeRobot v3.0, v2.1 and v2.0");
            return Err(ImportError::field(&path, "codebase_version", reason));
        }
    };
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
        layout,
        chunks_size: json["chunks_size"]
            .as_u64()
            .filter(|c| *c > 0)
            .unwrap_or(1000) as usize,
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

fn read_episodes(root: &Path, info: &SourceInfo, camera: &str) -> Result<Vec<SourceEpisode>> {
    let video = info.video_path.is_some() && is_video(info, camera);
    let mut episodes = Vec::new();
    let listed = match info.layout {
        Layout::V3 => root.join("meta/episodes"),
        Layout::V2 => root.join("meta/episodes.jsonl"),
    };
    match info.layout {
        Layout::V3 => {
            for path in parquet_files(&listed)? {
                for batch in read_parquet(&path)? {
                    episodes.extend(episodes_of(&batch, &path, info, camera, video)?);
                }
            }
        }
        Layout::V2 => episodes = episodes_jsonl(&listed, info, camera, video)?,
    }
    if episodes.is_empty() {
        return Err(ImportError::field(
            listed,
            "episodes",
            "the dataset lists no episodes",
        ));
    }
    episodes.sort_by_key(|e| e.index);
    Ok(episodes)
}

/// v2.x: one JSON object per line (`episode_index`, `tasks`, `length`); each episode has its
/// own data file and its own video, which starts at time 0.
fn episodes_jsonl(
    path: &Path,
    info: &SourceInfo,
    camera: &str,
    video: bool,
) -> Result<Vec<SourceEpisode>> {
    let text = std::fs::read_to_string(path).map_err(|e| ImportError::io(path, e))?;
    let mut episodes = Vec::new();
    for (n, line) in text
        .lines()
        .enumerate()
        .filter(|(_, l)| !l.trim().is_empty())
    {
        let bad = |reason: String| ImportError::field(path, &format!("line {}", n + 1), reason);
        let json: serde_json::Value =
            serde_json::from_str(line).map_err(|e| bad(format!("not JSON: {e}")))?;
        let int = |key: &str| {
            json[key]
                .as_u64()
                .map(|v| v as usize)
                .ok_or_else(|| bad(format!("no `{key}`")))
        };
        let (index, length) = (int("episode_index")?, int("length")?);
        let chunk = (index / info.chunks_size).to_string();
        let names = [
            ("episode_chunk", chunk),
            ("episode_index", index.to_string()),
            ("video_key", camera.to_string()),
        ];
        let video_file = video.then(|| {
            let rel = format_template(info.video_path.as_deref().unwrap_or_default(), &names);
            (PathBuf::from(rel), 0.0, length as f64 / info.fps)
        });
        episodes.push(SourceEpisode {
            index,
            length,
            task: json["tasks"][0].as_str().unwrap_or("").to_string(),
            data_file: PathBuf::from(format_template(&info.data_path, &names)),
            video: video_file,
        });
    }
    Ok(episodes)
}

fn episodes_of(
    batch: &arrow::array::RecordBatch,
    path: &Path,
    info: &SourceInfo,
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
    let file_path = |template: &str, chunk: usize, file: usize| {
        let names = [
            ("chunk_index", chunk.to_string()),
            ("file_index", file.to_string()),
            ("video_key", camera.to_string()),
        ];
        PathBuf::from(format_template(template, &names))
    };
    let video_template = info.video_path.as_deref().unwrap_or_default();
    Ok((0..batch.num_rows())
        .map(|r| SourceEpisode {
            index: index[r],
            length: length[r],
            task: tasks[r].clone(),
            data_file: file_path(&info.data_path, chunk[r], file[r]),
            video: video_cols
                .as_ref()
                .map(|(c, f, from, to)| (file_path(video_template, c[r], f[r]), from[r], to[r])),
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
    let mut files: Vec<&PathBuf> = episodes.iter().map(|e| &e.data_file).collect();
    files.sort();
    files.dedup();
    let mut rows: BTreeMap<usize, Vec<(usize, EpisodeRow)>> = BTreeMap::new();
    for rel in files {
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
        .as_ref()
        .map_or((0.0, n as f64 / info.fps), |(_, from, to)| (*from, *to));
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
    let Some((video, from, to)) = &ep.video else {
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
    let (from, to) = (*from, *to);
    let path = root.join(video);
    let frames = ffmpeg::decode(
        &Decode {
            path: &path,
            start_s: from,
            duration_s: Some(to - from),
            fps: mapping.fps as f64,
            source_fps: info.fps,
            size: IMAGE_SIZE,
        },
        &mut |_| {},
    )?;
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
        style_gap: None,
        after_subtask: None,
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
