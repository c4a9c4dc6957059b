//! `handoff export lerobot`: a handoff dataset rewritten with its wrist camera as an mp4 video
//! feature, the layout LeRobot trains from by default, so LeRobot users can train their own
//! policies on handoff's labeled human data. handoff's own datasets keep PNG image features.
//!
//! The dataset is written as handoff writes any dataset (a temporary sibling folder, renamed
//! into place under the output lock); then, still in the temporary folder, the image column
//! leaves the data files for `videos/observation.images.wrist/chunk-000/file-000.mp4` (every
//! episode one after the other), `meta/episodes` gains each episode's video file and time range,
//! and `meta/info.json` declares the feature as `video`.
use crate::error::{ImportError, Result};
use crate::ffmpeg::{self, Codec};
use crate::table::read_parquet;
use arrow::array::{ArrayRef, Float64Array, Int64Array, RecordBatch};
use arrow::datatypes::{Field, Schema};
use handoff_core::output::{
    check_no_orphan, check_not_input, check_replaceable, clean_stale_siblings, replace_folder,
    sibling, OutputKind, OutputLock,
};
use handoff_core::{CoreError, Dataset, Frame, WriteMode, IMAGE_KEY};
use std::path::Path;
use std::sync::Arc;

/// Where the video of the wrist camera goes, relative to the dataset root.
const VIDEO_PATH: &str = "videos/{video_key}/chunk-{chunk_index:03d}/file-{file_index:03d}.mp4";

/// Writes `ds` (read from `input`) to `out` as a LeRobot v3.0 dataset with a video feature.
pub fn export_lerobot(
    ds: &Dataset,
    input: &Path,
    out: &Path,
    codec: Codec,
    mode: WriteMode,
) -> Result<()> {
    let _lock = OutputLock::acquire(out)?;
    clean_stale_siblings(out)?;
    check_target(out, input, mode)?;
    let tmp = sibling(out, &format!("tmp-{}", std::process::id()))?;
    if tmp.exists() {
        std::fs::remove_dir_all(&tmp).map_err(|e| ImportError::io(&tmp, e))?;
    }
    let result = ds
        .write(&tmp, WriteMode::CreateNew)
        .map_err(ImportError::from)
        .and_then(|()| to_video(ds, &tmp, codec));
    if let Err(e) = result {
        let _ = std::fs::remove_dir_all(&tmp);
        return Err(e);
    }
    Ok(replace_folder(&tmp, out)?)
}

fn check_target(out: &Path, input: &Path, mode: WriteMode) -> Result<()> {
    check_not_input(out, &[input])?;
    check_no_orphan(out)?;
    if std::fs::symlink_metadata(out).is_err() {
        return Ok(());
    }
    if mode == WriteMode::CreateNew {
        return Err(CoreError::Exists { path: out.into() }.into());
    }
    Ok(check_replaceable(out, OutputKind::Dataset, &[input])?)
}

fn to_video(ds: &Dataset, dir: &Path, codec: Codec) -> Result<()> {
    let video = dir.join(
        VIDEO_PATH
            .replace("{video_key}", IMAGE_KEY)
            .replace("{chunk_index:03d}", "000")
            .replace("{file_index:03d}", "000"),
    );
    let parent = video.parent().expect("the video path has folders");
    std::fs::create_dir_all(parent).map_err(|e| ImportError::io(parent, e))?;
    let frames: Vec<&Frame> = ds
        .episodes
        .iter()
        .flat_map(|e| e.steps.iter().map(|s| &s.observation.image))
        .collect();
    ffmpeg::encode(&video, &frames, ds.info.fps, codec)?;
    for file in parquet_files(&dir.join("data"))? {
        drop_image_column(&file)?;
    }
    add_video_columns(ds, &dir.join("meta/episodes/chunk-000/file-000.parquet"))?;
    declare_video(ds, &dir.join("meta/info.json"), codec)
}

fn parquet_files(dir: &Path) -> Result<Vec<std::path::PathBuf>> {
    let mut files = Vec::new();
    for chunk in std::fs::read_dir(dir).map_err(|e| ImportError::io(dir, e))? {
        let chunk = chunk.map_err(|e| ImportError::io(dir, e))?.path();
        for file in std::fs::read_dir(&chunk).map_err(|e| ImportError::io(&chunk, e))? {
            files.push(file.map_err(|e| ImportError::io(&chunk, e))?.path());
        }
    }
    files.sort();
    Ok(files)
}

fn drop_image_column(path: &Path) -> Result<()> {
    let batches = read_parquet(path)?;
    let kept: Vec<RecordBatch> = batches
        .iter()
        .map(|b| {
            let keep: Vec<usize> = (0..b.num_columns())
                .filter(|&i| b.schema().field(i).name() != IMAGE_KEY)
                .collect();
            b.project(&keep)
        })
        .collect::<std::result::Result<_, _>>()
        .map_err(|e| ImportError::field(path, IMAGE_KEY, e.to_string()))?;
    write_batches(path, &kept)
}

fn add_video_columns(ds: &Dataset, path: &Path) -> Result<()> {
    let batches = read_parquet(path)?;
    let [batch] = batches.as_slice() else {
        return Err(ImportError::field(
            path,
            "episodes",
            "expected one record batch",
        ));
    };
    let fps = ds.info.fps as f64;
    let mut from = Vec::new();
    let mut frames = 0usize;
    for ep in &ds.episodes {
        from.push(frames as f64 / fps);
        frames += ep.len();
    }
    let to: Vec<f64> = from
        .iter()
        .zip(&ds.episodes)
        .map(|(f, e)| f + e.len() as f64 / fps)
        .collect();
    let n = ds.episodes.len();
    let key = |s: &str| format!("videos/{IMAGE_KEY}/{s}");
    let extra: Vec<(String, ArrayRef)> = vec![
        (
            key("chunk_index"),
            Arc::new(Int64Array::from(vec![0i64; n])),
        ),
        (key("file_index"), Arc::new(Int64Array::from(vec![0i64; n]))),
        (key("from_timestamp"), Arc::new(Float64Array::from(from))),
        (key("to_timestamp"), Arc::new(Float64Array::from(to))),
    ];
    let mut fields: Vec<Field> = batch
        .schema()
        .fields()
        .iter()
        .map(|f| f.as_ref().clone())
        .collect();
    let mut columns: Vec<ArrayRef> = batch.columns().to_vec();
    for (name, array) in extra {
        fields.push(Field::new(name, array.data_type().clone(), true));
        columns.push(array);
    }
    let schema = Arc::new(Schema::new_with_metadata(
        fields,
        batch.schema().metadata().clone(),
    ));
    let batch = RecordBatch::try_new(schema, columns)
        .map_err(|e| ImportError::field(path, "episodes", e.to_string()))?;
    write_batches(path, &[batch])
}

fn write_batches(path: &Path, batches: &[RecordBatch]) -> Result<()> {
    let Some(first) = batches.first() else {
        return Ok(());
    };
    let bad = |e: parquet::errors::ParquetError| ImportError::field(path, "parquet", e.to_string());
    let file = std::fs::File::create(path).map_err(|e| ImportError::io(path, e))?;
    let props = parquet::file::properties::WriterProperties::builder()
        .set_compression(parquet::basic::Compression::SNAPPY)
        .build();
    let mut writer =
        parquet::arrow::ArrowWriter::try_new(file, first.schema(), Some(props)).map_err(bad)?;
    for batch in batches {
        writer.write(batch).map_err(bad)?;
    }
    writer.close().map_err(bad)?;
    Ok(())
}

fn declare_video(ds: &Dataset, path: &Path, codec: Codec) -> Result<()> {
    let text = std::fs::read_to_string(path).map_err(|e| ImportError::io(path, e))?;
    let mut info: serde_json::Value = serde_json::from_str(&text)
        .map_err(|e| ImportError::field(path, "info.json", e.to_string()))?;
    let (w, h) = (ds.info.camera.width, ds.info.camera.height);
    info["video_path"] = VIDEO_PATH.into();
    info["features"][IMAGE_KEY] = serde_json::json!({
        "dtype": "video",
        "shape": [h, w, 3],
        "names": ["height", "width", "channels"],
        "info": {
            "video.height": h,
            "video.width": w,
            "video.codec": codec.name(),
            "video.pix_fmt": "yuv420p",
            "video.is_depth_map": false,
            "video.fps": ds.info.fps,
            "video.channels": 3,
            "has_audio": false
        }
    });
    let text = serde_json::to_string_pretty(&info)
        .map_err(|e| ImportError::field(path, "info.json", e.to_string()))?;
    std::fs::write(path, text).map_err(|e| ImportError::io(path, e))
}
