//! Reading and validating a dataset.
use super::columns::{read_parquet, Columns};
use super::info::{features, read_info, Info};
use super::{
    check_action_values, Dataset, DatasetInfo, ACTION_KEY, FORMAT_VERSION, IMAGE_KEY, STATE_KEY,
    TRUE_ACTION_KEY,
};
use crate::data::{Action, Episode, Frame, Observation, Step};
use crate::error::{CoreError, Result};
use arrow::array::Array;
use std::path::{Path, PathBuf};

/// One episode's row of `meta/episodes/*.parquet`.
struct EpisodeMeta {
    length: usize,
    from: usize,
    task: String,
    variant: String,
    success: Option<bool>,
    data_file: (i64, i64),
}

/// All frame rows of the data files, in file order.
#[derive(Default)]
struct Rows {
    index: Vec<i64>,
    episode: Vec<i64>,
    frame: Vec<i64>,
    timestamp: Vec<f32>,
    state: Vec<f32>,
    actions: Vec<f32>,
    truths: Vec<f32>,
    pngs: Vec<Vec<u8>>,
    files: Vec<(PathBuf, usize)>,
}

pub fn read_dataset(root: &Path) -> Result<Dataset> {
    match std::fs::metadata(root) {
        Ok(m) if m.is_dir() => {}
        Ok(_) => return Err(CoreError::NotAFolder { path: root.into() }),
        Err(e) => return Err(CoreError::io(root, e)),
    }
    let info_path = root.join("meta/info.json");
    let info = read_info(&info_path)?;
    let meta = check_info(&info, &info_path)?;
    let tasks = read_tasks(&root.join("meta/tasks.parquet"), info.total_tasks)?;
    let episodes = read_episode_meta(root, &info, &tasks)?;
    let has_actions = info.features.contains_key(ACTION_KEY);
    let has_truths = info.features.contains_key(TRUE_ACTION_KEY);
    let rows = read_rows(root, &info, &meta, &episodes, has_actions, has_truths)?;
    let episodes = assemble(&meta, &episodes, rows, has_actions, has_truths)?;
    Ok(Dataset {
        info: meta,
        episodes,
    })
}

fn check_info(info: &Info, path: &Path) -> Result<DatasetInfo> {
    if info.codebase_version != FORMAT_VERSION {
        let reason = format!("expected {FORMAT_VERSION}, found {}", info.codebase_version);
        return Err(CoreError::field(path, "codebase_version", reason));
    }
    if info
        .features
        .get(IMAGE_KEY)
        .is_some_and(|f| f.dtype == "video")
    {
        let reason = "the frames are in video files (a LeRobot video dataset, or one \
                      `handoff export lerobot` wrote); convert it with `handoff import lerobot`";
        return Err(CoreError::field(path, IMAGE_KEY, reason));
    }
    let meta = info.handoff.clone().ok_or_else(|| {
        let reason = "handoff metadata is missing: not a handoff dataset \
                      (convert a LeRobot dataset with `handoff import lerobot`)";
        CoreError::field(path, "handoff", reason)
    })?;
    if info.fps == 0 {
        return Err(CoreError::field(path, "fps", "must be at least 1"));
    }
    if meta.fps != info.fps {
        return Err(CoreError::field(
            path,
            "fps",
            format!("{} disagrees with handoff.fps {}", info.fps, meta.fps),
        ));
    }
    if let Some(gap) = meta.style_gap.filter(|g| !(0.0..=1.0).contains(g)) {
        let reason = format!("{gap} is not within [0, 1]");
        return Err(CoreError::field(path, "handoff.style_gap", reason));
    }
    if let Some(after) = &meta.after_subtask {
        if after.subtask.is_empty() || !(0.0..=1.0).contains(&after.fraction) {
            let reason = format!(
                "subtask {:?} with fraction {}: needs a name and a fraction within [0, 1]",
                after.subtask, after.fraction
            );
            return Err(CoreError::field(path, "handoff.after_subtask", reason));
        }
    }
    let expected = features(
        &meta,
        info.features.contains_key(ACTION_KEY),
        info.features.contains_key(TRUE_ACTION_KEY),
    );
    for (key, want) in &expected {
        match info.features.get(key) {
            None => {
                return Err(CoreError::field(
                    path,
                    &format!("features.{key}"),
                    "feature is missing",
                ))
            }
            Some(have) if have.shape != want.shape || have.dtype != want.dtype => {
                let reason = format!(
                    "expected {} {:?}, found {} {:?}",
                    want.dtype, want.shape, have.dtype, have.shape
                );
                return Err(CoreError::field(path, &format!("features.{key}"), reason));
            }
            Some(_) => {}
        }
    }
    Ok(meta)
}

fn read_tasks(path: &Path, expected: usize) -> Result<Vec<String>> {
    let mut tasks = vec![];
    for batch in read_parquet(path)? {
        let c = Columns::new(&batch, path);
        let name = if c.has("__index_level_0__") {
            "__index_level_0__"
        } else {
            "task"
        };
        let (idx, names) = (c.i64s("task_index")?, c.strings(name)?);
        for i in 0..c.len() {
            tasks.push((idx.value(i), names.value(i).to_string()));
        }
    }
    tasks.sort();
    if tasks.len() != expected || tasks.iter().enumerate().any(|(i, t)| t.0 != i as i64) {
        let reason = format!(
            "info.json says {expected} tasks indexed 0..{expected}, file has {}",
            tasks.len()
        );
        return Err(CoreError::field(path, "task_index", reason));
    }
    Ok(tasks.into_iter().map(|t| t.1).collect())
}

fn parquet_files(dir: &Path) -> Result<Vec<PathBuf>> {
    let mut files = vec![];
    let chunks = std::fs::read_dir(dir).map_err(|e| CoreError::io(dir, e))?;
    for chunk in chunks {
        let chunk = chunk.map_err(|e| CoreError::io(dir, e))?.path();
        for f in std::fs::read_dir(&chunk).map_err(|e| CoreError::io(&chunk, e))? {
            let f = f.map_err(|e| CoreError::io(&chunk, e))?.path();
            if f.extension().is_some_and(|x| x == "parquet") {
                files.push(f);
            }
        }
    }
    files.sort();
    Ok(files)
}

fn read_episode_meta(root: &Path, info: &Info, tasks: &[String]) -> Result<Vec<EpisodeMeta>> {
    let mut out = vec![];
    for path in parquet_files(&root.join("meta/episodes"))? {
        for batch in read_parquet(&path)? {
            let c = Columns::new(&batch, &path);
            read_episode_batch(&c, tasks, &mut out)?;
        }
    }
    let path = root.join("meta/episodes");
    if out.len() != info.total_episodes {
        let reason = format!(
            "info.json says {} episodes, the episode table has {}",
            info.total_episodes,
            out.len()
        );
        return Err(CoreError::field(path, "total_episodes", reason));
    }
    let mut next = 0;
    for (e, ep) in out.iter().enumerate() {
        if ep.from != next {
            let reason = format!("episode {e} starts at {}, expected {next}", ep.from);
            return Err(CoreError::field(&path, "dataset_from_index", reason));
        }
        next += ep.length;
    }
    Ok(out)
}

fn read_episode_batch(c: &Columns, tasks: &[String], out: &mut Vec<EpisodeMeta>) -> Result<()> {
    let (idx, len) = (c.i64s("episode_index")?, c.i64s("length")?);
    let (from, to) = (c.i64s("dataset_from_index")?, c.i64s("dataset_to_index")?);
    let (chunk, file) = (c.i64s("data/chunk_index")?, c.i64s("data/file_index")?);
    let variants = if c.has("handoff/variant") {
        Some(c.strings("handoff/variant")?)
    } else {
        None
    };
    let success = if c.has("handoff/success") {
        Some(c.bools("handoff/success")?)
    } else {
        None
    };
    let names = c.first_strings("tasks")?;
    for (i, name) in names.iter().enumerate() {
        let e = out.len();
        if idx.value(i) != e as i64
            || len.value(i) <= 0
            || to.value(i) - from.value(i) != len.value(i)
        {
            let reason = format!(
                "row {i}: episode_index {}, length {}, from {} to {}",
                idx.value(i),
                len.value(i),
                from.value(i),
                to.value(i)
            );
            return Err(CoreError::field(c.path(), "episode_index/length", reason));
        }
        out.push(EpisodeMeta {
            length: len.value(i) as usize,
            from: from.value(i) as usize,
            task: known_task(c, tasks, name)?,
            variant: variants.map(|v| v.value(i).to_string()).unwrap_or_default(),
            success: success.and_then(|s| s.is_valid(i).then(|| s.value(i))),
            data_file: (chunk.value(i), file.value(i)),
        });
    }
    Ok(())
}

fn known_task(c: &Columns, tasks: &[String], name: &str) -> Result<String> {
    match tasks.iter().find(|t| *t == name) {
        Some(t) => Ok(t.clone()),
        None => Err(CoreError::field(
            c.path(),
            "tasks",
            format!("task {name:?} is not in meta/tasks.parquet"),
        )),
    }
}

fn read_rows(
    root: &Path,
    info: &Info,
    meta: &DatasetInfo,
    episodes: &[EpisodeMeta],
    actions: bool,
    truths: bool,
) -> Result<Rows> {
    let mut files: Vec<(i64, i64)> = episodes.iter().map(|e| e.data_file).collect();
    files.dedup();
    let dim = meta.action_space.dim();
    let mut rows = Rows::default();
    for (chunk, file) in files {
        let path = root.join(format!("data/chunk-{chunk:03}/file-{file:03}.parquet"));
        let start = rows.index.len();
        for batch in read_parquet(&path)? {
            read_row_batch(
                &Columns::new(&batch, &path),
                dim,
                actions,
                truths,
                &mut rows,
            )?;
        }
        rows.files.push((path, rows.index.len() - start));
    }
    if rows.index.len() != info.total_frames {
        let reason = format!(
            "info.json says {} frames, the data files hold {}",
            info.total_frames,
            rows.index.len()
        );
        return Err(CoreError::field(root.join("data"), "total_frames", reason));
    }
    Ok(rows)
}

fn read_row_batch(
    c: &Columns,
    dim: usize,
    actions: bool,
    truths: bool,
    rows: &mut Rows,
) -> Result<()> {
    rows.index.extend(c.i64s("index")?.values().iter());
    rows.episode
        .extend(c.i64s("episode_index")?.values().iter());
    rows.frame.extend(c.i64s("frame_index")?.values().iter());
    rows.timestamp.extend(c.f32s("timestamp")?.values().iter());
    rows.state.extend(c.f32s(STATE_KEY)?.values().iter());
    if actions {
        rows.actions
            .extend(c.f32_lists(ACTION_KEY, dim)?.values().iter());
    }
    if truths {
        rows.truths
            .extend(c.f32_lists(TRUE_ACTION_KEY, dim)?.values().iter());
    }
    let images = c.image_bytes(IMAGE_KEY)?;
    rows.pngs
        .extend((0..images.len()).map(|i| images.value(i).to_vec()));
    Ok(())
}

/// The data file holding global row `row` (for error messages).
fn file_of(rows: &Rows, row: usize) -> PathBuf {
    let mut end = 0;
    for (path, n) in &rows.files {
        end += n;
        if row < end {
            return path.clone();
        }
    }
    PathBuf::from("data")
}

fn assemble(
    meta: &DatasetInfo,
    episodes: &[EpisodeMeta],
    rows: Rows,
    actions: bool,
    truths: bool,
) -> Result<Vec<Episode>> {
    let frames = decode_all(meta, episodes, &rows)?;
    let dim = meta.action_space.dim();
    let mut out = Vec::with_capacity(episodes.len());
    let mut frames = frames.into_iter();
    for (e, ep) in episodes.iter().enumerate() {
        let mut steps = Vec::with_capacity(ep.length);
        for t in 0..ep.length {
            let row = ep.from + t;
            let bad = |field: &str, reason: String| CoreError::Episode {
                path: file_of(&rows, row),
                episode: e,
                frame: t,
                field: field.into(),
                reason,
            };
            if rows.index[row] != row as i64
                || rows.episode[row] != e as i64
                || rows.frame[row] != t as i64
            {
                let reason = format!(
                    "row {row} has index {}, episode {}, frame {}",
                    rows.index[row], rows.episode[row], rows.frame[row]
                );
                return Err(bad("index", reason));
            }
            check_timestamp(rows.timestamp[row], t, meta.fps).map_err(|r| bad("timestamp", r))?;
            let values = |all: &[f32]| all[row * dim..(row + 1) * dim].to_vec();
            let action = actions
                .then(|| read_action(meta, ACTION_KEY, &values(&rows.actions)))
                .transpose()
                .map_err(|r| bad(ACTION_KEY, r))?;
            let true_action = truths
                .then(|| read_action(meta, TRUE_ACTION_KEY, &values(&rows.truths)))
                .transpose()
                .map_err(|r| bad(TRUE_ACTION_KEY, r))?;
            let grasp_state = rows.state[row];
            if !grasp_state.is_finite() {
                return Err(bad(STATE_KEY, "grasp state is not finite".into()));
            }
            let image = frames
                .next()
                .ok_or_else(|| bad(IMAGE_KEY, "frame missing".into()))?;
            steps.push(Step {
                observation: Observation { image, grasp_state },
                action,
                true_action,
            });
        }
        out.push(Episode {
            task: ep.task.clone(),
            variant: ep.variant.clone(),
            steps,
            success: ep.success,
        });
    }
    Ok(out)
}

/// Largest disagreement, in seconds, between a frame's timestamp and `frame_index / fps`
/// (LeRobot's tolerance), plus the rounding of an `f32` timestamp that large.
fn timestamp_tolerance_s(expected_s: f32) -> f32 {
    1e-4 + 4.0 * f32::EPSILON * expected_s
}

/// The frame's timestamp must be `frame_index / fps`: a wrong `fps` in `meta/info.json`
/// would replay and label the data at the wrong rate.
fn check_timestamp(timestamp_s: f32, frame: usize, fps: u32) -> std::result::Result<(), String> {
    let expected_s = frame as f32 / fps as f32;
    if (timestamp_s - expected_s).abs() <= timestamp_tolerance_s(expected_s) {
        return Ok(());
    }
    Err(format!(
        "timestamp {timestamp_s} s disagrees with fps {fps} of meta/info.json, \
         which puts frame {frame} at {expected_s} s"
    ))
}

/// An action read from `key`, checked against [`check_action_values`].
fn read_action(
    meta: &DatasetInfo,
    key: &str,
    values: &[f32],
) -> std::result::Result<Action, String> {
    let action = Action::from_slice(meta.action_space, values).map_err(|e| e.to_string())?;
    check_action_values(meta, key, &action)?;
    Ok(action)
}

/// Decodes every PNG on all cores, checking each against the camera's size.
fn decode_all(meta: &DatasetInfo, episodes: &[EpisodeMeta], rows: &Rows) -> Result<Vec<Frame>> {
    let owners: Vec<(usize, usize)> = episodes
        .iter()
        .enumerate()
        .flat_map(|(e, ep)| (0..ep.length).map(move |t| (e, t)))
        .collect();
    let threads = std::thread::available_parallelism()
        .map(|n| n.get())
        .unwrap_or(1);
    let per = rows.pngs.len().div_ceil(threads).max(1);
    let size = (meta.camera.width, meta.camera.height);
    std::thread::scope(|s| {
        let handles: Vec<_> = (0..rows.pngs.len())
            .step_by(per)
            .map(|start| {
                let owners = &owners;
                s.spawn(move || {
                    (start..(start + per).min(rows.pngs.len()))
                        .map(|row| decode_one(rows, row, owners[row], size))
                        .collect::<Result<Vec<_>>>()
                })
            })
            .collect();
        let mut out = Vec::with_capacity(rows.pngs.len());
        for h in handles {
            out.extend(
                h.join().map_err(|_| {
                    CoreError::invalid("PNG decoding", "a decoder thread panicked")
                })??,
            );
        }
        Ok(out)
    })
}

fn decode_one(
    rows: &Rows,
    row: usize,
    (episode, frame): (usize, usize),
    size: (u32, u32),
) -> Result<Frame> {
    let bad = |reason: String| CoreError::Episode {
        path: file_of(rows, row),
        episode,
        frame,
        field: IMAGE_KEY.into(),
        reason,
    };
    let img = Frame::from_png(&rows.pngs[row]).map_err(|e| bad(e.to_string()))?;
    if (img.width(), img.height()) != size {
        return Err(bad(format!(
            "image is {}x{}, expected {}x{}",
            img.width(),
            img.height(),
            size.0,
            size.1
        )));
    }
    Ok(img)
}
