"""Dataset generation throughput by backend: frames/s with 1 and 2 workers, and their ratio.

Each run generates the same randomised-world episodes (the same bytes, checked) into a new
directory; Ray's start-up is inside the timed run (what a user waits for). The machine's load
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


def run(backend: str, workers: int, n_episodes: int, episode_s: float, root: Path) -> tuple[float, dict]:
    out = root / f"{backend}_{workers}"
    specs = randomised_specs(root / "worlds", seed=7, frames=int(n_episodes * episode_s * 10), episode_s=episode_s)
    t0 = time.perf_counter()
    generate(specs, out, default_options(), workers=workers, backend=backend)
    dt = time.perf_counter() - t0
    frames = sum(round(s.duration_s * 10) for s in specs)
    return frames / dt, {p.name: p.read_bytes() for p in (out / "episodes").glob("*.h5")}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--episodes", type=int, default=8)
    ap.add_argument("--episode-seconds", type=float, default=2.0)
    ap.add_argument("--backend", default="ray", choices=["ray", "process"])
    args = ap.parse_args()
    print(f"load average before: {' '.join(f'{x:.2f}' for x in os.getloadavg())} on {os.cpu_count()} cores")
    with tempfile.TemporaryDirectory() as tmp:
        one, a = run(args.backend, 1, args.episodes, args.episode_seconds, Path(tmp))
        two, b = run(args.backend, 2, args.episodes, args.episode_seconds, Path(tmp))
    assert a == b, "the two runs wrote different episode files"
    print(f"{args.backend}, {args.episodes} episodes of {args.episode_seconds:g} s")
    print(f"  1 worker : {one:6.1f} frames/s")
    print(f"  2 workers: {two:6.1f} frames/s   ratio {two / one:.2f}x (goal 1.8x, floor 1.5x)")
    print(f"load average after: {' '.join(f'{x:.2f}' for x in os.getloadavg())}")


if __name__ == "__main__":
    main()
