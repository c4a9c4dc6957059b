//! Video decoding and encoding through FFmpeg's own programs (`ffprobe`, `ffmpeg`).
//!
//! FFmpeg decodes every codec phones, action cameras and LeRobot write (H.264, HEVC, AV1 via
//! dav1d), resamples by presentation timestamp, crops and scales with an area filter, all in
//! its own threads; handoff reads raw RGB frames from its standard output. Running the
//! programs keeps FFmpeg out of handoff's build: only `handoff import video`, `import lerobot`
//! of video datasets and `export lerobot` need it installed.
use crate::error::{ImportError, Result};
use handoff_core::Frame;
use std::io::{Read, Write};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};

/// What `ffprobe` reports of a file's first video stream.
#[derive(Clone, Debug, PartialEq)]
pub struct VideoProbe {
    /// Width in pixels (after the container's rotation, as FFmpeg decodes it).
    pub width: u32,
    /// Height in pixels.
    pub height: u32,
    /// Codec name (`h264`, `hevc`, `av1`, ...).
    pub codec: String,
    /// The stream's nominal frame rate (`r_frame_rate`), frames per second.
    pub nominal_fps: f64,
    /// Presentation time of every frame, in seconds, sorted.
    pub frame_times_s: Vec<f64>,
}

impl VideoProbe {
    /// Time from the first frame to the end of the last (one nominal frame after its start).
    pub fn duration_s(&self) -> f64 {
        match (self.frame_times_s.first(), self.frame_times_s.last()) {
            (Some(first), Some(last)) => last - first + 1.0 / self.nominal_fps,
            _ => 0.0,
        }
    }

    /// Mean frame rate over the stream.
    pub fn average_fps(&self) -> f64 {
        let n = self.frame_times_s.len();
        if n < 2 {
            return self.nominal_fps;
        }
        (n - 1) as f64 / (self.frame_times_s[n - 1] - self.frame_times_s[0])
    }
}

/// Reads the stream header and every packet's timestamp (demuxing only, no decoding).
pub fn probe(path: &Path) -> Result<VideoProbe> {
    let json = ffprobe(
        path,
        "stream=width,height,codec_name,r_frame_rate:packet=pts_time,dts_time",
    )?;
    parse_probe(path, &json)
}

/// ffprobe's JSON answer about the first video stream: the `entries` asked for.
fn ffprobe(path: &Path, entries: &str) -> Result<Vec<u8>> {
    if !path.is_file() {
        return Err(ImportError::video(path, "no such file"));
    }
    let output = run_to_end(
        Command::new("ffprobe")
            .args([
                "-v",
                "error",
                "-select_streams",
                "v:0",
                "-show_entries",
                entries,
            ])
            .args(["-of", "json"])
            .arg(path),
        "ffprobe",
        "read video headers",
    )?;
    if !output.status.success() {
        return Err(ImportError::video(path, last_lines(&output.stderr)));
    }
    Ok(output.stdout)
}

/// What the container's header says, read without touching the packets.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Header {
    /// The stream's nominal frame rate.
    pub nominal_fps: f64,
    /// The container's duration in seconds (0 when it does not say).
    pub duration_s: f64,
}

/// Reads the first video stream's nominal rate and the duration from the header (instant,
/// whatever the file's length), for decoding to start while [`probe`] reads every packet.
pub fn probe_header(path: &Path) -> Result<Header> {
    let json = ffprobe(path, "stream=r_frame_rate:format=duration")?;
    let value: serde_json::Value = serde_json::from_slice(&json)
        .map_err(|e| ImportError::video(path, format!("ffprobe printed invalid JSON: {e}")))?;
    let nominal_fps = value["streams"][0]["r_frame_rate"]
        .as_str()
        .and_then(parse_rate)
        .ok_or_else(|| ImportError::video(path, "it has no video stream with a frame rate"))?;
    let duration_s = value["format"]["duration"]
        .as_str()
        .and_then(|d| d.parse::<f64>().ok())
        .unwrap_or(0.0);
    Ok(Header {
        nominal_fps,
        duration_s,
    })
}

fn parse_probe(path: &Path, json: &[u8]) -> Result<VideoProbe> {
    let value: serde_json::Value = serde_json::from_slice(json)
        .map_err(|e| ImportError::video(path, format!("ffprobe printed invalid JSON: {e}")))?;
    let stream = value["streams"]
        .get(0)
        .ok_or_else(|| ImportError::video(path, "it has no video stream"))?;
    let dim = |key: &str| {
        stream[key]
            .as_u64()
            .filter(|v| *v > 0)
            .map(|v| v as u32)
            .ok_or_else(|| ImportError::video(path, format!("the video stream has no {key}")))
    };
    let nominal_fps = parse_rate(stream["r_frame_rate"].as_str().unwrap_or(""))
        .ok_or_else(|| ImportError::video(path, "the video stream has no frame rate"))?;
    let mut frame_times_s: Vec<f64> = value["packets"]
        .as_array()
        .map(|packets| packets.iter().filter_map(packet_time).collect())
        .unwrap_or_default();
    frame_times_s.sort_by(f64::total_cmp);
    Ok(VideoProbe {
        width: dim("width")?,
        height: dim("height")?,
        codec: stream["codec_name"]
            .as_str()
            .unwrap_or("unknown")
            .to_string(),
        nominal_fps,
        frame_times_s,
    })
}

fn packet_time(packet: &serde_json::Value) -> Option<f64> {
    let time = |key: &str| packet[key].as_str().and_then(|s| s.parse::<f64>().ok());
    time("pts_time").or_else(|| time("dts_time"))
}

/// Parses FFmpeg's `num/den` rates; `None` for `0/0` and garbage.
fn parse_rate(text: &str) -> Option<f64> {
    let (num, den) = text.split_once('/').unwrap_or((text, "1"));
    let rate = num.trim().parse::<f64>().ok()? / den.trim().parse::<f64>().ok()?;
    (rate.is_finite() && rate > 0.0).then_some(rate)
}

/// One stretch of a video to decode at a fixed output rate.
#[derive(Clone, Debug)]
pub struct Decode<'a> {
    /// The video file.
    pub path: &'a Path,
    /// Where to start, in seconds of the file's own clock.
    pub start_s: f64,
    /// How long to decode; `None` to the end.
    pub duration_s: Option<f64>,
    /// Output frame rate: output frame `k` is the source frame nearest to `start_s + k / fps`.
    pub fps: f64,
    /// The source's frame rate (its nominal one where it varies).
    pub source_fps: f64,
    /// Side of the square output frames: the centre square of the source is scaled to it.
    pub size: u32,
}

/// Decodes `request` into square RGB frames, calling `on_frame(frames so far)` as they arrive.
/// Decoding stops at the first corrupt packet (`-xerror`): a truncated or damaged file is an
/// error naming the file, not a shorter episode.
pub fn decode(request: &Decode, on_frame: &mut dyn FnMut(usize)) -> Result<Vec<Frame>> {
    let mut command = Command::new("ffmpeg");
    command.args(["-nostdin", "-hide_banner", "-v", "error", "-xerror"]);
    if request.start_s > 0.0 {
        command.arg("-ss").arg(format!("{:.6}", request.start_s));
    }
    command.arg("-i").arg(request.path);
    if let Some(duration) = request.duration_s {
        // The `fps` filter emits round(duration × fps) frames; half a step more lets the step
        // whose time lies in the last half step through (the caller keeps the count it expects).
        let duration = duration + 0.5 / request.fps;
        command.arg("-t").arg(format!("{duration:.6}"));
    }
    let filter = format!(
        "setpts=PTS+{:.6}/TB,fps={:.6}:round=near,crop=w='min(iw,ih)':h='min(iw,ih)',scale={s}:{s}:flags=area,format=rgb24",
        nearest_shift_s(request.fps, request.source_fps),
        request.fps,
        s = request.size
    );
    command
        .args(["-map", "0:v:0", "-an", "-sn", "-dn", "-vf", &filter])
        .args(["-f", "rawvideo", "pipe:1"]);
    let mut child = spawn(&mut command, "ffmpeg", "decode video", false)?;
    let stderr = drain_stderr(&mut child);
    let frames = read_frames(&mut child, request.size, on_frame);
    let (status, stderr) = finish(child, stderr, "ffmpeg")?;
    let frames = frames.map_err(|e| ImportError::io(request.path, e))?;
    if !status.success() {
        let reason = format!(
            "decoding failed after {} output frames (truncated or corrupt?): {}",
            frames.len(),
            last_lines(&stderr)
        );
        return Err(ImportError::video(request.path, reason));
    }
    Ok(frames)
}

/// FFmpeg's `fps` filter fills output slot `k` with the *last* input frame whose time rounds to
/// `k / fps`, i.e. the last one before `(k + ½) / fps`. Delaying every input frame by
/// `½ / fps − ½ / source_fps` makes that the last one before `k / fps + ½ / source_fps`: the
/// source frame nearest to `k / fps`, as [`crate::resample::step_frames`] picks it.
fn nearest_shift_s(fps: f64, source_fps: f64) -> f64 {
    (0.5 / fps - 0.5 / source_fps).max(0.0)
}

fn read_frames(
    child: &mut Child,
    size: u32,
    on_frame: &mut dyn FnMut(usize),
) -> std::io::Result<Vec<Frame>> {
    let Some(stdout) = child.stdout.as_mut() else {
        return Ok(Vec::new());
    };
    let bytes = (size * size * 3) as usize;
    let mut frames = Vec::new();
    loop {
        let mut pixels = vec![0u8; bytes];
        match read_full(stdout, &mut pixels)? {
            0 => return Ok(frames),
            n if n < bytes => {
                return Err(std::io::Error::new(
                    std::io::ErrorKind::UnexpectedEof,
                    "ffmpeg stopped in the middle of a frame",
                ))
            }
            _ => {
                let frame = Frame::new(size, size, pixels).map_err(std::io::Error::other)?;
                frames.push(frame);
                on_frame(frames.len());
            }
        }
    }
}

/// Reads until `buf` is full or the stream ends; returns how many bytes were read.
fn read_full(reader: &mut impl Read, buf: &mut [u8]) -> std::io::Result<usize> {
    let mut filled = 0;
    while filled < buf.len() {
        match reader.read(&mut buf[filled..]) {
            Ok(0) => break,
            Ok(n) => filled += n,
            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
            Err(e) => return Err(e),
        }
    }
    Ok(filled)
}

/// A video codec for written files.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Codec {
    /// AV1 through SVT-AV1, LeRobot's default (`libsvtav1`, yuv420p, GOP 2, CRF 30).
    Av1,
    /// H.264 through x264 (`libx264`, yuv420p, GOP 2, CRF 18): faster, and decodable everywhere.
    H264,
}

impl Codec {
    /// The codec name LeRobot records in `info.json` (`video.codec`).
    pub fn name(self) -> &'static str {
        match self {
            Codec::Av1 => "av1",
            Codec::H264 => "h264",
        }
    }

    fn ffmpeg_args(self) -> &'static [&'static str] {
        match self {
            Codec::Av1 => &["-c:v", "libsvtav1", "-crf", "30", "-preset", "10"],
            Codec::H264 => &["-c:v", "libx264", "-crf", "18", "-preset", "fast"],
        }
    }
}

/// Encodes equally sized frames at `fps` into `path` (mp4), every second frame a key frame
/// as LeRobot writes its videos, so random access decodes at most one extra frame.
pub fn encode(path: &Path, frames: &[&Frame], fps: u32, codec: Codec) -> Result<()> {
    let Some(first) = frames.first() else {
        return Err(ImportError::video(path, "no frames to encode"));
    };
    let size = format!("{}x{}", first.width(), first.height());
    let mut command = Command::new("ffmpeg");
    command
        .args(["-nostdin", "-hide_banner", "-v", "error", "-y"])
        .args(["-f", "rawvideo", "-pix_fmt", "rgb24", "-s", &size])
        .args(["-r", &fps.to_string(), "-i", "pipe:0"])
        .args(codec.ffmpeg_args())
        .args(["-g", "2", "-pix_fmt", "yuv420p", "-f", "mp4"])
        .arg(path);
    let mut child = spawn(&mut command, "ffmpeg", "encode video", true)?;
    let stderr = drain_stderr(&mut child);
    let written = write_frames(&mut child, frames);
    let (status, stderr) = finish(child, stderr, "ffmpeg")?;
    if !status.success() {
        return Err(ImportError::video(path, last_lines(&stderr)));
    }
    written.map_err(|e| ImportError::io(path, e))
}

fn write_frames(child: &mut Child, frames: &[&Frame]) -> std::io::Result<()> {
    let Some(mut stdin) = child.stdin.take() else {
        return Ok(());
    };
    for frame in frames {
        stdin.write_all(frame.pixels())?;
    }
    Ok(())
}

fn spawn(
    command: &mut Command,
    program: &'static str,
    purpose: &'static str,
    stdin: bool,
) -> Result<Child> {
    command
        .stdin(if stdin { Stdio::piped() } else { Stdio::null() })
        .stdout(if stdin { Stdio::null() } else { Stdio::piped() })
        .stderr(Stdio::piped());
    command.spawn().map_err(|e| ImportError::MissingProgram {
        program,
        purpose,
        reason: e.to_string(),
    })
}

/// Reads the child's standard error on a thread of its own, so a chatty child never blocks
/// on a full pipe while handoff reads or writes its other end.
fn drain_stderr(child: &mut Child) -> std::thread::JoinHandle<Vec<u8>> {
    let pipe = child.stderr.take();
    std::thread::spawn(move || {
        let mut bytes = Vec::new();
        if let Some(mut pipe) = pipe {
            // What could be read is all there is to show; a read error only shortens it.
            let _ = pipe.read_to_end(&mut bytes);
        }
        bytes
    })
}

/// Waits for `child`, returning its status and everything it wrote to standard error.
fn finish(
    mut child: Child,
    stderr: std::thread::JoinHandle<Vec<u8>>,
    program: &'static str,
) -> Result<(std::process::ExitStatus, Vec<u8>)> {
    let stderr = stderr.join().unwrap_or_default();
    let status = child
        .wait()
        .map_err(|e| ImportError::io(PathBuf::from(program), e))?;
    Ok((status, stderr))
}

fn run_to_end(
    command: &mut Command,
    program: &'static str,
    purpose: &'static str,
) -> Result<std::process::Output> {
    command.stdin(Stdio::null());
    command.output().map_err(|e| ImportError::MissingProgram {
        program,
        purpose,
        reason: e.to_string(),
    })
}

/// The last few lines of a program's error output, for messages.
fn last_lines(stderr: &[u8]) -> String {
    let text = String::from_utf8_lossy(stderr);
    let lines: Vec<&str> = text.lines().filter(|l| !l.trim().is_empty()).collect();
    match lines.len() {
        0 => "ffmpeg failed without a message".into(),
        n => lines[n.saturating_sub(3)..].join("; "),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rates_parse_like_ffmpeg_prints_them() {
        assert_eq!(parse_rate("30/1"), Some(30.0));
        assert!((parse_rate("30000/1001").unwrap() - 29.97).abs() < 1e-3);
        assert_eq!(parse_rate("0/0"), None);
        assert_eq!(parse_rate("abc"), None);
    }

    #[test]
    fn probe_json_gives_sorted_frame_times_and_duration() {
        let json = br#"{"packets":[{"pts_time":"0.066667"},{"pts_time":"0.000000"},{"dts_time":"0.033333"}],
            "streams":[{"codec_name":"h264","width":1920,"height":1080,"r_frame_rate":"30/1"}]}"#;
        let p = parse_probe(Path::new("x.mp4"), json).unwrap();
        assert_eq!((p.width, p.height, p.codec.as_str()), (1920, 1080, "h264"));
        assert_eq!(p.frame_times_s, vec![0.0, 0.033333, 0.066667]);
        assert!((p.duration_s() - 0.1).abs() < 1e-5);
        assert!((p.average_fps() - 30.0).abs() < 1e-3);
    }

    #[test]
    fn a_file_without_a_video_stream_is_an_error_naming_it() {
        let err = parse_probe(Path::new("a.m4a"), br#"{"streams":[],"packets":[]}"#).unwrap_err();
        assert!(err.to_string().contains("a.m4a") && err.to_string().contains("no video stream"));
    }
}
