#!/usr/bin/env python3
"""Regenerate the LeRobot v2.1 import fixture
crates/handoff_import/tests/fixtures/lerobot_v21_video/.

Written by lerobot's own API (lerobot 0.3.3, the last release line whose
LeRobotDataset writes codebase_version "v2.1": one parquet per episode under
data/chunk-000/, one mp4 per episode and camera under videos/chunk-000/<key>/,
meta/*.jsonl). Content is the same as the v3.0 fixture made by
scripts/make_import_fixtures.py (same cameras, shapes, episode lengths, tasks
and value formulas), so the same Rust assertions apply.

Run from the repository root:

    python3 -m venv /tmp/fix21 && /tmp/fix21/bin/pip install "lerobot==0.3.3" \
        && /tmp/fix21/bin/python scripts/make_import_fixture_v21.py

The script deletes and rewrites only fixtures/lerobot_v21_video/, and replaces
(or appends) the section "## `lerobot_v21_video/` ..." at the end of
fixtures/README.md, leaving the rest of the README as it is. NOTE:
scripts/make_import_fixtures.py rewrites the whole README, so rerun this script
after it. It re-executes itself with PYTHONHASHSEED=0 so that two runs give
byte-identical files (with the same package versions; the mp4 bytes depend on
PyAV's bundled FFmpeg / SVT-AV1). Needs ffprobe on PATH for the README section.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

if os.environ.get("PYTHONHASHSEED") != "0":
    os.environ["PYTHONHASHSEED"] = "0"
    os.execv(sys.executable, [sys.executable, *sys.argv])

# lerobot must never reach the hub: everything here is local.
os.environ.setdefault("HF_HUB_OFFLINE", "1")
os.environ.setdefault("HF_DATASETS_OFFLINE", "1")

import numpy as np  # noqa: E402

REPO_ROOT = Path(__file__).resolve().parent.parent
FIXTURES = REPO_ROOT / "crates" / "handoff_import" / "tests" / "fixtures"
OUT_DIR = FIXTURES / "lerobot_v21_video"
README = FIXTURES / "README.md"
SECTION_HEAD = "## `lerobot_v21_video/`"

# ---------------------------------------------------------------------------
# Formulas: identical to the v3.0 fixture (scripts/make_import_fixtures.py).
# ---------------------------------------------------------------------------

LR_REPO_ID = "local/tiny21"
LR_FPS = 30
LR_ROBOT_TYPE = "so100"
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
IMAGE_FNS = {"observation.images.wrist": lr_wrist, "observation.images.front": lr_front}
CENTRE = (slice(LR_H // 2 - 16, LR_H // 2 + 16), slice(LR_W // 2 - 16, LR_W // 2 + 16))


def write_dataset() -> None:
    from lerobot.datasets.lerobot_dataset import CODEBASE_VERSION, LeRobotDataset

    assert CODEBASE_VERSION == "v2.1", CODEBASE_VERSION
    if OUT_DIR.exists():
        shutil.rmtree(OUT_DIR)
    ds = LeRobotDataset.create(
        repo_id=LR_REPO_ID,
        fps=LR_FPS,
        root=OUT_DIR,
        features=LR_FEATURES,
        use_videos=True,
        robot_type=LR_ROBOT_TYPE,
    )
    for e, T in enumerate(LR_LENGTHS):
        acts = lr_actions(e, T).astype(np.float32)
        states = lr_states(e, T).astype(np.float32)
        for i in range(T):
            # lerobot 0.3.x: the task is a separate argument of add_frame.
            ds.add_frame(
                {
                    "observation.images.wrist": lr_wrist(e, i),
                    "observation.images.front": lr_front(e, i),
                    "observation.state": states[i],
                    "action": acts[i],
                },
                task=LR_TASKS[e],
            )
        # batch_encoding_size=1 (default): both cameras are encoded here, one
        # after the other, with encode_video_frames' defaults.
        ds.save_episode()
    # the temporary PNG folder is removed per camera; drop the empty parent
    images = OUT_DIR / "images"
    if images.is_dir() and not any(p.is_file() for p in images.rglob("*")):
        shutil.rmtree(images)


def check_dataset() -> list[str]:
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    ds2 = LeRobotDataset(LR_REPO_ID, root=OUT_DIR)
    assert len(ds2) == sum(LR_LENGTHS) and ds2.num_episodes == len(LR_LENGTHS)
    max_err = {k: 0.0 for k in IMAGE_FNS}
    g = 0
    for e, T in enumerate(LR_LENGTHS):
        for i in range(T):
            item = ds2[g]
            assert int(item["index"]) == g
            assert int(item["episode_index"]) == e and int(item["frame_index"]) == i
            assert abs(float(item["timestamp"]) - i / LR_FPS) < 1e-6
            assert item["task"] == LR_TASKS[e], item["task"]
            assert int(item["task_index"]) == [0, 1, 0][e]
            np.testing.assert_allclose(item["action"].numpy(), lr_actions(e, T)[i], atol=1e-6)
            np.testing.assert_allclose(item["observation.state"].numpy(), lr_states(e, T)[i], atol=1e-6)
            for key, fn in IMAGE_FNS.items():
                img = item[key]  # float32 CHW in [0,1]
                assert tuple(img.shape) == (3, LR_H, LR_W), img.shape
                got = img.numpy().transpose(1, 2, 0) * 255.0
                want = fn(e, i).astype(np.float32)
                err = float(np.abs(got[CENTRE].mean(axis=(0, 1)) - want[CENTRE].mean(axis=(0, 1))).max())
                max_err[key] = max(max_err[key], err)
                if key == "observation.images.front":
                    # orientation: top rows white, left columns black
                    assert got[2:12, 40:100].mean() > 230, (e, i, got[2:12, 40:100].mean())
                    assert got[40:80, 2:12].mean() < 25, (e, i, got[40:80, 2:12].mean())
            g += 1
    lines = [
        f"reopened with LeRobotDataset: {len(ds2)} frames, {ds2.num_episodes} episodes, "
        f"video_backend={ds2.video_backend}"
    ]
    for k, v in max_err.items():
        lines.append(f"max |decoded - expected| of centre-patch mean, {k}: {v:.2f} (0-255 scale)")
    for k, v in max_err.items():
        assert v < 6.0, (k, v)
    return lines


# ---------------------------------------------------------------------------
# README section
# ---------------------------------------------------------------------------


def file_tree(root: Path) -> str:
    return "\n".join(
        f"{p.relative_to(root)}  ({p.stat().st_size} bytes)" for p in sorted(root.rglob("*")) if p.is_file()
    )


def ffprobe(path: Path) -> str:
    return subprocess.run(
        [
            "ffprobe", "-v", "error", "-count_frames", "-show_entries",
            "stream=codec_name,profile,pix_fmt,width,height,time_base,r_frame_rate,avg_frame_rate,"
            "start_pts,start_time,duration_ts,duration,nb_frames,nb_read_frames,color_range,color_space,"
            "color_primaries,color_transfer:format=format_name,start_time,duration",
            "-of", "default=noprint_wrappers=1", str(path),
        ],
        check=True, capture_output=True, text=True,
    ).stdout.strip()


def packets(path: Path) -> tuple[list[int], list[int]]:
    out = subprocess.run(
        ["ffprobe", "-v", "error", "-select_streams", "v", "-show_entries", "packet=pts,flags",
         "-of", "csv=p=0", str(path)],
        check=True, capture_output=True, text=True,
    ).stdout.split()
    pts = sorted(int(x.split(",")[0]) for x in out)
    keys = [n for n, x in enumerate(out) if "K" in x.split(",")[1]]
    return pts, keys


def ffmpeg_cli_decode_error(path: Path, fn, e: int, T: int) -> float:
    raw = subprocess.run(
        ["ffmpeg", "-v", "error", "-i", str(path), "-f", "rawvideo", "-pix_fmt", "rgb24", "-"],
        check=True, capture_output=True,
    ).stdout
    a = np.frombuffer(raw, np.uint8).reshape(-1, LR_H, LR_W, 3).astype(np.float64)
    assert a.shape[0] == T, (path, a.shape)
    return max(
        float(np.abs(a[i][CENTRE].mean(axis=(0, 1)) - fn(e, i)[CENTRE].astype(np.float64).mean(axis=(0, 1))).max())
        for i in range(T)
    )


def video_summaries() -> str:
    lines = []
    for e, T in enumerate(LR_LENGTHS):
        for key, fn in IMAGE_FNS.items():
            p = OUT_DIR / f"videos/chunk-000/{key}/episode_{e:06d}.mp4"
            pts, keys = packets(p)
            step = pts[1] - pts[0] if len(pts) > 1 else 0
            regular = pts == [pts[0] + step * n for n in range(len(pts))]
            lines.append(
                f"{p.relative_to(OUT_DIR)}: {len(pts)} packets, pts = {pts[0]} + {step}*n: {regular}, "
                f"keyframes {keys}, system-ffmpeg centre-patch max error {ffmpeg_cli_decode_error(p, fn, e, T):.2f}"
            )
    return "\n".join(lines)


def parquet_summary(path: Path) -> str:
    import pyarrow.parquet as pq

    t = pq.read_table(path)
    lines = [f"rows={t.num_rows}", "schema:"]
    for field in t.schema:
        lines.append(f"  {field.name}: {field.type}")
    md = t.schema.metadata or {}
    lines.append(f"schema metadata keys: {sorted(k.decode() for k in md)}")
    if b"huggingface" in md:
        lines.append(f"huggingface metadata: {md[b'huggingface'].decode()}")
    lines.append("first row:")
    for k, v in t.slice(0, 1).to_pylist()[0].items():
        lines.append(f"  {k} = {v!r}")
    return "\n".join(lines)


SECTION = """\
{head} (LeRobot v2.1, written by lerobot {lerobot_version})

Written by `scripts/make_import_fixture_v21.py` (not by `make_import_fixtures.py`,
which rewrites this README without this section: rerun the v2.1 script after it).
lerobot {lerobot_version}'s own API: `LeRobotDataset.create(repo_id="{repo_id}", fps={fps},
root=..., features=..., use_videos=True, robot_type="{robot_type}")`, then
`add_frame(frame, task=...)` per frame and `save_episode()` per episode (no
`finalize()` in this version; each episode is written when saved). Video:
lerobot's `encode_video_frames` defaults (`vcodec="libsvtav1"`, `pix_fmt=yuv420p`,
`g=2`, `crf=30`, no preset), encoded through PyAV {av_version} (bundled FFmpeg
{av_ffmpeg}); datasets {datasets_version}, pyarrow {pyarrow_version}, torch
{torch_version}. Reopened with `LeRobotDataset("{repo_id}", root=...)`; every frame
checked against the formulas:

```
{checks}
```

Content is identical to `lerobot_v3_video/` above (same features, names, shapes;
episodes e = 0,1,2 with T = 20, 31, 15; same task strings and task_index 0, 1, 0;
same wrist/front pixel formulas and action/state formulas; timestamp = i / 30).
Only `robot_type` ("{robot_type}") and `repo_id` differ. Layout differences from
v3.0: one parquet per episode (`index` is global 0..65, `frame_index` restarts
at 0), one mp4 per episode and camera (each starts at pts 0 and holds only that
episode's frames), `meta/episodes.jsonl` / `meta/tasks.jsonl` /
`meta/episodes_stats.jsonl` instead of parquet metadata, no `meta/stats.json`.

File tree (bytes):

```
{tree}
```

### `meta/info.json`

```json
{info_json}
```

### `meta/episodes.jsonl`

```
{episodes_jsonl}
```

### `meta/tasks.jsonl`

```
{tasks_jsonl}
```

`meta/episodes_stats.jsonl`: one line per episode, `{{"episode_index": e, "stats": {{feature:
{{min, max, mean, std, count}}}}}}` (image stats per channel, shape [3,1,1], 0-1 scale).

### `data/chunk-000/episode_000000.parquet` (pyarrow {pyarrow_version})

```
{parquet}
```

### ffprobe of `{probe_rel}`

```
{ffprobe}
```

All mp4s (`ffprobe -show_entries packet=pts,flags`; time_base 1/15360, so 512 = one frame):

```
{videos}
```
"""


def write_readme(checks: list[str]) -> None:
    import av
    import datasets
    import lerobot
    import pyarrow
    import torch

    info = (OUT_DIR / "meta" / "info.json").read_text().strip()
    probe = OUT_DIR / "videos/chunk-000/observation.images.front/episode_000000.mp4"
    section = SECTION.format(
        head=SECTION_HEAD,
        lerobot_version=lerobot.__version__,
        repo_id=LR_REPO_ID,
        fps=LR_FPS,
        robot_type=LR_ROBOT_TYPE,
        av_version=av.__version__,
        av_ffmpeg=getattr(av, "ffmpeg_version_info", "?"),
        datasets_version=datasets.__version__,
        pyarrow_version=pyarrow.__version__,
        torch_version=torch.__version__,
        checks="\n".join(checks),
        tree=file_tree(OUT_DIR),
        info_json=info,
        episodes_jsonl=(OUT_DIR / "meta" / "episodes.jsonl").read_text().strip(),
        tasks_jsonl=(OUT_DIR / "meta" / "tasks.jsonl").read_text().strip(),
        parquet=parquet_summary(OUT_DIR / "data/chunk-000/episode_000000.parquet"),
        probe_rel=probe.relative_to(OUT_DIR),
        ffprobe=ffprobe(probe),
        videos=video_summaries(),
    )
    text = README.read_text() if README.exists() else "# Import fixtures\n"
    if SECTION_HEAD in text:
        text = text[: text.index(SECTION_HEAD)]
    README.write_text(text.rstrip("\n") + "\n\n" + section)


def main() -> int:
    write_dataset()
    checks = check_dataset()
    write_readme(checks)
    print("\n".join(checks))
    print(file_tree(OUT_DIR))
    print(f"wrote {OUT_DIR} and the v2.1 section of {README}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
