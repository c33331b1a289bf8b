"""Dataset generation throughput by backend: frames/s with 1 and 2 workers, and their ratio.

Each run generates the same randomised-world episodes (the same bytes, checked) into a new
directory. Two figures per run: the whole run, Ray's start-up inside (what a user of a short run
waits for), and the steady state once every worker has finished its first episode (what a long
generation runs at; the start-up, ~5 s here, does not grow with the run). The machine's load
average is printed beside the figures.

    python benchmarks/generate.py [--episodes 8] [--episode-seconds 2] [--backend ray]
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

from mmhri.data.generate import default_options, generate, randomised_specs


def run(backend: str, workers: int, n_episodes: int, episode_s: float, root: Path) -> tuple[float, float, dict]:
    """(frames/s of the whole run, frames/s once the workers are going, the episode files)."""
    out = root / f"{backend}_{workers}"
    specs = randomised_specs(root / "worlds", seed=7, frames=int(n_episodes * episode_s * 10), episode_s=episode_s)
    done_at: list[tuple[float, int]] = []
    t0 = time.perf_counter()
    generate(
        specs,
        out,
        default_options(),
        workers=workers,
        backend=backend,
        on_episode=lambda s: done_at.append((time.perf_counter() - t0, round(s.duration_s * 10))),
    )
    dt = time.perf_counter() - t0
    frames = sum(round(s.duration_s * 10) for s in specs)
    # steady state: from the moment each worker has finished its first episode to the last one
    first, last = done_at[workers - 1][0], done_at[-1][0]
    steady = sum(n for _, n in done_at[workers:]) / (last - first) if last > first else float("nan")
    return frames / dt, steady, {p.name: p.read_bytes() for p in (out / "episodes").glob("*.h5")}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--episodes", type=int, default=8)
    ap.add_argument("--episode-seconds", type=float, default=2.0)
    ap.add_argument("--backend", default="ray", choices=["ray", "process"])
    args = ap.parse_args()
    print(f"load average before: {' '.join(f'{x:.2f}' for x in os.getloadavg())} on {os.cpu_count()} cores")
    with tempfile.TemporaryDirectory() as tmp:
        one, one_steady, a = run(args.backend, 1, args.episodes, args.episode_seconds, Path(tmp))
        two, two_steady, b = run(args.backend, 2, args.episodes, args.episode_seconds, Path(tmp))
    assert a == b, "the two runs wrote different episode files"
    print(f"{args.backend}, {args.episodes} episodes of {args.episode_seconds:g} s (goal 1.8x, floor 1.5x)")
    print("            whole run (start-up inside)   once the workers are going")
    print(f"  1 worker : {one:6.1f} frames/s                {one_steady:6.1f} frames/s")
    print(f"  2 workers: {two:6.1f} frames/s                {two_steady:6.1f} frames/s")
    print(f"  ratio    : {two / one:6.2f}x                       {two_steady / one_steady:6.2f}x")
    print(f"load average after: {' '.join(f'{x:.2f}' for x in os.getloadavg())}")


if __name__ == "__main__":
    main()
