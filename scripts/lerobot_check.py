"""Open an mmHRI LeRobot dataset with LeRobot's own `LeRobotDataset` and check what it returns.

Run it in an environment that has `lerobot` (it cannot sit beside mmHRI's torch 2.13; see
docs/demos.md, "How it is checked"):

    python -m venv /tmp/lerobot && . /tmp/lerobot/bin/activate && pip install lerobot
    python scripts/lerobot_check.py DATASET_DIR [--episodes 0 1 5] [--every 50]

It needs nothing of mmHRI. For every checked frame it compares LeRobot's sample with the files
read directly (pyarrow for the parquet rows, PyAV for the video): the state, the 20-step action
chunk LeRobot builds from `delta_timestamps` (the last action repeated past the episode's end,
flagged by `action_is_pad`), the task text, and every camera's image. Exit 1 on a mismatch.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import av
import numpy as np
import pyarrow.parquet as pq

HORIZON = 20


def _rows(root: Path) -> dict[str, np.ndarray]:
    table = pq.read_table(sorted((root / "data").rglob("*.parquet")))
    return {name: np.asarray(table.column(name).to_pylist()) for name in table.column_names}


def _frames(root: Path, info: dict, episode: dict, key: str) -> np.ndarray:
    """uint8 [T, H, W, 3]: the episode's segment of the camera's video, decoded with PyAV."""
    path = root / info["video_path"].format(
        video_key=key, chunk_index=episode[f"videos/{key}/chunk_index"], file_index=episode[f"videos/{key}/file_index"]
    )
    t0, t1 = episode[f"videos/{key}/from_timestamp"], episode[f"videos/{key}/to_timestamp"]
    out = []
    with av.open(str(path)) as container:
        stream = container.streams.video[0]
        for frame in container.decode(stream):
            t = float(frame.pts * stream.time_base)
            if t0 - 1e-4 <= t < t1 - 1e-4:
                out.append(frame.to_ndarray(format="rgb24"))
    return np.stack(out)


def main() -> int:
    from lerobot.datasets.lerobot_dataset import LeRobotDataset, LeRobotDatasetMetadata

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("root", type=Path)
    ap.add_argument("--episodes", type=int, nargs="*", default=None, help="episode indices (default: the first 2)")
    ap.add_argument("--every", type=int, default=50, help="check every N-th frame of each episode")
    args = ap.parse_args()
    root = args.root
    meta = LeRobotDatasetMetadata("mmhri/check", root=root)
    info = json.loads((root / "meta/info.json").read_text())
    episodes = args.episodes if args.episodes is not None else list(range(min(2, meta.total_episodes)))
    fps = meta.fps
    ds = LeRobotDataset(
        "mmhri/check", root=root, episodes=episodes, delta_timestamps={"action": [i / fps for i in range(HORIZON)]}
    )
    rows = _rows(root)
    tasks = pq.read_table(root / "meta/tasks.parquet").to_pandas()
    task_text = {int(i): str(t) for t, i in zip(tasks.index, tasks["task_index"], strict=True)}
    ep_table = pq.read_table(sorted((root / "meta/episodes").rglob("*.parquet"))).to_pylist()
    print(f"{root}: {meta.total_episodes} episodes, {meta.total_frames} frames, {fps} fps, cameras {meta.video_keys}")
    bad, checked, worst_px = 0, 0, 0.0
    position = 0  # LeRobot's index over the selected episodes
    for e in episodes:
        ep = ep_table[e]
        lo, hi = ep["dataset_from_index"], ep["dataset_to_index"]
        videos = {key: _frames(root, info, ep, key) for key in meta.video_keys}
        for k in range(0, hi - lo, args.every):
            sample = ds[position + k]
            g = lo + k
            want_chunk = rows["action"][np.minimum(np.arange(g, g + HORIZON), hi - 1)]
            problems = []
            if int(sample["episode_index"]) != e or int(sample["frame_index"]) != k:
                problems.append(f"index {int(sample['episode_index'])}/{int(sample['frame_index'])}")
            if not np.allclose(sample["observation.state"].numpy(), rows["observation.state"][g]):
                problems.append("state")
            if not np.allclose(sample["action"].numpy(), want_chunk):
                problems.append("action chunk")
            pad = sample["action_is_pad"].numpy()
            if pad.tolist() != (np.arange(g, g + HORIZON) >= hi).tolist():
                problems.append("action_is_pad")
            if sample["task"] != task_text[int(rows["task_index"][g])]:
                problems.append("task")
            for key, frames in videos.items():
                image = (sample[key].numpy().transpose(1, 2, 0) * 255).round()
                err = float(np.abs(image - frames[k]).max())
                worst_px = max(worst_px, err)
                if err > 1.0:
                    problems.append(f"{key} (max {err:.0f} levels off)")
            checked += 1
            if problems:
                bad += 1
                print(f"  episode {e} frame {k}: {', '.join(problems)}")
        position += hi - lo
    print(f"checked {checked} frames of episodes {episodes}: {bad} mismatched; images within {worst_px:.0f} levels")
    return 1 if bad or not checked else 0


if __name__ == "__main__":
    sys.exit(main())
