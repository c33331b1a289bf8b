"""Demonstration recording speed: simulated seconds per CPU second (real time per core).

    python benchmarks/demos.py [--scenes office,office-curtain] [--episodes 1] [--seed 0]

`mmhri demos record`'s recorder (the scripted expert's closed loop, three cameras drawn every
control step, a LeRobot v3.0 dataset written) run twice in the same process on the same
episodes: with AV1 video (SVT-AV1, LeRobot's default encoder) as the baseline and with h264
(libx264, this project's default). CPU time counts every thread of the process (SVT-AV1 runs
its own), so "x real time per core" is simulated seconds over CPU seconds. The goal of the
issue: >= 5x real time per core.
"""

from __future__ import annotations

import argparse
import os
import shutil
import tempfile
import time
from pathlib import Path

from mmhri.robot.demos import record_demos


def _run(out: Path, scenes: list[str], episodes: int, seed: int, codec: str) -> tuple[float, float, int]:
    cpu0, wall0 = time.process_time(), time.perf_counter()
    summary = record_demos(out, scenes, episodes, seed, video_codec=codec)
    cpu, wall = time.process_time() - cpu0, time.perf_counter() - wall0
    return summary["sim_seconds"] / cpu, summary["sim_seconds"] / wall, summary["frames"]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scenes", default="office,office-curtain")
    ap.add_argument("--episodes", type=int, default=1, help="episodes per scene (each ~20 s simulated)")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    scenes = args.scenes.split(",")
    print(f"load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores")
    tmp = Path(tempfile.mkdtemp(prefix="mmhri-demos-bench-"))
    try:
        _run(tmp / "warm", scenes[:1], 1, args.seed, "h264")  # imports and first-call costs out of the timing
        results = {codec: _run(tmp / codec, scenes, args.episodes, args.seed, codec) for codec in ("av1", "h264")}
    finally:
        shutil.rmtree(tmp)
    for codec, (per_core, wall, frames) in results.items():
        print(f"{codec:5s} {frames} frames: {per_core:.1f}x real time per core, {wall:.1f}x wall clock")
    print(f"h264 vs av1: {results['h264'][0] / results['av1'][0]:.2f}x per core (goal: >= 5x real time per core)")


if __name__ == "__main__":
    main()
