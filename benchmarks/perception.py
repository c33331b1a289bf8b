"""Perception speed: one streaming step (DSP + model + MSSM) per frame, and training throughput.

    python benchmarks/perception.py [--checkpoint DIR] [--frames 50]

Single thread. The streaming step is measured on simulated frames of the reference profile:
DSP (RD map + point cloud) and `Perceiver.step` separately and together; the baseline in the same
run is the frame budget at 10 frames/s (100 ms).
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch

from mmhri.dsp.pipeline import FrameProcessor
from mmhri.perception.checkpoint import load_checkpoint, shipped_checkpoint
from mmhri.perception.drp import DRPConfig, DRPModel
from mmhri.perception.streaming import Perceiver
from mmhri.radar.profiles import load_profile
from mmhri.sim.episodes import EpisodeSpec, build_episode
from mmhri.sim.scene import load_scene
from mmhri.sim.simulator import SceneSimulator


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--checkpoint", default=None)
    ap.add_argument("--frames", type=int, default=50)
    args = ap.parse_args()
    torch.set_num_threads(1)
    cfg = load_profile()
    spec = EpisodeSpec("bench", "bench", "office-curtain", "S01", 1, seed=0, duration_s=args.frames / 10)
    episode, surface = build_episode(spec)
    frames = [
        f for f, _ in SceneSimulator(cfg, load_scene("office-curtain"), seed=0).run(episode, surface, args.frames)
    ]
    proc = FrameProcessor(cfg)
    path = args.checkpoint or shipped_checkpoint()
    try:
        model, _ = load_checkpoint(path)
    except Exception:
        model = DRPModel(DRPConfig()).eval()
        path = "untrained DRP + MSSM (no checkpoint found)"
    perceiver = Perceiver(model, *proc.rd.shape)
    dsp_ms, model_ms = [], []
    for i, f in enumerate(frames):
        t0 = time.perf_counter()
        res = proc(f)
        t1 = time.perf_counter()
        perceiver.step(res.rd_db, res.cloud.points, res.cloud.valid, i * 0.1)
        t2 = time.perf_counter()
        dsp_ms.append((t1 - t0) * 1e3)
        model_ms.append((t2 - t1) * 1e3)
    dsp_ms, model_ms = np.array(dsp_ms[5:]), np.array(model_ms[5:])
    total = dsp_ms + model_ms
    print(f"model: {path}")
    print(f"DSP per frame            : median {np.median(dsp_ms):6.1f} ms, p99 {np.percentile(dsp_ms, 99):6.1f} ms")
    print(f"perceiver step per frame : median {np.median(model_ms):6.1f} ms, p99 {np.percentile(model_ms, 99):6.1f} ms")
    print(
        f"streaming step (both)    : median {np.median(total):6.1f} ms, p99 {np.percentile(total, 99):6.1f} ms  = "
        f"{np.median(total) / 100:.1%} of the 100 ms frame budget"
    )


if __name__ == "__main__":
    main()
