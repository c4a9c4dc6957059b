//! The real-data path through the shipped binary, at toy size: a forearm video encoded by
//! FFmpeg and a LeRobot v3.0 dataset written by LeRobot itself are imported, then the inverse
//! model trains on the imported robot play, labels the imported human video, and BC trains on
//! the imported robot demos plus the labeled video. Also the CLI's bad-input answers.
mod common;

use common::{ok, refused, repo, s};
use std::io::Write;
use std::path::Path;
use std::process::{Command, Stdio};

/// `handoff check-idm` of the inverse model `idm` on `data`, its report written to `report`.
fn check_idm_args<'a>(idm: &'a Path, data: &'a Path, report: &'a Path) -> [&'a str; 7] {
    let (idm, data, report) = (s(idm), s(data), s(report));
    [
        "check-idm",
        "--idm",
        idm,
        "--data",
        data,
        "--report",
        report,
    ]
}

/// A 4 s, 30 fps forearm clip of a texture sliding left (libx264).
fn forearm_clip(path: &Path) {
    let (w, h, frames) = (160u32, 120u32, 120usize);
    let mut raw = Vec::new();
    for n in 0..frames {
        for y in 0..h {
            for x in 0..w {
                let u = (x as usize + 2 * n) as u32;
                raw.extend_from_slice(&[
                    ((u * 7) % 256) as u8,
                    ((y * 5) % 256) as u8,
                    (((u / 8 + y / 8) % 2) * 200) as u8,
                ]);
            }
        }
    }
    let mut child = Command::new("ffmpeg")
        .args([
            "-v",
            "error",
            "-y",
            "-f",
            "rawvideo",
            "-pix_fmt",
            "rgb24",
            "-s",
            &format!("{w}x{h}"),
            "-r",
            "30",
            "-i",
            "pipe:0",
        ])
        .args([
            "-c:v",
            "libx264",
            "-pix_fmt",
            "yuv420p",
            "-preset",
            "ultrafast",
        ])
        .arg(path)
        .stdin(Stdio::piped())
        .spawn()
        .expect("ffmpeg is installed (README set-up)");
    child.stdin.take().unwrap().write_all(&raw).unwrap();
    assert!(child.wait().unwrap().success());
}

const MAPPING: &str = r#"
camera = "observation.images.wrist"
task = "cube_grasping"
kind = "KIND"
fps = 5
[action]
form = "delta"
position = [0, 1, 2]
max_step_m = 0.1
[gripper]
index = 6
range = [0.0, 1.0]
close_below = 0.5
"#;

/// Imports the forearm clip as `human` and the LeRobot fixture as `play` and `demo`.
fn import_all(dir: &Path) {
    let d = |name: &str| dir.join(name);
    forearm_clip(&d("clip.mp4"));
    let out = ok(&[
        "import",
        "video",
        s(&d("clip.mp4")),
        "--task",
        "cube_grasping",
        "--out",
        s(&d("human")),
    ]);
    assert!(out.contains("1 episodes, 20 steps at 5 Hz"), "{out}");
    let lerobot = repo("handoff_import/tests/fixtures/lerobot_v3_video");
    for kind in ["play", "demo"] {
        std::fs::write(d(&format!("{kind}.toml")), MAPPING.replace("KIND", kind)).unwrap();
        ok(&[
            "import",
            "lerobot",
            s(&lerobot),
            "--mapping",
            s(&d(&format!("{kind}.toml"))),
            "--out",
            s(&d(kind)),
        ]);
    }
}

#[test]
fn imported_video_and_lerobot_data_train_label_and_train_bc() {
    let dir = tempfile::tempdir().unwrap();
    let d = |name: &str| dir.path().join(name);
    import_all(dir.path());
    let idm_config = repo("handoff_experiment/tests/toy_idm.toml");
    let bc_config = repo("handoff_experiment/tests/toy_bc.toml");
    ok(&[
        "train-idm",
        "--config",
        s(&idm_config),
        "--data",
        s(&d("play")),
        "--out",
        s(&d("idm")),
    ]);
    ok(&[
        "label",
        "--idm",
        s(&d("idm")),
        "--human",
        s(&d("human")),
        "--out",
        s(&d("labeled")),
    ]);
    let labeled = handoff_core::Dataset::read(&d("labeled")).unwrap();
    assert!(labeled.has_actions() && labeled.info.provenance.is_some());
    assert_eq!(labeled.num_frames(), 20);
    ok(&[
        "train-bc",
        "--config",
        s(&bc_config),
        "--data",
        &format!("{},{}", s(&d("demo")), s(&d("labeled"))),
        "--out",
        s(&d("bc")),
    ]);
    assert!(d("bc/model.safetensors").exists());
}

#[test]
fn a_recordings_experiment_trains_labels_and_judges_offline_then_caches() {
    let dir = tempfile::tempdir().unwrap();
    let d = |name: &str| dir.path().join(name);
    import_all(dir.path());
    let spec = format!(
        "name = \"real\"\nseed = 1\nmethods = [\"robot\", \"robot_play\", \"cyclegan\", \"ours\", \"no_mask\", \"no_grasp_state\"]\n[idm]\nconfig = \"{}\"\n[bc]\nconfig = \"{}\"\n[cyclegan]\nconfig = \"{}\"\n[[recordings]]\ntask = \"cube_grasping\"\nrobot_demos = \"demo\"\nhuman_demos = \"human\"\nplay = \"play\"\nheld_out_fraction = 0.34\n",
        s(&repo("handoff_experiment/tests/toy_idm.toml")),
        s(&repo("handoff_experiment/tests/toy_bc.toml")),
        s(&repo("handoff_experiment/tests/toy_cyclegan.toml"))
    );
    std::fs::write(d("real.toml"), &spec).unwrap();
    let out = ok(&["experiment", s(&d("real.toml")), "--out", s(&d("exp"))]);
    assert!(
        out.contains("2 robot demo episodes trained on, 1 held out"),
        "{out}"
    );
    for label in [
        "| robot |",
        "| robot + play |",
        "| robot + human w/ CycleGAN |",
        "(ours) |",
        "no mask |",
        "no grasp state |",
    ] {
        assert!(out.contains(label), "{label} in {out}");
    }
    assert!(
        out.contains("| masked | 20 |") && out.contains("| unmasked | 20 |"),
        "{out}"
    );
    assert!(
        out.contains("| cyclegan-translated (unmasked) | 20 |"),
        "{out}"
    );
    assert!(d("exp/translated/cube_grasping/translations.png").is_file());
    assert!(
        out.contains("The inverse models on the held-out robot demos"),
        "{out}"
    );
    assert!(d("exp/checked/cube_grasping/masked/label_report.json").is_file());
    // The same check by hand, on any dataset that recorded its actions.
    let idm = d("exp/idm/cube_grasping/masked");
    let checked = ok(&["check-idm", "--idm", s(&idm), "--data", s(&d("demo"))]);
    assert!(
        checked.contains("the actions the dataset recorded") && checked.contains("slope"),
        "{checked}"
    );
    let on_play = ok(&["check-idm", "--idm", s(&idm), "--data", s(&d("play"))]);
    assert!(on_play.contains("trained on"), "{on_play}");
    // A copy of that play is known by its frames.
    let copy = d("play_copy");
    let copied = Command::new("cp")
        .arg("-r")
        .arg(d("play"))
        .arg(&copy)
        .status();
    assert!(copied.unwrap().success());
    let on_copy = ok(&["check-idm", "--idm", s(&idm), "--data", s(&copy)]);
    assert!(on_copy.contains("trained on"), "{on_copy}");
    refused(
        &check_idm_args(&idm, &d("demo"), &d("demo/report")),
        "choose another --report",
    );
    ok(&check_idm_args(&idm, &d("demo"), &d("demo_check")));
    assert!(d("demo_check/label_report.json").is_file());
    refused(
        &["check-idm", "--idm", s(&idm), "--data", s(&d("human"))],
        "no recorded action",
    );
    let again = ok(&["experiment", s(&d("real.toml")), "--out", s(&d("exp"))]);
    assert!(again.contains("0 stages ran"), "{again}");
    std::fs::write(
        d("sim_only.toml"),
        spec.replace("\"robot\", ", "\"ours_true_labels\", "),
    )
    .unwrap();
    refused(
        &["experiment", s(&d("sim_only.toml")), "--out", s(&d("exp2"))],
        "ours_true_labels needs the simulator",
    );
}

#[test]
fn import_and_export_refuse_bad_input_and_leave_nothing_behind() {
    let dir = tempfile::tempdir().unwrap();
    let d = |name: &str| dir.path().join(name);
    refused(
        &[
            "import",
            "video",
            s(&d("missing.mp4")),
            "--task",
            "t",
            "--out",
            s(&d("out")),
        ],
        "missing.mp4: no such file",
    );
    std::fs::write(d("bad.mp4"), b"garbage").unwrap();
    refused(
        &[
            "import",
            "video",
            s(&d("bad.mp4")),
            "--task",
            "t",
            "--out",
            s(&d("out")),
        ],
        "bad.mp4",
    );
    std::fs::write(d("m.toml"), "camera = \"observation.images.nope\"\n[action]\nform = \"delta\"\nposition = [0, 1, 2]\nmax_step_m = 0.1\n[gripper]\nindex = 6\nrange = [0.0, 1.0]\nclose_below = 0.5\n").unwrap();
    let lerobot = repo("handoff_import/tests/fixtures/lerobot_v3_video");
    refused(
        &[
            "import",
            "lerobot",
            s(&lerobot),
            "--mapping",
            s(&d("m.toml")),
            "--out",
            s(&d("out")),
        ],
        "no feature `observation.images.nope`",
    );
    refused(
        &[
            "import",
            "robomimic",
            s(&d("missing.hdf5")),
            "--out",
            s(&d("out")),
        ],
        "missing.hdf5",
    );
    refused(
        &["export", "lerobot", s(&lerobot), "--out", s(&d("out"))],
        "convert it with `handoff import lerobot`",
    );
    assert!(!d("out").exists(), "nothing written");
    let left: Vec<_> = std::fs::read_dir(dir.path())
        .unwrap()
        .map(|e| e.unwrap().file_name())
        .collect();
    assert!(
        left.iter()
            .all(|n| !n.to_string_lossy().starts_with(".out")),
        "no temporaries: {left:?}"
    );
}
