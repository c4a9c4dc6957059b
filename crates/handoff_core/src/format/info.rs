//! `meta/info.json` and `meta/stats.json`.
use super::{DatasetInfo, ACTION_KEY, FORMAT_VERSION, IMAGE_KEY, STATE_KEY, TRUE_ACTION_KEY};
use crate::error::{CoreError, Result};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::Path;

/// Path of the data files, as LeRobot formats it.
pub const DATA_PATH: &str = "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet";
/// Files per chunk folder.
pub const CHUNKS_SIZE: usize = 1000;
/// Largest data file before a new one is started.
pub const DATA_FILE_SIZE_MB: usize = 100;

/// One feature of `info.json`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Feature {
    /// LeRobot dtype (`image`, `float32`, `int64`).
    pub dtype: String,
    /// Shape of one frame's value.
    pub shape: Vec<usize>,
    /// Component names, or null.
    pub names: Option<Vec<String>>,
}

/// The whole `info.json` (LeRobot keys plus `handoff`).
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Info {
    pub codebase_version: String,
    pub robot_type: Option<String>,
    pub total_episodes: usize,
    pub total_frames: usize,
    pub total_tasks: usize,
    pub chunks_size: usize,
    pub data_files_size_in_mb: usize,
    pub video_files_size_in_mb: usize,
    pub fps: u32,
    pub splits: BTreeMap<String, String>,
    pub data_path: String,
    pub video_path: Option<String>,
    pub features: BTreeMap<String, Feature>,
    pub handoff: Option<DatasetInfo>,
}

fn scalar(dtype: &str) -> Feature {
    Feature {
        dtype: dtype.into(),
        shape: vec![1],
        names: None,
    }
}

fn action_feature(info: &DatasetInfo) -> Feature {
    let names = info
        .action_space
        .names()
        .into_iter()
        .map(String::from)
        .collect();
    Feature {
        dtype: "float32".into(),
        shape: vec![info.action_space.dim()],
        names: Some(names),
    }
}

/// The feature table for a dataset with the given columns.
pub fn features(
    info: &DatasetInfo,
    actions: bool,
    true_actions: bool,
) -> BTreeMap<String, Feature> {
    let (w, h) = (info.camera.width as usize, info.camera.height as usize);
    let image_names = ["height", "width", "channels"].map(String::from).to_vec();
    let mut f = BTreeMap::new();
    f.insert(
        IMAGE_KEY.into(),
        Feature {
            dtype: "image".into(),
            shape: vec![h, w, 3],
            names: Some(image_names),
        },
    );
    let state = Feature {
        dtype: "float32".into(),
        shape: vec![1],
        names: Some(vec!["grasp_state".into()]),
    };
    f.insert(STATE_KEY.into(), state);
    if actions {
        f.insert(ACTION_KEY.into(), action_feature(info));
    }
    if true_actions {
        f.insert(TRUE_ACTION_KEY.into(), action_feature(info));
    }
    f.insert("timestamp".into(), scalar("float32"));
    for key in ["frame_index", "episode_index", "index", "task_index"] {
        f.insert(key.into(), scalar("int64"));
    }
    f
}

/// Builds `info.json` for a dataset.
pub fn build_info(
    info: &DatasetInfo,
    episodes: usize,
    frames: usize,
    tasks: usize,
    actions: bool,
    true_actions: bool,
) -> Info {
    let robot_type = match info.embodiment {
        crate::Embodiment::Robot => "handoff_parallel_gripper",
        crate::Embodiment::Human => "human_hand",
    };
    Info {
        codebase_version: FORMAT_VERSION.into(),
        robot_type: Some(robot_type.into()),
        total_episodes: episodes,
        total_frames: frames,
        total_tasks: tasks,
        chunks_size: CHUNKS_SIZE,
        data_files_size_in_mb: DATA_FILE_SIZE_MB,
        video_files_size_in_mb: 200,
        fps: info.fps,
        splits: BTreeMap::from([("train".to_string(), format!("0:{episodes}"))]),
        data_path: DATA_PATH.into(),
        video_path: None,
        features: features(info, actions, true_actions),
        handoff: Some(info.clone()),
    }
}

/// Writes a value as pretty JSON.
pub fn write_json<T: Serialize>(path: &Path, value: &T) -> Result<()> {
    let text = serde_json::to_string_pretty(value).map_err(|source| CoreError::Json {
        path: path.into(),
        source,
    })?;
    std::fs::write(path, text).map_err(|e| CoreError::io(path, e))
}

/// Reads `info.json`.
pub fn read_info(path: &Path) -> Result<Info> {
    let text = std::fs::read_to_string(path).map_err(|e| CoreError::io(path, e))?;
    serde_json::from_str(&text).map_err(|source| CoreError::Json {
        path: path.into(),
        source,
    })
}

/// Statistics of one feature, LeRobot style (per component; images per channel as `[3,1,1]`).
#[derive(Clone, Debug, Default, Serialize, Deserialize)]
pub struct FeatureStats {
    pub min: serde_json::Value,
    pub max: serde_json::Value,
    pub mean: serde_json::Value,
    pub std: serde_json::Value,
    pub count: Vec<usize>,
}

/// Running per-component statistics.
#[derive(Clone, Debug)]
pub struct Accumulator {
    min: Vec<f64>,
    max: Vec<f64>,
    sum: Vec<f64>,
    sum_sq: Vec<f64>,
    count: usize,
}

impl Accumulator {
    /// An accumulator for `dim` components.
    pub fn new(dim: usize) -> Self {
        Accumulator {
            min: vec![f64::INFINITY; dim],
            max: vec![f64::NEG_INFINITY; dim],
            sum: vec![0.0; dim],
            sum_sq: vec![0.0; dim],
            count: 0,
        }
    }

    /// Adds one sample of `dim` components.
    pub fn push(&mut self, values: &[f64]) {
        for (i, &v) in values.iter().enumerate() {
            self.min[i] = self.min[i].min(v);
            self.max[i] = self.max[i].max(v);
            self.sum[i] += v;
            self.sum_sq[i] += v * v;
        }
        self.count += 1;
    }

    /// Adds pre-summed image statistics: per-channel sums over `pixels` values.
    pub fn push_sums(
        &mut self,
        mins: &[f64],
        maxs: &[f64],
        sums: &[f64],
        sums_sq: &[f64],
        pixels: usize,
    ) {
        for i in 0..self.min.len() {
            self.min[i] = self.min[i].min(mins[i]);
            self.max[i] = self.max[i].max(maxs[i]);
            self.sum[i] += sums[i];
            self.sum_sq[i] += sums_sq[i];
        }
        self.count += pixels;
    }

    /// Finishes into LeRobot's layout; `image` nests each value as `[[v]]` (shape `[3,1,1]`).
    pub fn finish(&self, image: bool, frames: usize) -> FeatureStats {
        let n = self.count.max(1) as f64;
        let mean: Vec<f64> = self.sum.iter().map(|s| s / n).collect();
        let std: Vec<f64> = self
            .sum_sq
            .iter()
            .zip(&mean)
            .map(|(s, m)| (s / n - m * m).max(0.0).sqrt())
            .collect();
        let shape = |v: &[f64]| -> serde_json::Value {
            if image {
                serde_json::json!(v.iter().map(|x| vec![vec![*x]]).collect::<Vec<_>>())
            } else {
                serde_json::json!(v)
            }
        };
        FeatureStats {
            min: shape(&self.min),
            max: shape(&self.max),
            mean: shape(&mean),
            std: shape(&std),
            count: vec![frames],
        }
    }
}
