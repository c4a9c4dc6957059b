#!/usr/bin/env python3
"""Regenerate the import test fixtures under crates/handoff_import/tests/fixtures/.

The fixtures are written by the real tools users have: h5py in robomimic's
documented HDF5 layout, and lerobot's own LeRobotDataset API (v3.0 format,
AV1 video through lerobot's default encoder). Every value is a simple formula
of (episode, step) so the Rust tests can check decoded values; the formulas are
written into fixtures/README.md together with what the tools produced
(versions, file tree, ffprobe stream info, info.json, parquet schemas).

Run from the repository root:

    python3 -m venv /tmp/fixenv && /tmp/fixenv/bin/pip install h5py numpy lerobot \
        && /tmp/fixenv/bin/python scripts/make_import_fixtures.py

(The committed fixtures were made with lerobot 0.4.4; `pip install lerobot==0.4.4`
reproduces them.) The script is idempotent: it deletes and rewrites the files it
owns (robomimic_tiny.hdf5, lerobot_v3_video/, README.md) and nothing else in the
fixture folder; it re-executes itself with PYTHONHASHSEED=0 so that two runs
give byte-identical files. Needs ffprobe on PATH for the README's video section.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

# lerobot builds some dicts from sets of feature names (meta/stats.json key
# order), so fix string hashing to make the output byte-for-byte repeatable.
if os.environ.get("PYTHONHASHSEED") != "0":
    os.environ["PYTHONHASHSEED"] = "0"
    os.execv(sys.executable, [sys.executable, *sys.argv])

# lerobot must never reach the hub: everything here is local.
os.environ.setdefault("HF_HUB_OFFLINE", "1")
os.environ.setdefault("HF_DATASETS_OFFLINE", "1")

import h5py  # noqa: E402
import numpy as np  # noqa: E402

REPO_ROOT = Path(__file__).resolve().parent.parent
FIXTURES = REPO_ROOT / "crates" / "handoff_import" / "tests" / "fixtures"
ROBOMIMIC_FILE = FIXTURES / "robomimic_tiny.hdf5"
LEROBOT_DIR = FIXTURES / "lerobot_v3_video"
README = FIXTURES / "README.md"

# ---------------------------------------------------------------------------
# robomimic
# ---------------------------------------------------------------------------

RM_LENGTHS = [24, 17, 30]
RM_HW = 84
RM_STATE_DIM = 32


def rm_eye_in_hand(d: int, t: int) -> np.ndarray:
    img = np.empty((RM_HW, RM_HW, 3), dtype=np.uint8)
    img[..., 0] = (8 * t) % 256
    img[..., 1] = 40 * d
    img[..., 2] = 200
    img[0:4, 0:4, :] = 255  # orientation marker: rows 0-3, cols 0-3 white
    return img


def rm_agentview(d: int, t: int) -> np.ndarray:
    img = np.empty((RM_HW, RM_HW, 3), dtype=np.uint8)
    img[..., 0] = 100
    img[..., 1] = (8 * t) % 256
    img[..., 2] = 40 * d
    return img


def rm_actions(d: int, T: int) -> np.ndarray:
    t = np.arange(T, dtype=np.float64)
    a = np.stack(
        [
            np.sin(0.3 * t + d),
            np.cos(0.2 * t),
            np.full(T, 0.1 * d),
            0.01 * t,
            -0.02 * t,
            np.zeros(T),
            np.where(t < T / 2, -1.0, 1.0),
        ],
        axis=1,
    )
    return np.clip(a, -1.0, 1.0)


def rm_obs(d: int, T: int) -> dict[str, np.ndarray]:
    t = np.arange(T, dtype=np.float64)
    eef_pos = np.stack([np.full(T, 0.1 * d), 0.01 * t, np.full(T, 1.0)], axis=1)
    eef_quat = np.tile(np.array([0.0, 0.0, 0.0, 1.0]), (T, 1))  # robosuite xyzw, identity
    closed = (t >= T / 2)[:, None]
    gripper_qpos = np.where(closed, np.array([[0.0, 0.0]]), np.array([[0.04, -0.04]]))
    return {
        "agentview_image": np.stack([rm_agentview(d, i) for i in range(T)]),
        "robot0_eye_in_hand_image": np.stack([rm_eye_in_hand(d, i) for i in range(T)]),
        "robot0_eef_pos": eef_pos,
        "robot0_eef_quat": eef_quat,
        "robot0_gripper_qpos": gripper_qpos,
    }


RM_ENV_ARGS = {
    "env_name": "Lift",
    "env_version": "1.4.1",
    "type": 1,
    "env_kwargs": {
        "has_renderer": False,
        "has_offscreen_renderer": True,
        "ignore_done": True,
        "use_object_obs": True,
        "use_camera_obs": True,
        "control_freq": 20,
        "controller_configs": {
            "type": "OSC_POSE",
            "input_max": 1,
            "input_min": -1,
            "output_max": [0.05, 0.05, 0.05, 0.5, 0.5, 0.5],
            "output_min": [-0.05, -0.05, -0.05, -0.5, -0.5, -0.5],
            "kp": 150,
            "damping": 1,
            "impedance_mode": "fixed",
            "kp_limits": [0, 300],
            "damping_limits": [0, 10],
            "position_limits": None,
            "orientation_limits": None,
            "uncouple_pos_ori": True,
            "control_delta": True,
            "interpolation": None,
            "ramp_ratio": 0.2,
        },
        "robots": ["Panda"],
        "camera_depths": False,
        "camera_heights": RM_HW,
        "camera_widths": RM_HW,
        "camera_names": ["agentview", "robot0_eye_in_hand"],
        "reward_shaping": False,
    },
}


def write_robomimic() -> None:
    if ROBOMIMIC_FILE.exists():
        ROBOMIMIC_FILE.unlink()
    # track_order=False / libver default: same as robomimic's own writers.
    with h5py.File(ROBOMIMIC_FILE, "w") as f:
        data = f.create_group("data")
        total = 0
        for d, T in enumerate(RM_LENGTHS):
            ep = data.create_group(f"demo_{d}")
            ep.attrs["num_samples"] = T
            k = np.arange(RM_STATE_DIM, dtype=np.float64)[None, :]
            t = np.arange(T, dtype=np.float64)[:, None]
            states = d + 0.001 * t + 0.01 * k
            rewards = np.zeros(T, dtype=np.float64)
            rewards[-1] = 1.0
            dones = np.zeros(T, dtype=np.int64)
            dones[-1] = 1
            # robomimic's dataset_states_to_obs.py: states/actions/rewards/dones
            # uncompressed; obs/next_obs with compression="gzip" (h5py auto-chunks).
            ep.create_dataset("actions", data=rm_actions(d, T))
            ep.create_dataset("states", data=states)
            ep.create_dataset("rewards", data=rewards)
            ep.create_dataset("dones", data=dones)
            obs = rm_obs(d, T)
            nxt = np.minimum(np.arange(T) + 1, T - 1)
            for key in sorted(obs):
                ep.create_dataset(f"obs/{key}", data=obs[key], compression="gzip")
            for key in sorted(obs):
                ep.create_dataset(f"next_obs/{key}", data=obs[key][nxt], compression="gzip")
            total += T
        data.attrs["total"] = total
        data.attrs["env_args"] = json.dumps(RM_ENV_ARGS, indent=4)
        # robomimic's split_train_val.py: fixed-length byte strings.
        f.create_dataset("mask/train", data=np.array(["demo_0", "demo_1"], dtype="S"))
        f.create_dataset("mask/valid", data=np.array(["demo_2"], dtype="S"))


def describe_hdf5(path: Path) -> str:
    lines: list[str] = []
    with h5py.File(path, "r") as f:
        def attrs_of(obj) -> None:
            for k, v in obj.attrs.items():
                if isinstance(v, (bytes, str)) and len(str(v)) > 60:
                    v = f"<str, {len(v)} chars, JSON>"
                lines.append(f"    @{k} = {v!r}")

        lines.append("/")
        attrs_of(f)

        def visit(name, obj):
            if isinstance(obj, h5py.Group):
                lines.append(f"{name}/")
            else:
                lines.append(
                    f"{name}: dtype={obj.dtype.str} shape={obj.shape} chunks={obj.chunks} "
                    f"compression={obj.compression} opts={obj.compression_opts} "
                    f"shuffle={obj.shuffle}"
                )
            attrs_of(obj)

        f.visititems(visit)
    return "\n".join(lines)


# ---------------------------------------------------------------------------
# LeRobot v3.0
# ---------------------------------------------------------------------------

LR_REPO_ID = "local/tiny"
LR_FPS = 30
LR_LENGTHS = [20, 31, 15]
LR_TASKS = ["pick up the red cube", "open the top drawer", "pick up the red cube"]
LR_H, LR_W = 96, 128
LR_BASE_POSE = np.array([0.30, 0.00, 0.20, 0.0, 0.0, 0.0])


def lr_wrist(e: int, i: int) -> np.ndarray:
    img = np.empty((LR_H, LR_W, 3), dtype=np.uint8)
    v = min(20 + 7 * i, 235)
    img[..., 0] = v
    img[..., 1] = v
    img[..., 2] = 40 + 80 * e
    return img


def lr_front(e: int, i: int) -> np.ndarray:
    img = np.empty((LR_H, LR_W, 3), dtype=np.uint8)
    img[..., 0] = max(200 - 5 * i, 0)
    img[..., 1] = 60 + 60 * e
    img[..., 2] = 128
    img[0:16, :, :] = 255  # orientation marker: top 16 rows white
    img[:, 0:16, :] = 0  # and left 16 columns black (overrides the corner)
    return img


def lr_actions(e: int, T: int) -> np.ndarray:
    i = np.arange(T, dtype=np.float64)
    a = np.stack(
        [
            0.01 * i,
            -0.02 * i,
            np.full(T, 0.005 * e),
            np.zeros(T),
            np.zeros(T),
            0.001 * i,
            np.where(i < 10, 1.0, 0.0),
        ],
        axis=1,
    )
    return a  # float64 here, stored float32


def lr_states(e: int, T: int) -> np.ndarray:
    a = lr_actions(e, T)
    base = LR_BASE_POSE + np.array([0.1 * e, 0, 0, 0, 0, 0])
    pose = base[None, :] + np.concatenate([np.zeros((1, 6)), np.cumsum(a[:-1, :6], axis=0)])
    s = np.zeros((T, 8))
    s[:, :6] = pose
    s[:, 6] = a[:, 6]
    return s  # float64 here, stored float32


LR_FEATURES = {
    "observation.images.wrist": {
        "dtype": "video",
        "shape": (LR_H, LR_W, 3),
        "names": ["height", "width", "channels"],
    },
    "observation.images.front": {
        "dtype": "video",
        "shape": (LR_H, LR_W, 3),
        "names": ["height", "width", "channels"],
    },
    "observation.state": {
        "dtype": "float32",
        "shape": (8,),
        "names": ["x", "y", "z", "roll", "pitch", "yaw", "gripper", "pad"],
    },
    "action": {
        "dtype": "float32",
        "shape": (7,),
        "names": ["x", "y", "z", "roll", "pitch", "yaw", "gripper"],
    },
}


def write_lerobot() -> dict:
    import lerobot
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    if LEROBOT_DIR.exists():
        shutil.rmtree(LEROBOT_DIR)
    ds = LeRobotDataset.create(
        repo_id=LR_REPO_ID,
        fps=LR_FPS,
        root=LEROBOT_DIR,
        features=LR_FEATURES,
        use_videos=True,
        robot_type="so100_follower",
    )
    for e, T in enumerate(LR_LENGTHS):
        acts = lr_actions(e, T).astype(np.float32)
        states = lr_states(e, T).astype(np.float32)
        for i in range(T):
            ds.add_frame(
                {
                    "observation.images.wrist": lr_wrist(e, i),
                    "observation.images.front": lr_front(e, i),
                    "observation.state": states[i],
                    "action": acts[i],
                    "task": LR_TASKS[e],
                }
            )
        # parallel_encoding=False: encode the two cameras one after another
        # (same output, less CPU at once).
        ds.save_episode(parallel_encoding=False)
    if hasattr(ds, "finalize"):
        ds.finalize()

    # Reopen through lerobot's reader and check decoded frames.
    ds2 = LeRobotDataset(LR_REPO_ID, root=LEROBOT_DIR)
    checks = []
    max_err = {"observation.images.wrist": 0.0, "observation.images.front": 0.0}
    g = 0
    for e, T in enumerate(LR_LENGTHS):
        for i in range(T):
            item = ds2[g]
            assert int(item["episode_index"]) == e and int(item["frame_index"]) == i
            assert item["task"] == LR_TASKS[e], item["task"]
            np.testing.assert_allclose(item["action"].numpy(), lr_actions(e, T)[i], atol=1e-6)
            np.testing.assert_allclose(item["observation.state"].numpy(), lr_states(e, T)[i], atol=1e-6)
            for key, fn in (("observation.images.wrist", lr_wrist), ("observation.images.front", lr_front)):
                img = item[key]  # float32 CHW in [0,1]
                assert tuple(img.shape) == (3, LR_H, LR_W), img.shape
                got = (img.numpy().transpose(1, 2, 0) * 255.0)
                want = fn(e, i).astype(np.float32)
                # compare the centre 32x32 patch (away from marker edges)
                c = (slice(LR_H // 2 - 16, LR_H // 2 + 16), slice(LR_W // 2 - 16, LR_W // 2 + 16))
                err = float(np.abs(got[c].mean(axis=(0, 1)) - want[c].mean(axis=(0, 1))).max())
                max_err[key] = max(max_err[key], err)
            g += 1
    checks.append(f"reopened with LeRobotDataset: {len(ds2)} frames, {ds2.num_episodes} episodes, "
                  f"video_backend={ds2.video_backend}")
    for k, v in max_err.items():
        checks.append(f"max |decoded - expected| of centre-patch mean, {k}: {v:.2f} (0-255 scale)")
    for k, v in max_err.items():
        assert v < 6.0, (k, v)
    return {"lerobot_version": lerobot.__version__, "checks": checks}


def file_tree(root: Path) -> str:
    lines = []
    for p in sorted(root.rglob("*")):
        if p.is_file():
            lines.append(f"{p.relative_to(root)}  ({p.stat().st_size} bytes)")
    return "\n".join(lines)


def ffprobe(path: Path) -> str:
    out = subprocess.run(
        [
            "ffprobe", "-v", "error", "-count_frames", "-show_entries",
            "stream=codec_name,profile,pix_fmt,width,height,time_base,r_frame_rate,avg_frame_rate,"
            "duration_ts,duration,nb_frames,nb_read_frames,color_range,color_space,color_primaries,"
            "color_transfer:format=format_name,duration",
            "-of", "default=noprint_wrappers=1", str(path),
        ],
        check=True, capture_output=True, text=True,
    ).stdout
    return out.strip()


def parquet_summary(path: Path) -> str:
    import pyarrow.parquet as pq

    t = pq.read_table(path)
    lines = [f"rows={t.num_rows}"]
    for field in t.schema:
        lines.append(f"  {field.name}: {field.type}")
    lines.append("first row:")
    row = t.slice(0, 1).to_pylist()[0]
    for k, v in row.items():
        lines.append(f"  {k} = {v!r}")
    # all rows of the small, non-stats columns (episode boundaries, tasks)
    small = [n for n in t.column_names if not n.startswith("stats/")]
    if t.num_rows <= 10 and len(small) < len(t.column_names) or path.name == "tasks.parquet":
        lines.append("all rows, non-stats columns:")
        for r in t.select(small).to_pylist():
            lines.append("  " + ", ".join(f"{k}={v!r}" for k, v in r.items()))
    return "\n".join(lines)


def packets(path: Path) -> str:
    out = subprocess.run(
        ["ffprobe", "-v", "error", "-select_streams", "v", "-show_entries", "packet=pts,flags",
         "-of", "csv=p=0", str(path)],
        check=True, capture_output=True, text=True,
    ).stdout.split()
    pts = [int(x.split(",")[0]) for x in out]
    keys = [n for n, x in enumerate(out) if "K" in x.split(",")[1]]
    return f"packet pts = 512*n for n = 0..{len(pts) - 1}: {pts == [512 * n for n in range(len(pts))]}; " \
           f"keyframes at frames {keys}"


def ffmpeg_cli_decode_error(path: Path, fn) -> float:
    """Decode with the system ffmpeg CLI to rgb24 and compare centre-patch means."""
    raw = subprocess.run(
        ["ffmpeg", "-v", "error", "-i", str(path), "-f", "rawvideo", "-pix_fmt", "rgb24", "-"],
        check=True, capture_output=True,
    ).stdout
    a = np.frombuffer(raw, np.uint8).reshape(-1, LR_H, LR_W, 3).astype(np.float64)
    c = (slice(LR_H // 2 - 16, LR_H // 2 + 16), slice(LR_W // 2 - 16, LR_W // 2 + 16))
    g, err = 0, 0.0
    for e, T in enumerate(LR_LENGTHS):
        for i in range(T):
            want = fn(e, i)[c].astype(np.float64).mean(axis=(0, 1))
            err = max(err, float(np.abs(a[g][c].mean(axis=(0, 1)) - want).max()))
            g += 1
    assert g == a.shape[0], (g, a.shape)
    return err


README_FORMULAS = """\
# Import fixtures

Written by `scripts/make_import_fixtures.py` (do not edit by hand; rerun the
script). See the script's docstring for how to run it.

## `robomimic_tiny.hdf5` (h5py, robomimic layout)

Made with h5py {h5py_version} / HDF5 {hdf5_version} / numpy {numpy_version}, in the
layout of robomimic's `dataset_states_to_obs.py` + `split_train_val.py`:
`states`/`actions`/`rewards`/`dones` stored contiguous and uncompressed,
`obs/*` and `next_obs/*` stored with `compression="gzip"` (level 4, h5py's
auto-chosen chunks). `mask/train`, `mask/valid` are fixed-length byte strings.
`data` attrs: `total` = 71, `env_args` = JSON string (below).

Three demos `demo_0..demo_2` (d = 0,1,2) with T = 24, 17, 30; t = 0..T-1.

- `actions[t]` (float64 [T,7], OSC_POSE delta + gripper, robosuite convention):
  `clip([sin(0.3 t + d), cos(0.2 t), 0.1 d, 0.01 t, -0.02 t, 0.0, (-1 if t < T/2 else +1)], -1, 1)`
  (gripper -1 = open, +1 = close; `t < T/2` with real division, so for T=17
  steps 0..8 are open and 9..16 closed).
- `states[t][k]` (float64 [T,32]) = `d + 0.001 t + 0.01 k`.
- `rewards[t]` (float64 [T]) = 1.0 at t = T-1 else 0.0; `dones[t]` (int64 [T]) = 1 at t = T-1 else 0.
- `obs/robot0_eye_in_hand_image[t]` (uint8 [T,84,84,3], HWC RGB): solid
  `(R, G, B) = (8 t mod 256, 40 d, 200)`, except rows 0-3 x cols 0-3 = (255,255,255)
  (orientation marker at array row 0 / col 0; the fixture is NOT flipped; real
  robosuite renders are stored upside down with the default OpenGL image convention).
- `obs/agentview_image[t]` (uint8 [T,84,84,3]): solid `(100, 8 t mod 256, 40 d)`.
- `obs/robot0_eef_pos[t]` (float64 [T,3]) = `[0.1 d, 0.01 t, 1.0]`.
- `obs/robot0_eef_quat[t]` (float64 [T,4], xyzw) = `[0, 0, 0, 1]`.
- `obs/robot0_gripper_qpos[t]` (float64 [T,2]) = `[0.04, -0.04]` if t < T/2 else `[0, 0]`.
- `next_obs/<key>[t]` = `obs/<key>[min(t+1, T-1)]`.
- demo attrs: `num_samples` = T (int64).
- `mask/train` = [b"demo_0", b"demo_1"], `mask/valid` = [b"demo_2"] (dtype `|S6`).

`env_args` JSON:

```json
{env_args}
```

HDF5 tree (`h5py` `visititems`; dtype in numpy `.str` notation, `<` = little endian):

```
{hdf5_tree}
```

## `lerobot_v3_video/` (LeRobot v3.0, written by lerobot {lerobot_version})

Written with lerobot's own API: `LeRobotDataset.create(repo_id="{repo_id}", fps={fps},
root=..., features=..., use_videos=True, robot_type="so100_follower")`, then
`add_frame` per frame, `save_episode(parallel_encoding=False)` per episode and
`finalize()`. Video codec: lerobot's default (`vcodec="libsvtav1"`, encoded
through PyAV {av_version} with its bundled FFmpeg {av_ffmpeg}; options
`g=2, crf=30, preset=12`, `pix_fmt=yuv420p`). Then reopened with
`LeRobotDataset("{repo_id}", root=...)` and every frame of every episode was
checked against the formulas below:

```
{checks}
```

Episodes e = 0,1,2 with T = 20, 31, 15 frames; i = frame_index = 0..T-1;
timestamp = i / 30 (float32). Tasks: e0 "pick up the red cube", e1 "open the top
drawer", e2 "pick up the red cube" (so task_index = 0, 1, 0).

- `observation.images.wrist` (video, [96,128,3] HWC): uniform
  `(R, G, B) = (v, v, 40 + 80 e)` with `v = min(20 + 7 i, 235)`.
- `observation.images.front` (video, [96,128,3] HWC): `(max(200 - 5 i, 0), 60 + 60 e, 128)`,
  except rows 0-15 = white (255,255,255) and then columns 0-15 = black (0,0,0)
  (so the top-left 16x16 corner is black). Orientation/cropping check.
  After AV1 4:2:0 compression, compare patch means away from the marker edges;
  the centre-patch error measured on decode is listed above.
- `action[i]` (float32 [7], names x,y,z,roll,pitch,yaw,gripper) =
  `[0.01 i, -0.02 i, 0.005 e, 0, 0, 0.001 i, (1.0 if i < 10 else 0.0)]`
  (gripper 1 = open, 0 = closed).
- `observation.state[i]` (float32 [8], names x,y,z,roll,pitch,yaw,gripper,pad):
  pose[0] = `[0.30 + 0.1 e, 0, 0.20, 0, 0, 0]`, pose[i+1] = pose[i] + action[i][:6]
  (computed in float64, stored float32, so `state[i+1][:6] - state[i][:6] == action[i][:6]`
  to ~1e-6); `state[i][6] = action[i][6]`; `state[i][7] = 0`.

File tree (bytes):

```
{tree}
```

### ffprobe of each mp4 (`ffprobe -v error -count_frames -show_entries stream=...`)

{ffprobe}

### `meta/info.json`

```json
{info_json}
```

### Parquet files (as pyarrow {pyarrow_version} reads them)

The three episodes share one parquet file and one mp4 per camera; an episode's
frames are rows `dataset_from_index .. dataset_to_index-1` of the data file and
the time range `[from_timestamp, to_timestamp)` of each camera's mp4 (frame n
of the mp4 has pts = n / 30 s). In `meta/tasks.parquet` the task string is the
pandas index, stored as the column `__index_level_0__` (see the file's
`pandas` schema metadata). `meta/stats.json` holds dataset-wide stats.

{parquets}
"""


def main() -> int:
    FIXTURES.mkdir(parents=True, exist_ok=True)
    write_robomimic()
    lr = write_lerobot()

    import av
    import pyarrow

    mp4s = sorted(LEROBOT_DIR.rglob("*.mp4"))
    fns = {"observation.images.wrist": lr_wrist, "observation.images.front": lr_front}
    ffprobe_md = "\n\n".join(
        f"`{p.relative_to(LEROBOT_DIR)}`:\n\n```\n{ffprobe(p)}\n{packets(p)}\n"
        f"system ffmpeg (`ffmpeg -i F -f rawvideo -pix_fmt rgb24 -`) centre-patch max error: "
        f"{ffmpeg_cli_decode_error(p, fns[p.parent.parent.name]):.2f}\n```"
        for p in mp4s
    )
    parquets = sorted(LEROBOT_DIR.rglob("*.parquet"))
    parquet_md = "\n\n".join(
        f"`{p.relative_to(LEROBOT_DIR)}`:\n\n```\n{parquet_summary(p)}\n```" for p in parquets
    )
    info = (LEROBOT_DIR / "meta" / "info.json").read_text()
    README.write_text(
        README_FORMULAS.format(
            h5py_version=h5py.__version__,
            hdf5_version=h5py.version.hdf5_version,
            numpy_version=np.__version__,
            env_args=json.dumps(RM_ENV_ARGS, indent=4),
            hdf5_tree=describe_hdf5(ROBOMIMIC_FILE),
            lerobot_version=lr["lerobot_version"],
            repo_id=LR_REPO_ID,
            fps=LR_FPS,
            av_version=av.__version__,
            av_ffmpeg=getattr(av, "ffmpeg_version_info", "?"),
            checks="\n".join(lr["checks"]),
            tree=file_tree(LEROBOT_DIR),
            ffprobe=ffprobe_md,
            info_json=info.strip(),
            pyarrow_version=pyarrow.__version__,
            parquets=parquet_md,
        )
    )
    print(f"wrote {ROBOMIMIC_FILE} ({ROBOMIMIC_FILE.stat().st_size} bytes)")
    print(f"wrote {LEROBOT_DIR}")
    print(file_tree(LEROBOT_DIR))
    print(f"wrote {README}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
