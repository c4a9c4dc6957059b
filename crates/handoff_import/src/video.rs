//! `handoff import video`: video files or folders of numbered images from a forearm camera
//! into a human-demo dataset (no action column; `handoff label` adds one).
//!
//! One file or folder is one episode unless a cut list says otherwise:
//!
//! ```toml
//! # cuts.toml: paths are relative to this file; times are seconds or "m:ss.s" from the
//! # first frame, as a video player shows them.
//! [[episode]]
//! source = "GX010123.MP4"
//! start = "0:12.5"
//! end = 31.0
//! variant = "kitchen"     # optional, else --variant
//! ```
use crate::error::{ImportError, Result};
use crate::ffmpeg::{self, Decode, VideoProbe};
use crate::resample::{square_frame, step_frames};
use handoff_core::{
    ActionSpace, CameraInfo, Dataset, DatasetInfo, Embodiment, Episode, EpisodeKind, EpisodeSource,
    Frame, Observation, Provenance, Step, GRIPPER_OPEN, IMAGE_SIZE,
};
use serde::Deserialize;
use std::path::{Path, PathBuf};

/// What `handoff import video` converts, and how.
#[derive(Clone, Debug)]
pub struct VideoImport {
    /// Video files or image folders, one episode each (ignored entries: none).
    pub sources: Vec<PathBuf>,
    /// A cut list naming episodes by source and time range, instead of one per source.
    pub cuts: Option<PathBuf>,
    /// Dataset rate in Hz (the paper's 5 Hz by default).
    pub fps: u32,
    /// Frame rate of image folders (videos carry their own).
    pub image_fps: Option<f64>,
    /// Task name recorded on every episode.
    pub task: String,
    /// Variant name for episodes the cut list gives none.
    pub variant: String,
    /// Camera name recorded in the metadata.
    pub camera: String,
    /// The camera's vertical field of view, degrees.
    pub fov_deg: f32,
    /// Action space the labels will have.
    pub action_space: ActionSpace,
    /// Accept a variable frame rate and resample it by timestamp (gaps stay errors).
    pub variable_rate: bool,
}

/// One planned episode: a source and a time range.
#[derive(Clone, Debug, PartialEq)]
struct Cut {
    source: PathBuf,
    start_s: f64,
    end_s: Option<f64>,
    variant: Option<String>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct CutFile {
    episode: Vec<CutEntry>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct CutEntry {
    source: PathBuf,
    start: Option<TimeValue>,
    end: Option<TimeValue>,
    variant: Option<String>,
}

/// Seconds, or a clock string `h:mm:ss.s` / `m:ss.s` / `ss.s`.
#[derive(Deserialize)]
#[serde(untagged)]
enum TimeValue {
    Seconds(f64),
    Clock(String),
}

impl TimeValue {
    fn seconds(&self) -> Option<f64> {
        let s = match self {
            TimeValue::Seconds(s) => *s,
            TimeValue::Clock(text) => parse_clock(text)?,
        };
        (s.is_finite() && s >= 0.0).then_some(s)
    }
}

fn parse_clock(text: &str) -> Option<f64> {
    text.trim().split(':').try_fold(0.0, |acc, part| {
        Some(acc * 60.0 + part.trim().parse::<f64>().ok()?)
    })
}

/// Reads a cut list; sources are resolved against the list's folder.
fn read_cuts(path: &Path) -> Result<Vec<Cut>> {
    let text = std::fs::read_to_string(path).map_err(|e| ImportError::io(path, e))?;
    let file: CutFile = toml::from_str(&text).map_err(|source| ImportError::Toml {
        path: path.into(),
        source,
    })?;
    let base = path.parent().unwrap_or(Path::new("."));
    file.episode
        .iter()
        .enumerate()
        .map(|(i, entry)| cut_of(path, base, i, entry))
        .collect()
}

fn cut_of(path: &Path, base: &Path, i: usize, entry: &CutEntry) -> Result<Cut> {
    let time = |value: &Option<TimeValue>, key: &str| match value {
        None => Ok(None),
        Some(v) => v.seconds().map(Some).ok_or_else(|| {
            ImportError::field(
                path,
                &format!("episode[{i}].{key}"),
                "not a time (seconds, or m:ss.s)",
            )
        }),
    };
    let start_s = time(&entry.start, "start")?.unwrap_or(0.0);
    let end_s = time(&entry.end, "end")?;
    if end_s.is_some_and(|end| end <= start_s) {
        return Err(ImportError::field(
            path,
            &format!("episode[{i}].end"),
            "ends before it starts",
        ));
    }
    Ok(Cut {
        source: base.join(&entry.source),
        start_s,
        end_s,
        variant: entry.variant.clone(),
    })
}

/// Where an import is: episode `episode` of `episodes` (from 0), step `step` of its `steps`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Progress {
    /// The episode being decoded.
    pub episode: usize,
    /// Episodes in all.
    pub episodes: usize,
    /// Steps decoded of this episode.
    pub step: usize,
    /// Steps this episode will have.
    pub steps: usize,
}

/// Converts the sources into a human-demo dataset; `on_progress` reports every decoded step.
pub fn import_video(opts: &VideoImport, on_progress: &mut dyn FnMut(Progress)) -> Result<Dataset> {
    if opts.fps == 0 {
        return Err(ImportError::field("--fps", "fps", "must be at least 1"));
    }
    let cuts = plan(opts)?;
    let mut episodes = Vec::with_capacity(cuts.len());
    let mut sources = Vec::with_capacity(cuts.len());
    for (i, cut) in cuts.iter().enumerate() {
        let mut report = |step, steps| {
            on_progress(Progress {
                episode: i,
                episodes: cuts.len(),
                step,
                steps,
            })
        };
        let (frames, source) = import_cut(opts, cut, &mut report)?;
        let variant = cut.variant.clone().unwrap_or_else(|| opts.variant.clone());
        episodes.push(episode(&opts.task, &variant, frames));
        sources.push(source);
    }
    Ok(Dataset {
        info: dataset_info(opts, &episodes, sources),
        episodes,
    })
}

fn plan(opts: &VideoImport) -> Result<Vec<Cut>> {
    let cuts = match &opts.cuts {
        Some(path) => read_cuts(path)?,
        None => opts
            .sources
            .iter()
            .map(|source| Cut {
                source: source.clone(),
                start_s: 0.0,
                end_s: None,
                variant: None,
            })
            .collect(),
    };
    if cuts.is_empty() {
        return Err(ImportError::field(
            "import video",
            "sources",
            "no video files, folders or cut-list episodes given",
        ));
    }
    Ok(cuts)
}

/// The frames of one cut at the dataset rate, and where they came from; `report(step, steps)`
/// follows the decoding.
fn import_cut(
    opts: &VideoImport,
    cut: &Cut,
    report: &mut dyn FnMut(usize, usize),
) -> Result<(Vec<Frame>, EpisodeSource)> {
    if cut.source.is_dir() {
        let (frames, source) = import_image_folder(opts, cut)?;
        report(frames.len(), frames.len());
        return Ok((frames, source));
    }
    // Decoding starts at once; every packet's timestamp is read beside it and checked after.
    let header = ffmpeg::probe_header(&cut.source)?;
    let guess_end = cut
        .end_s
        .unwrap_or(header.duration_s)
        .min(header.duration_s);
    let guess = expected_steps(cut.start_s, guess_end, opts.fps);
    let request = Decode {
        path: &cut.source,
        start_s: cut.start_s,
        duration_s: cut.end_s.map(|end| end - cut.start_s),
        fps: opts.fps as f64,
        source_fps: header.nominal_fps,
        size: IMAGE_SIZE,
    };
    let (probe, frames) = std::thread::scope(|s| {
        let probe = s.spawn(|| ffmpeg::probe(&cut.source));
        let frames = ffmpeg::decode(&request, &mut |k| report(k.min(guess), guess));
        (probe.join().expect("the probe thread panicked"), frames)
    });
    let probe = probe?;
    let end_s = check_video(opts, cut, &probe)?;
    let steps = expected_steps(cut.start_s, end_s, opts.fps);
    let frames = frames?;
    let frames = check_count(&cut.source, frames, steps)?;
    let source = EpisodeSource {
        file: cut.source.display().to_string(),
        key: None,
        start_s: cut.start_s,
        end_s,
        source_fps: probe.average_fps(),
    };
    Ok((frames, source))
}

/// Number of steps in `[start, end)` at `fps`: step `k` is at `start + k / fps`.
fn expected_steps(start_s: f64, end_s: f64, fps: u32) -> usize {
    ((end_s - start_s) * fps as f64 - 1e-6).ceil().max(0.0) as usize
}

/// Checks timing and range; returns the cut's end in player time.
fn check_video(opts: &VideoImport, cut: &Cut, probe: &VideoProbe) -> Result<f64> {
    let path = &cut.source;
    let Some(&first) = probe.frame_times_s.first() else {
        return Err(ImportError::video(path, "it holds zero video frames"));
    };
    let times: Vec<f64> = probe.frame_times_s.iter().map(|t| t - first).collect();
    let duration = probe.duration_s();
    let end_s = cut.end_s.unwrap_or(duration);
    if cut.start_s >= duration || end_s > duration + 0.5 / probe.nominal_fps {
        let reason = format!(
            "the cut {:.3}–{end_s:.3} s lies outside the video, which is {duration:.3} s long",
            cut.start_s
        );
        return Err(ImportError::video(path, reason));
    }
    let window: Vec<f64> = times
        .iter()
        .copied()
        .filter(|t| *t >= cut.start_s - 1.0 && *t <= end_s + 1.0)
        .collect();
    check_gaps(path, &window, opts.fps)?;
    if !opts.variable_rate {
        check_constant_rate(path, &window)?;
    }
    Ok(end_s.min(duration))
}

/// A stretch without frames longer than one dataset step would repeat an old frame as new.
fn check_gaps(path: &Path, times: &[f64], fps: u32) -> Result<()> {
    let step = 1.0 / fps as f64;
    for pair in times.windows(2) {
        if pair[1] - pair[0] > step + 1e-6 {
            let reason = format!(
                "no frame between {:.3} s and {:.3} s (a gap of {:.3} s, longer than one {step:.3} s step at {fps} Hz): dropped frames or a paused recording; cut around it",
                pair[0],
                pair[1],
                pair[1] - pair[0]
            );
            return Err(ImportError::video(path, reason));
        }
    }
    Ok(())
}

/// Frame intervals more than 25 % away from their median: a variable frame rate.
fn check_constant_rate(path: &Path, times: &[f64]) -> Result<()> {
    let intervals: Vec<f64> = times.windows(2).map(|w| w[1] - w[0]).collect();
    if intervals.len() < 2 {
        return Ok(());
    }
    let mut sorted = intervals.clone();
    sorted.sort_by(f64::total_cmp);
    let median = sorted[sorted.len() / 2];
    let off = intervals
        .iter()
        .position(|d| (d - median).abs() > 0.25 * median);
    if let Some(i) = off {
        let reason = format!(
            "variable frame rate: frames are {median:.4} s apart, but {:.4} s apart at {:.3} s; pass --variable-rate to resample by timestamp",
            intervals[i],
            times[i]
        );
        return Err(ImportError::video(path, reason));
    }
    Ok(())
}

/// FFmpeg's `fps` filter may round one frame more or less at the ends; fewer frames than that
/// means the file ended early.
fn check_count(path: &Path, mut frames: Vec<Frame>, steps: usize) -> Result<Vec<Frame>> {
    if frames.len() + 1 < steps || frames.is_empty() {
        let reason = format!(
            "decoded {} frames where the timestamps promise {steps}: the file is truncated or damaged",
            frames.len()
        );
        return Err(ImportError::video(path, reason));
    }
    frames.truncate(steps);
    Ok(frames)
}

/// Numbered image files (`frame_0001.png`, `12.jpg`, ...) in number order.
fn image_files(dir: &Path) -> Result<Vec<PathBuf>> {
    let entries = std::fs::read_dir(dir).map_err(|e| ImportError::io(dir, e))?;
    let mut files = Vec::new();
    for entry in entries {
        let path = entry.map_err(|e| ImportError::io(dir, e))?.path();
        let image = path
            .extension()
            .and_then(|e| e.to_str())
            .is_some_and(|e| matches!(e.to_ascii_lowercase().as_str(), "png" | "jpg" | "jpeg"));
        if image {
            let number = frame_number(&path).ok_or_else(|| ImportError::Image {
                path: path.clone(),
                reason: "its name holds no frame number".into(),
            })?;
            files.push((number, path));
        }
    }
    files.sort();
    if let Some(pair) = files.windows(2).find(|w| w[0].0 == w[1].0) {
        let reason = format!("{} has the same frame number", pair[0].1.display());
        return Err(ImportError::Image {
            path: pair[1].1.clone(),
            reason,
        });
    }
    Ok(files.into_iter().map(|(_, p)| p).collect())
}

/// The last run of digits in a file's stem.
fn frame_number(path: &Path) -> Option<u64> {
    let stem = path.file_stem()?.to_str()?;
    let end = stem.rfind(|c: char| c.is_ascii_digit())? + 1;
    let start = stem[..end]
        .rfind(|c: char| !c.is_ascii_digit())
        .map_or(0, |i| i + 1);
    stem[start..end].parse().ok()
}

fn import_image_folder(opts: &VideoImport, cut: &Cut) -> Result<(Vec<Frame>, EpisodeSource)> {
    let dir = &cut.source;
    let fps = opts.image_fps.ok_or_else(|| {
        ImportError::field(
            dir,
            "--image-fps",
            "a folder of images carries no frame rate: pass --image-fps",
        )
    })?;
    let files = image_files(dir)?;
    if files.is_empty() {
        return Err(ImportError::Image {
            path: dir.clone(),
            reason: "the folder holds no .png or .jpg files".into(),
        });
    }
    let first = (cut.start_s * fps).round() as usize;
    let last = cut.end_s.map_or(files.len(), |e| {
        ((e * fps).round() as usize).min(files.len())
    });
    if first >= last {
        let reason = format!(
            "the cut starts at {:.3} s, after the last of {} frames at {fps} fps",
            cut.start_s,
            files.len()
        );
        return Err(ImportError::Image {
            path: dir.clone(),
            reason,
        });
    }
    let picked: Vec<&PathBuf> = step_frames(last - first, fps, opts.fps as f64)
        .into_iter()
        .map(|j| &files[first + j])
        .collect();
    let frames = read_images(&picked)?;
    let source = EpisodeSource {
        file: dir.display().to_string(),
        key: None,
        start_s: first as f64 / fps,
        end_s: last as f64 / fps,
        source_fps: fps,
    };
    Ok((frames, source))
}

/// Decodes and resizes image files on every core, in order.
fn read_images(files: &[&PathBuf]) -> Result<Vec<Frame>> {
    let threads = std::thread::available_parallelism().map_or(1, |n| n.get());
    let per = files.len().div_ceil(threads).max(1);
    std::thread::scope(|s| {
        let handles: Vec<_> = files
            .chunks(per)
            .map(|chunk| {
                s.spawn(move || {
                    chunk
                        .iter()
                        .map(|p| read_image(p))
                        .collect::<Result<Vec<_>>>()
                })
            })
            .collect();
        let mut frames = Vec::with_capacity(files.len());
        for handle in handles {
            frames.extend(handle.join().expect("an image decoder thread panicked")?);
        }
        Ok(frames)
    })
}

/// One image file, centre-cropped and resized to the dataset size.
pub(crate) fn read_image(path: &Path) -> Result<Frame> {
    let image = image::open(path).map_err(|e| ImportError::Image {
        path: path.into(),
        reason: e.to_string(),
    })?;
    Ok(square_frame(image.to_rgb8(), IMAGE_SIZE))
}

fn episode(task: &str, variant: &str, frames: Vec<Frame>) -> Episode {
    let steps = frames
        .into_iter()
        .map(|image| Step {
            observation: Observation {
                image,
                grasp_state: GRIPPER_OPEN,
            },
            action: None,
            true_action: None,
        })
        .collect();
    Episode {
        task: task.into(),
        variant: variant.into(),
        steps,
        success: None,
    }
}

fn dataset_info(
    opts: &VideoImport,
    episodes: &[Episode],
    sources: Vec<EpisodeSource>,
) -> DatasetInfo {
    let mut variants: Vec<String> = Vec::new();
    for ep in episodes {
        if !variants.contains(&ep.variant) {
            variants.push(ep.variant.clone());
        }
    }
    DatasetInfo {
        fps: opts.fps,
        action_space: opts.action_space,
        embodiment: Embodiment::Human,
        kind: EpisodeKind::Demo,
        task: opts.task.clone(),
        variants,
        camera: CameraInfo {
            name: opts.camera.clone(),
            fov_deg: opts.fov_deg,
            width: IMAGE_SIZE,
            height: IMAGE_SIZE,
        },
        style_gap: None,
        after_subtask: None,
        provenance: Some(Provenance {
            importer: "handoff import video".into(),
            episodes: sources,
        }),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn clock_strings_and_seconds_parse() {
        assert_eq!(parse_clock("1:02.5"), Some(62.5));
        assert_eq!(parse_clock("1:00:01"), Some(3601.0));
        assert_eq!(parse_clock("7.25"), Some(7.25));
        assert_eq!(parse_clock("1:xx"), None);
    }

    #[test]
    fn frame_numbers_come_from_the_last_digits_of_the_stem() {
        assert_eq!(frame_number(Path::new("cam2_frame_0012.png")), Some(12));
        assert_eq!(frame_number(Path::new("7.jpg")), Some(7));
        assert_eq!(frame_number(Path::new("cover.png")), None);
    }

    #[test]
    fn expected_steps_count_step_starts_inside_the_range() {
        assert_eq!(expected_steps(0.0, 2.0, 5), 10);
        assert_eq!(expected_steps(0.0, 2.01, 5), 11);
        assert_eq!(expected_steps(1.0, 1.1, 5), 1);
    }

    #[test]
    fn a_gap_longer_than_a_step_is_an_error_naming_the_time() {
        let times = [0.0, 0.033, 0.066, 0.5, 0.533];
        let err = check_gaps(Path::new("v.mp4"), &times, 5)
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("v.mp4") && err.contains("0.066 s and 0.500 s"),
            "{err}"
        );
        check_gaps(Path::new("v.mp4"), &times[..3], 5).unwrap();
    }

    #[test]
    fn a_variable_rate_is_an_error_unless_asked_for() {
        let times = [0.0, 0.0333, 0.0667, 0.1, 0.1667, 0.2];
        let err = check_constant_rate(Path::new("v.mp4"), &times)
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("variable frame rate") && err.contains("at 0.100 s"),
            "{err}"
        );
        check_constant_rate(Path::new("v.mp4"), &[0.0, 0.0333, 0.0667, 0.1001]).unwrap();
    }

    #[test]
    fn cut_lists_resolve_sources_and_refuse_backwards_ranges() {
        let dir = tempfile::tempdir().unwrap();
        let list = dir.path().join("cuts.toml");
        std::fs::write(
            &list,
            "[[episode]]\nsource = \"a.mp4\"\nstart = \"0:01.5\"\nend = 3\nvariant = \"kitchen\"\n",
        )
        .unwrap();
        let cuts = read_cuts(&list).unwrap();
        assert_eq!(
            cuts,
            vec![Cut {
                source: dir.path().join("a.mp4"),
                start_s: 1.5,
                end_s: Some(3.0),
                variant: Some("kitchen".into())
            }]
        );
        std::fs::write(
            &list,
            "[[episode]]\nsource = \"a.mp4\"\nstart = 4\nend = 3\n",
        )
        .unwrap();
        let err = read_cuts(&list).unwrap_err().to_string();
        assert!(
            err.contains("episode[0].end") && err.contains("cuts.toml"),
            "{err}"
        );
        std::fs::write(&list, "[[episode]]\nsorce = \"a.mp4\"\n").unwrap();
        assert!(read_cuts(&list)
            .unwrap_err()
            .to_string()
            .contains("unknown field"));
    }
}
