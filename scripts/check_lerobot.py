#!/usr/bin/env python3
"""Load a handoff dataset with LeRobot's own `LeRobotDataset` and print what it sees.

Usage: python scripts/check_lerobot.py DATASET_DIR [DATASET_DIR ...]

Needs `pip install lerobot` (checked with lerobot 0.4.4). Nothing is downloaded: the dataset
is opened from its local root. Exits non-zero if LeRobot cannot load a dataset or disagrees
with the dataset's own metadata.
"""
import json
import sys
from pathlib import Path

from lerobot.datasets.lerobot_dataset import LeRobotDataset


def check(root: Path) -> None:
    info = json.loads((root / "meta" / "info.json").read_text())
    ds = LeRobotDataset(repo_id=f"local/{root.name}", root=root)
    assert ds.num_episodes == info["total_episodes"], (ds.num_episodes, info["total_episodes"])
    assert ds.num_frames == info["total_frames"], (ds.num_frames, info["total_frames"])
    first, last = ds[0], ds[len(ds) - 1]
    img = first["observation.images.wrist"]
    assert tuple(img.shape) == (3, info["handoff"]["camera"]["height"], info["handoff"]["camera"]["width"]), img.shape
    has_action = "action" in info["features"]
    if has_action:
        assert tuple(first["action"].shape) == (len(info["features"]["action"]["names"]),), first["action"].shape
    print(
        f"{root}: LeRobotDataset OK: {ds.num_episodes} episodes, {ds.num_frames} frames, fps {ds.fps}, "
        f"image {tuple(img.shape)} in [{float(img.min()):.2f}, {float(img.max()):.2f}], "
        f"action {'%s' % list(first['action'].shape) if has_action else 'none (video only)'}, "
        f"task {first['task']!r}, last frame episode {int(last['episode_index'])}"
    )


if __name__ == "__main__":
    if len(sys.argv) < 2:
        sys.exit(__doc__)
    for arg in sys.argv[1:]:
        check(Path(arg))
