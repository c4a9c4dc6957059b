//! Writing a dataset atomically.
use super::columns::*;
use super::info::{
    build_info, write_json, Accumulator, FeatureStats, CHUNKS_SIZE, DATA_FILE_SIZE_MB,
};
use super::{
    check_action_values, Dataset, WriteMode, ACTION_KEY, IMAGE_KEY, STATE_KEY, TRUE_ACTION_KEY,
};
use crate::data::{Action, Episode};
use crate::error::{CoreError, Result};
use crate::output::{
    check_no_orphan, check_not_input, check_replaceable, clean_stale_siblings, sibling, OutputKind,
    OutputLock,
};
use arrow::array::ArrayRef;
use std::collections::{BTreeMap, HashMap};
use std::path::{Path, PathBuf};

/// One data file's share of the episodes.
struct FileSlot {
    chunk: usize,
    file: usize,
    episodes: std::ops::Range<usize>,
}

/// Writes `ds` to `root` while holding `root`'s [`OutputLock`], so a second writer of the same
/// folder fails instead of replacing what the first one wrote.
pub fn write_dataset(ds: &Dataset, root: &Path, mode: WriteMode, inputs: &[&Path]) -> Result<()> {
    validate(ds)?;
    let _lock = OutputLock::acquire(root)?;
    clean_stale_siblings(root)?;
    check_target(root, mode, inputs)?;
    let tmp = temporary(root, "tmp")?;
    if tmp.exists() {
        std::fs::remove_dir_all(&tmp).map_err(|e| CoreError::io(&tmp, e))?;
    }
    let result = write_into(ds, &tmp).and_then(|()| OutputKind::Dataset.mark(&tmp));
    if let Err(e) = result {
        let _ = std::fs::remove_dir_all(&tmp);
        return Err(e);
    }
    crate::output::replace_folder(&tmp, root)
}

/// Refuses an output that is one of the inputs, a missing one whose only copy a killed writer
/// left aside, an existing one under [`WriteMode::CreateNew`], and under
/// [`WriteMode::Overwrite`] anything but a dataset handoff wrote.
pub fn check_target(root: &Path, mode: WriteMode, inputs: &[&Path]) -> Result<()> {
    check_not_input(root, inputs)?;
    check_no_orphan(root)?;
    if std::fs::symlink_metadata(root).is_err() {
        return Ok(());
    }
    if mode == WriteMode::CreateNew {
        return Err(CoreError::Exists { path: root.into() });
    }
    if is_unmarked_handoff_dataset(root)? {
        return Ok(());
    }
    check_replaceable(root, OutputKind::Dataset, inputs)
}

/// A dataset written before marker files existed: no marker, but a `meta/info.json` that
/// holds handoff's `handoff` metadata key.
fn is_unmarked_handoff_dataset(root: &Path) -> Result<bool> {
    if !root.is_dir() || OutputKind::of(root)?.is_some() {
        return Ok(false);
    }
    let path = root.join("meta/info.json");
    let Ok(text) = std::fs::read_to_string(&path) else {
        return Ok(false);
    };
    let value: serde_json::Value = match serde_json::from_str(&text) {
        Ok(value) => value,
        Err(_) => return Ok(false),
    };
    Ok(value
        .get("handoff")
        .is_some_and(serde_json::Value::is_object))
}

/// `parent/.name.KIND-pid`: a sibling on the same file system, so rename is atomic.
fn temporary(root: &Path, kind: &str) -> Result<PathBuf> {
    sibling(root, &format!("{kind}-{}", std::process::id()))
}

fn validate(ds: &Dataset) -> Result<()> {
    let here = Path::new("<dataset being written>");
    let (actions, truths) = (ds.has_actions(), ds.has_true_actions());
    if ds.info.fps == 0 {
        return Err(CoreError::field(here, "fps", "must be at least 1"));
    }
    for (e, ep) in ds.episodes.iter().enumerate() {
        let bad = |frame: usize, field: &str, reason: String| CoreError::Episode {
            path: here.into(),
            episode: e,
            frame,
            field: field.into(),
            reason,
        };
        if ep.is_empty() {
            return Err(bad(0, "steps", "episode has no steps".into()));
        }
        for (t, step) in ep.steps.iter().enumerate() {
            let img = &step.observation.image;
            if (img.width(), img.height()) != (ds.info.camera.width, ds.info.camera.height) {
                let reason = format!(
                    "image is {}x{}, camera says {}x{}",
                    img.width(),
                    img.height(),
                    ds.info.camera.width,
                    ds.info.camera.height
                );
                return Err(bad(t, IMAGE_KEY, reason));
            }
            check_action(ds, ACTION_KEY, step.action.as_ref(), actions)
                .map_err(|r| bad(t, ACTION_KEY, r))?;
            check_action(ds, TRUE_ACTION_KEY, step.true_action.as_ref(), truths)
                .map_err(|r| bad(t, TRUE_ACTION_KEY, r))?;
            if !step.observation.grasp_state.is_finite() {
                return Err(bad(t, STATE_KEY, "grasp state is not finite".into()));
            }
        }
    }
    Ok(())
}

fn check_action(
    ds: &Dataset,
    key: &str,
    action: Option<&Action>,
    required: bool,
) -> std::result::Result<(), String> {
    let dim = ds.info.action_space.dim();
    match action {
        None if required => Err("some steps have an action and this one has none".into()),
        None => Ok(()),
        Some(_) if !required => Err("some steps have no action and this one has one".into()),
        Some(a) if a.to_vec().len() != dim => Err(format!(
            "action has {} values, the action space needs {dim}",
            a.to_vec().len()
        )),
        Some(a) => check_action_values(&ds.info, key, a),
    }
}

pub(crate) fn write_into(ds: &Dataset, dir: &Path) -> Result<()> {
    for sub in ["meta/episodes/chunk-000", "data"] {
        let p = dir.join(sub);
        std::fs::create_dir_all(&p).map_err(|e| CoreError::io(&p, e))?;
    }
    let pngs = encode_all(&ds.episodes)?;
    let tasks = task_list(&ds.episodes);
    let slots = plan_files(&pngs);
    let mut stats = StatsSet::new(ds);
    let mut offset = 0usize;
    let mut episode_files = vec![(0, 0); ds.episodes.len()];
    for slot in &slots {
        let path = dir.join(format!(
            "data/chunk-{:03}/file-{:03}.parquet",
            slot.chunk, slot.file
        ));
        std::fs::create_dir_all(path.parent().unwrap_or(dir)).map_err(|e| CoreError::io(dir, e))?;
        let columns = data_columns(ds, slot, &pngs, &tasks, offset, &mut stats)?;
        write_parquet(&path, columns, HashMap::new())?;
        for e in slot.episodes.clone() {
            episode_files[e] = (slot.chunk, slot.file);
            offset += ds.episodes[e].len();
        }
    }
    write_episodes(ds, dir, &tasks, &episode_files)?;
    write_tasks(dir, &tasks)?;
    let info = build_info(
        &ds.info,
        ds.episodes.len(),
        ds.num_frames(),
        tasks.len(),
        ds.has_actions(),
        ds.has_true_actions(),
    );
    write_json(&dir.join("meta/stats.json"), &stats.finish(ds.num_frames()))?;
    write_json(&dir.join("meta/info.json"), &info)
}

/// PNG bytes of every frame, episode by episode, encoded on all cores.
fn encode_all(episodes: &[Episode]) -> Result<Vec<Vec<Vec<u8>>>> {
    let threads = std::thread::available_parallelism()
        .map(|n| n.get())
        .unwrap_or(1)
        .min(episodes.len().max(1));
    let per = episodes.len().div_ceil(threads.max(1)).max(1);
    std::thread::scope(|s| {
        let handles: Vec<_> = episodes
            .chunks(per)
            .map(|chunk| {
                s.spawn(move || chunk.iter().map(encode_episode).collect::<Result<Vec<_>>>())
            })
            .collect();
        let mut out = Vec::with_capacity(episodes.len());
        for h in handles {
            let part = h
                .join()
                .map_err(|_| CoreError::invalid("PNG encoding", "an encoder thread panicked"))??;
            out.extend(part);
        }
        Ok(out)
    })
}

fn encode_episode(ep: &Episode) -> Result<Vec<Vec<u8>>> {
    ep.steps
        .iter()
        .map(|s| s.observation.image.to_png())
        .collect()
}

/// Distinct task strings in order of first use.
pub fn task_list(episodes: &[Episode]) -> Vec<String> {
    let mut tasks: Vec<String> = Vec::new();
    for ep in episodes {
        if !tasks.contains(&ep.task) {
            tasks.push(ep.task.clone());
        }
    }
    tasks
}

/// Groups whole episodes into data files of at most `DATA_FILE_SIZE_MB` of PNG bytes.
fn plan_files(pngs: &[Vec<Vec<u8>>]) -> Vec<FileSlot> {
    let limit = DATA_FILE_SIZE_MB * 1024 * 1024;
    let (mut slots, mut start, mut bytes) = (Vec::new(), 0usize, 0usize);
    for (e, ep) in pngs.iter().enumerate() {
        let size: usize = ep.iter().map(Vec::len).sum();
        if e > start && bytes + size > limit {
            slots.push(e);
            start = e;
            bytes = 0;
        }
        bytes += size;
    }
    let mut bounds = vec![0];
    bounds.extend(slots);
    bounds.push(pngs.len());
    bounds
        .windows(2)
        .enumerate()
        .map(|(i, w)| FileSlot {
            chunk: i / CHUNKS_SIZE,
            file: i % CHUNKS_SIZE,
            episodes: w[0]..w[1],
        })
        .collect()
}

fn data_columns<'a>(
    ds: &'a Dataset,
    slot: &FileSlot,
    pngs: &'a [Vec<Vec<u8>>],
    tasks: &[String],
    offset: usize,
    stats: &mut StatsSet,
) -> Result<Vec<(&'static str, ArrayRef)>> {
    let dim = ds.info.action_space.dim();
    let mut c = RowColumns::default();
    for e in slot.episodes.clone() {
        let ep = &ds.episodes[e];
        let task = tasks.iter().position(|t| *t == ep.task).unwrap_or(0) as i64;
        for (t, step) in ep.steps.iter().enumerate() {
            c.images.push(&pngs[e][t]);
            c.state.push(step.observation.grasp_state);
            if let Some(a) = &step.action {
                c.actions.extend(a.to_vec());
            }
            if let Some(a) = &step.true_action {
                c.truths.extend(a.to_vec());
            }
            c.timestamp.push(t as f32 / ds.info.fps as f32);
            c.frame.push(t as i64);
            c.episode.push(e as i64);
            c.index.push((offset + c.frame.len() - 1) as i64);
            c.task.push(task);
            let scalars = [
                t as f64 / ds.info.fps as f64,
                t as f64,
                e as f64,
                (offset + c.frame.len() - 1) as f64,
                task as f64,
            ];
            stats.push(step, scalars);
        }
    }
    c.into_columns(dim)
}

#[derive(Default)]
struct RowColumns<'a> {
    images: Vec<&'a [u8]>,
    state: Vec<f32>,
    actions: Vec<f32>,
    truths: Vec<f32>,
    timestamp: Vec<f32>,
    frame: Vec<i64>,
    episode: Vec<i64>,
    index: Vec<i64>,
    task: Vec<i64>,
}

impl RowColumns<'_> {
    fn into_columns(self, dim: usize) -> Result<Vec<(&'static str, ArrayRef)>> {
        let mut cols = vec![
            (IMAGE_KEY, image_column(&self.images)),
            (STATE_KEY, f32_column(self.state)),
        ];
        if !self.actions.is_empty() {
            cols.push((ACTION_KEY, f32_list_column(self.actions, dim)?));
        }
        if !self.truths.is_empty() {
            cols.push((TRUE_ACTION_KEY, f32_list_column(self.truths, dim)?));
        }
        cols.push(("timestamp", f32_column(self.timestamp)));
        cols.push(("frame_index", i64_column(self.frame)));
        cols.push(("episode_index", i64_column(self.episode)));
        cols.push(("index", i64_column(self.index)));
        cols.push(("task_index", i64_column(self.task)));
        Ok(cols)
    }
}

fn write_episodes(
    ds: &Dataset,
    dir: &Path,
    tasks: &[String],
    files: &[(usize, usize)],
) -> Result<()> {
    let n = ds.episodes.len();
    let mut from = Vec::with_capacity(n);
    let mut acc = 0i64;
    for ep in &ds.episodes {
        from.push(acc);
        acc += ep.len() as i64;
    }
    let lengths: Vec<i64> = ds.episodes.iter().map(|e| e.len() as i64).collect();
    let to: Vec<i64> = from.iter().zip(&lengths).map(|(f, l)| f + l).collect();
    let task_rows = ds
        .episodes
        .iter()
        .map(|e| {
            vec![tasks
                .iter()
                .find(|t| **t == e.task)
                .cloned()
                .unwrap_or_default()]
        })
        .collect();
    let columns = vec![
        ("episode_index", i64_column((0..n as i64).collect())),
        ("tasks", string_list_column(task_rows)),
        ("length", i64_column(lengths)),
        (
            "data/chunk_index",
            i64_column(files.iter().map(|f| f.0 as i64).collect()),
        ),
        (
            "data/file_index",
            i64_column(files.iter().map(|f| f.1 as i64).collect()),
        ),
        ("dataset_from_index", i64_column(from)),
        ("dataset_to_index", i64_column(to)),
        ("meta/episodes/chunk_index", i64_column(vec![0; n])),
        ("meta/episodes/file_index", i64_column(vec![0; n])),
        (
            "handoff/variant",
            string_column(ds.episodes.iter().map(|e| e.variant.clone()).collect()),
        ),
        (
            "handoff/success",
            bool_column(ds.episodes.iter().map(|e| e.success).collect()),
        ),
    ];
    write_parquet(
        &dir.join("meta/episodes/chunk-000/file-000.parquet"),
        columns,
        HashMap::new(),
    )
}

/// `tasks.parquet` as pandas writes a DataFrame indexed by task string (what LeRobot reads).
fn write_tasks(dir: &Path, tasks: &[String]) -> Result<()> {
    let pandas = serde_json::json!({
        "index_columns": ["__index_level_0__"],
        "column_indexes": [{"name": null, "field_name": null, "pandas_type": "unicode", "numpy_type": "object", "metadata": {"encoding": "UTF-8"}}],
        "columns": [
            {"name": "task_index", "field_name": "task_index", "pandas_type": "int64", "numpy_type": "int64", "metadata": null},
            {"name": null, "field_name": "__index_level_0__", "pandas_type": "unicode", "numpy_type": "object", "metadata": null}
        ],
        "creator": {"library": "handoff", "version": env!("CARGO_PKG_VERSION")},
        "pandas_version": "2.2.0"
    });
    let columns = vec![
        ("task_index", i64_column((0..tasks.len() as i64).collect())),
        ("__index_level_0__", string_column(tasks.to_vec())),
    ];
    let meta = HashMap::from([("pandas".to_string(), pandas.to_string())]);
    write_parquet(&dir.join("meta/tasks.parquet"), columns, meta)
}

/// Statistics of every feature, accumulated while the data columns are built.
struct StatsSet {
    image: Accumulator,
    state: Accumulator,
    action: Option<Accumulator>,
    truth: Option<Accumulator>,
    scalars: [Accumulator; 5],
}

impl StatsSet {
    fn new(ds: &Dataset) -> Self {
        let dim = ds.info.action_space.dim();
        StatsSet {
            image: Accumulator::new(3),
            state: Accumulator::new(1),
            action: ds.has_actions().then(|| Accumulator::new(dim)),
            truth: ds.has_true_actions().then(|| Accumulator::new(dim)),
            scalars: std::array::from_fn(|_| Accumulator::new(1)),
        }
    }

    /// Adds one step; `scalars` are timestamp, frame_index, episode_index, index, task_index.
    fn push(&mut self, step: &crate::data::Step, scalars: [f64; 5]) {
        self.push_image(step.observation.image.pixels());
        self.state.push(&[step.observation.grasp_state as f64]);
        if let (Some(acc), Some(a)) = (&mut self.action, &step.action) {
            acc.push(&a.to_vec().iter().map(|&v| v as f64).collect::<Vec<_>>());
        }
        if let (Some(acc), Some(a)) = (&mut self.truth, &step.true_action) {
            acc.push(&a.to_vec().iter().map(|&v| v as f64).collect::<Vec<_>>());
        }
        for (acc, v) in self.scalars.iter_mut().zip(scalars) {
            acc.push(&[v]);
        }
    }

    /// Per-channel statistics of pixel values scaled to [0, 1], as LeRobot computes them.
    fn push_image(&mut self, pixels: &[u8]) {
        let (mut mins, mut maxs) = ([f64::INFINITY; 3], [f64::NEG_INFINITY; 3]);
        let (mut sums, mut sq) = ([0.0f64; 3], [0.0f64; 3]);
        for px in pixels.chunks_exact(3) {
            for c in 0..3 {
                let v = px[c] as f64 / 255.0;
                mins[c] = mins[c].min(v);
                maxs[c] = maxs[c].max(v);
                sums[c] += v;
                sq[c] += v * v;
            }
        }
        self.image
            .push_sums(&mins, &maxs, &sums, &sq, pixels.len() / 3);
    }

    fn finish(&self, frames: usize) -> BTreeMap<String, FeatureStats> {
        let mut out = BTreeMap::new();
        out.insert(IMAGE_KEY.to_string(), self.image.finish(true, frames));
        out.insert(STATE_KEY.to_string(), self.state.finish(false, frames));
        if let Some(a) = &self.action {
            out.insert(ACTION_KEY.to_string(), a.finish(false, frames));
        }
        if let Some(a) = &self.truth {
            out.insert(TRUE_ACTION_KEY.to_string(), a.finish(false, frames));
        }
        for (name, acc) in [
            "timestamp",
            "frame_index",
            "episode_index",
            "index",
            "task_index",
        ]
        .iter()
        .zip(&self.scalars)
        {
            out.insert(name.to_string(), acc.finish(false, frames));
        }
        out
    }
}
