"""Loading many short episodes: the sharded store against one file per episode.

    python benchmarks/store.py [--episodes 20000] [--frames 20] [--points 64] [--shard-episodes 256]

Writes the same synthetic point-cloud episodes (RadHAR-like: --frames frames of --points points,
no RD maps) both ways into a temporary directory, then loads every episode of the split as
training does (`SplitTensors`: one `Dataset.load` an episode, then the tensors), each in a fresh
`Dataset`. The page cache is warm for both (the files were just written). The goal of the issue:
20,000 short episodes loaded in < 20 s.
"""

from __future__ import annotations

import argparse
import os
import shutil
import tempfile
import time
from pathlib import Path

import numpy as np

from mmhri.data.format import Dataset, DatasetWriter
from mmhri.perception.data import SplitTensors


def _write(root: Path, n: int, frames: int, points: int, shard_episodes: int) -> float:
    rng = np.random.default_rng(0)
    t0 = time.perf_counter()
    w = DatasetWriter(root, classes=["a", "b", "c", "d", "e"], frame_rate_hz=10.0, shard_episodes=shard_episodes)
    for i in range(n):
        valid = rng.random((frames, points)) < 0.5
        w.add_episode(
            f"ep{i:06d}",
            {
                "points": (rng.normal(size=(frames, points, 5)) * valid[..., None]).astype(np.float32),
                "points_valid": valid,
                "action": np.full(frames, i % 5, np.int8),
            },
            split="train",
        )
    w.close()
    return time.perf_counter() - t0


def _load(root: Path) -> tuple[float, int]:
    t0 = time.perf_counter()
    data = SplitTensors(Dataset(root), "train", max_points=64, need_rd=False)
    return time.perf_counter() - t0, data.n_frames


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--episodes", type=int, default=20000)
    ap.add_argument("--frames", type=int, default=20)
    ap.add_argument("--points", type=int, default=64)
    ap.add_argument("--shard-episodes", type=int, default=256)
    args = ap.parse_args()
    print(f"load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores; {args.episodes} episodes")
    tmp = Path(tempfile.mkdtemp(prefix="mmhri-store-bench-"))
    try:
        rows = {}
        for name, shard in (("one file per episode", 0), (f"shards of {args.shard_episodes}", args.shard_episodes)):
            root = tmp / str(shard)
            write_s = _write(root, args.episodes, args.frames, args.points, shard)
            load_s, frames = _load(root)
            size = sum(p.stat().st_size for p in root.rglob("*") if p.is_file())
            rows[name] = load_s
            print(f"{name:22s}: write {write_s:6.1f} s, load {load_s:6.2f} s ({frames} frames), {size / 2**20:.0f} MB")
    finally:
        shutil.rmtree(tmp)
    base, sharded = rows.values()
    print(
        f"sharded / per-episode load: {base / sharded:.1f}x faster; goal < 20 s: {'met' if sharded < 20 else 'NOT met'}"
    )


if __name__ == "__main__":
    main()
