//! `import_video` on mp4 files encoded by FFmpeg's libx264 and on image folders.
mod common;

use common::*;
use handoff_core::{ActionSpace, Dataset, WriteMode};
use handoff_import::video::{import_video, VideoImport};
use std::path::{Path, PathBuf};

fn opts(sources: Vec<PathBuf>) -> VideoImport {
    VideoImport {
        sources,
        cuts: None,
        fps: 5,
        image_fps: None,
        task: "cube_grasping".into(),
        variant: "kitchen".into(),
        camera: "gopro_forearm".into(),
        fov_deg: 90.0,
        action_space: ActionSpace::Position,
        variable_rate: false,
    }
}

fn import(o: &VideoImport) -> handoff_import::Result<Dataset> {
    import_video(o, &mut |_| {})
}

/// Step `k` of an episode starting at source frame `first` must show source frame
/// `first + 6k` (30 fps → 5 Hz): grey levels 4 apart tell neighbours apart.
fn assert_steps_show(ds: &Dataset, episode: usize, first: usize) {
    for (k, step) in ds.episodes[episode].steps.iter().enumerate() {
        let want = grey(first + 6 * k) as f64;
        let got = mean(&step.observation.image, 1);
        assert!(
            (got - want).abs() < 1.5,
            "episode {episode} step {k}: grey {got}, want {want}"
        );
        let red_left = step.observation.image.get(0, 50)[0] as f64
            - step.observation.image.get(0, 50)[1] as f64;
        assert!(red_left.abs() < 3.0, "the side bands were not cropped away");
    }
}

#[test]
fn a_video_becomes_one_episode_at_five_hz_showing_the_nearest_frames() {
    let dir = tempfile::tempdir().unwrap();
    let video = dir.path().join("clip.mp4");
    encode_grey_ramp(&video, 60, 160, 120, 30, &[]);
    let ds = import(&opts(vec![video.clone()])).unwrap();
    assert_eq!(ds.episodes.len(), 1);
    assert_eq!(ds.episodes[0].len(), 10, "2 s at 5 Hz");
    assert_steps_show(&ds, 0, 0);
    let img = &ds.episodes[0].steps[0].observation.image;
    assert_eq!((img.width(), img.height()), (100, 100));
    let src = &ds.info.provenance.as_ref().unwrap().episodes[0];
    assert!(
        src.file.ends_with("clip.mp4") && (src.source_fps - 30.0).abs() < 1e-3,
        "{src:?}"
    );
    assert!((src.end_s - 2.0).abs() < 1e-6, "{src:?}");
    assert_eq!(
        (
            ds.info.camera.name.as_str(),
            ds.episodes[0].variant.as_str()
        ),
        ("gopro_forearm", "kitchen")
    );
    // An ordinary dataset: it writes and reads back with its provenance.
    let out = dir.path().join("human");
    ds.write(&out, WriteMode::CreateNew).unwrap();
    let back = Dataset::read(&out).unwrap();
    assert_eq!(back.info, ds.info);
    assert_eq!(back.episodes[0].len(), 10);
}

#[test]
fn a_cut_list_cuts_episodes_out_of_one_recording() {
    let dir = tempfile::tempdir().unwrap();
    encode_grey_ramp(&dir.path().join("long.mp4"), 60, 120, 120, 30, &[]);
    let cuts = dir.path().join("cuts.toml");
    let list = "[[episode]]\nsource = \"long.mp4\"\nstart = 0.5\nend = \"0:01.5\"\n\n[[episode]]\nsource = \"long.mp4\"\nstart = 1.2\nvariant = \"desk\"\n";
    std::fs::write(&cuts, list).unwrap();
    let mut o = opts(Vec::new());
    o.cuts = Some(cuts);
    let ds = import(&o).unwrap();
    assert_eq!(
        ds.episodes.iter().map(|e| e.len()).collect::<Vec<_>>(),
        vec![5, 4]
    );
    assert_steps_show(&ds, 0, 15);
    assert_steps_show(&ds, 1, 36);
    assert_eq!(ds.episodes[1].variant, "desk");
    assert_eq!(
        ds.info.variants,
        vec!["kitchen".to_string(), "desk".to_string()]
    );
}

#[test]
fn an_image_folder_is_read_in_frame_number_order() {
    let dir = tempfile::tempdir().unwrap();
    let folder = dir.path().join("frames");
    std::fs::create_dir(&folder).unwrap();
    for n in 1..=12u32 {
        let img = image::RgbImage::from_pixel(64, 48, image::Rgb([20 * n as u8, 0, 0]));
        img.save(folder.join(format!("frame_{n}.png"))).unwrap();
    }
    let mut o = opts(vec![folder.clone()]);
    assert!(import(&o).unwrap_err().to_string().contains("--image-fps"));
    o.image_fps = Some(10.0);
    let ds = import(&o).unwrap();
    let reds: Vec<u8> = ds.episodes[0]
        .steps
        .iter()
        .map(|s| s.observation.image.get(50, 50)[0])
        .collect();
    assert_eq!(
        reds,
        vec![20, 60, 100, 140, 180, 220],
        "frames 1, 3, 5, ... (10 fps → 5 Hz)"
    );
}

fn refused(o: &VideoImport, path: &Path, expected: &str) {
    let err = import(o).unwrap_err().to_string();
    assert!(
        err.contains(&path.display().to_string()),
        "the error names the file: {err}"
    );
    assert!(err.contains(expected), "expected `{expected}` in: {err}");
}

#[test]
fn truncated_empty_and_fake_videos_are_errors_naming_the_file() {
    let dir = tempfile::tempdir().unwrap();
    let good = dir.path().join("good.mp4");
    encode_grey_ramp(&good, 90, 120, 120, 30, &["-movflags", "+faststart"]);
    let bytes = std::fs::read(&good).unwrap();
    let cut = dir.path().join("cut.mp4");
    std::fs::write(&cut, &bytes[..bytes.len() * 6 / 10]).unwrap();
    refused(&opts(vec![cut.clone()]), &cut, "truncated");
    let empty = dir.path().join("empty.mp4");
    std::fs::write(&empty, b"").unwrap();
    refused(&opts(vec![empty.clone()]), &empty, "video");
    let text = dir.path().join("notes.mov");
    std::fs::write(&text, b"not a video at all").unwrap();
    refused(&opts(vec![text.clone()]), &text, "video");
    let missing = dir.path().join("missing.mp4");
    refused(&opts(vec![missing.clone()]), &missing, "no such file");
}

#[test]
fn a_variable_frame_rate_is_refused_unless_asked_for_and_gaps_always() {
    let dir = tempfile::tempdir().unwrap();
    // Frames 0–29 at 30 fps, then frames 1/15 s apart (a phone slowing down in low light).
    let vfr = dir.path().join("vfr.mkv");
    let slow = [
        "-vf",
        "setpts='if(lt(N,30),N/30,1+(N-30)/15)/TB'",
        "-fps_mode",
        "passthrough",
    ];
    encode_grey_ramp(&vfr, 60, 120, 120, 30, &slow);
    refused(&opts(vec![vfr.clone()]), &vfr, "variable frame rate");
    let mut o = opts(vec![vfr.clone()]);
    o.variable_rate = true;
    let ds = import(&o).unwrap();
    assert_eq!(ds.episodes[0].len(), 15, "3 s of recording at 5 Hz");
    // A one-second hole in the recording.
    let gap = dir.path().join("gap.mkv");
    let hole = [
        "-vf",
        "setpts='if(lt(N,30),N/30,2+(N-30)/30)/TB'",
        "-fps_mode",
        "passthrough",
    ];
    encode_grey_ramp(&gap, 60, 120, 120, 30, &hole);
    let mut o = opts(vec![gap.clone()]);
    o.variable_rate = true;
    refused(&o, &gap, "no frame between 0.967 s and 2.000 s");
}

#[test]
fn a_cut_outside_the_recording_names_the_times() {
    let dir = tempfile::tempdir().unwrap();
    encode_grey_ramp(&dir.path().join("a.mp4"), 30, 120, 120, 30, &[]);
    let cuts = dir.path().join("cuts.toml");
    std::fs::write(
        &cuts,
        "[[episode]]\nsource = \"a.mp4\"\nstart = 0.5\nend = 4\n",
    )
    .unwrap();
    let mut o = opts(Vec::new());
    o.cuts = Some(cuts);
    refused(
        &o,
        &dir.path().join("a.mp4"),
        "0.500–4.000 s lies outside the video, which is 1.000 s long",
    );
}
