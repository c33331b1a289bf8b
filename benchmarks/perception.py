"""Perception speed: one streaming step (DSP + model + MSSM) per frame, and training throughput.

    python benchmarks/perception.py [--checkpoint DIR] [--frames 50]

Single thread. The streaming step is measured on simulated frames of the reference profile:
DSP (RD map + point cloud) and `Perceiver.step` separately and together; the baseline in the same
run is the frame budget at 10 frames/s (100 ms). Then the whole step (DSP + perceiver) with the
perceiver compiled for this CPU (`Perceiver(compiled=True)`) against eager, alternated four times
over the same frames (the compile's time printed: minutes the first time on a machine). The
three RDT streams are then compared in the same process on the same frames (untrained networks
of the checkpoint's shape: the cost does not depend on the weights): "window" (the paper's U-Nets
over the whole 20-frame view) against the frame-wise "frames" and "profiles" (each frame encoded
once, a network over the cached window).
With a pose track (the shipped model's), the step with and without it, alternated four times
over the same frames (each first in half the rounds); every timing follows an untimed first pass.
Last, the window stream's input views, as the step builds them (each map Doppler-pooled once when
it arrives, the views stored channels-last for the U-Nets) against rebuilding them from the
window's full maps every frame (what the step did before), same frames, alternated.
"""

from __future__ import annotations

import argparse
import copy
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import torch

from mmhri.dsp.pipeline import FrameProcessor
from mmhri.perception.checkpoint import load_checkpoint, shipped_checkpoint, trained_dsp_options
from mmhri.perception.drp import FRAMEWISE_STREAMS, RDT_STREAMS, DRPConfig, DRPModel
from mmhri.perception.inputs import doppler_pooled, frame_floor_db, rdt_views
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
    path = args.checkpoint or shipped_checkpoint()
    proc = FrameProcessor.from_options(cfg, trained_dsp_options(path) if Path(path, "config.json").exists() else None)
    try:
        model, _ = load_checkpoint(path)
    except Exception:
        model = DRPModel(DRPConfig()).eval()
        path = "untrained DRP + MSSM (no checkpoint found)"
    # an untimed first pass: on the 2-core VM a process's first pass has read 29 ms a step where
    # the passes after it read 18-20 ms (docs/results.md, sessions 23-24), whatever the cause
    step_times(Perceiver(model, *proc.rd.shape), proc, frames)
    dsp_ms, model_ms = step_times(Perceiver(model, *proc.rd.shape), proc, frames)
    total = dsp_ms + model_ms
    print(f"model: {path} (RDT stream: {model.cfg.rdt_stream})")
    print(f"DSP per frame            : median {np.median(dsp_ms):6.1f} ms, p99 {np.percentile(dsp_ms, 99):6.1f} ms")
    print(f"perceiver step per frame : median {np.median(model_ms):6.1f} ms, p99 {np.percentile(model_ms, 99):6.1f} ms")
    print(
        f"streaming step (both)    : median {np.median(total):6.1f} ms, p99 {np.percentile(total, 99):6.1f} ms  = "
        f"{np.median(total) / 100:.1%} of the 100 ms frame budget"
    )
    # the same step compiled for this CPU (`Perceiver(compiled=True)`, the runtime's `compile_perception`),
    # alternated with the eager step over the same frames, each first in half the rounds
    t0 = time.perf_counter()
    fast = Perceiver(model, *proc.rd.shape, compiled=True)
    made_s = time.perf_counter() - t0
    rounds: dict[str, list[np.ndarray]] = {"eager": [], "compiled": []}
    for rep in range(4):
        for name, p in ((("eager", Perceiver(model, *proc.rd.shape)), ("compiled", fast)))[:: 1 if rep % 2 else -1]:
            dsp, step = step_times(p, proc, frames)
            rounds[name].append(dsp + step)
    eager_total, fast_total = (np.concatenate(rounds[k]) for k in ("eager", "compiled"))
    print(
        f"streaming step compiled  : median {np.median(fast_total):6.1f} ms, p99 {np.percentile(fast_total, 99):6.1f} "
        f"ms, against eager {np.median(eager_total):6.1f} ms in the same rounds "
        f"({np.median(eager_total) / np.median(fast_total):.2f}x faster; compiled and warmed up in {made_s:.0f} s)"
    )
    if model.pose_track is not None:  # what the served pose's track adds to a step, alternated over the same frames
        bare = copy.deepcopy(model)
        bare.pose_track = None
        with_ms, without_ms = [], []
        for rep in range(4):  # each goes first in half the rounds: a drifting machine speed cancels
            for m, out in ((model, with_ms), (bare, without_ms))[:: 1 if rep % 2 == 0 else -1]:
                out.append(np.median(step_times(Perceiver(m, *proc.rd.shape), proc, frames)[1]))
        print(
            f"perceiver step with its pose track: median {np.median(with_ms):6.1f} ms, without "
            f"{np.median(without_ms):6.1f} ms ({np.median(with_ms) / np.median(without_ms):.3f}x)"
        )
    per_stream = {}
    for stream in RDT_STREAMS:
        torch.manual_seed(0)
        # (the RT range readout reads the window stream's RT map: the frame-wise streams go without it)
        cfg = replace(model.cfg, rdt_stream=stream, root_range=model.cfg.root_range and stream == "window")
        m = DRPModel(cfg).eval()
        per_stream[stream] = np.median(step_times(Perceiver(m, *proc.rd.shape), proc, frames)[1])
        print(f"perceiver step, {stream:8s} RDT stream: median {per_stream[stream]:6.1f} ms")
    for stream in FRAMEWISE_STREAMS:
        print(f"{stream} over window stream: {per_stream['window'] / per_stream[stream]:.2f}x faster")
    if model.cfg.use_rdt:
        before, now = view_times([proc(f).rd_db for f in frames[-model.cfg.rdt_frames :]], model.cfg.doppler_pool)
        print(
            f"window stream's views per step: {now:.2f} ms pooled on arrival, channels-last, against {before:.2f} ms "
            f"rebuilt from the full maps: {before / now:.2f}x faster"
        )


def view_times(maps: list[np.ndarray], doppler_pool: int, reps: int = 200) -> tuple[float, float]:
    """Median ms of building the RT/DT views for the U-Nets from a window of RD maps, (from the
    full maps, then each converted channels-last; from maps pooled on arrival, channels-last)."""
    full = torch.from_numpy(np.stack(maps)).half()[None, None]  # as stored: float16 dB
    floors = frame_floor_db(full)
    pooled = doppler_pooled(full, doppler_pool)

    # (the U-Net's own conversion: `UNetEncoder.forward`; a no-op on views already channels-last)
    def as_served(views):
        return [v.flatten(0, 1).contiguous(memory_format=torch.channels_last) for v in views]

    ways = (
        lambda: as_served(rdt_views(full, floors, doppler_pool)),
        lambda: as_served(rdt_views(pooled, floors, doppler_pool=1, channels_last=True)),
    )
    a, b = (w() for w in ways)
    assert all(torch.equal(x, y) for x, y in zip(a, b, strict=True))  # the same numbers
    ms: tuple[list[float], list[float]] = ([], [])
    for _ in range(reps):
        for way, out in zip(ways, ms, strict=True):
            t0 = time.perf_counter()
            way()
            out.append((time.perf_counter() - t0) * 1e3)
    return float(np.median(ms[0])), float(np.median(ms[1]))


def step_times(perceiver: Perceiver, proc: FrameProcessor, frames: list) -> tuple[np.ndarray, np.ndarray]:
    """DSP and perceiver milliseconds per frame (the first 5 frames, warm-up, left out)."""
    dsp_ms, model_ms = [], []
    for i, f in enumerate(frames):
        t0 = time.perf_counter()
        res = proc(f)
        t1 = time.perf_counter()
        perceiver.step(res.rd_db, res.cloud.points, res.cloud.valid, i * 0.1)
        t2 = time.perf_counter()
        dsp_ms.append((t1 - t0) * 1e3)
        model_ms.append((t2 - t1) * 1e3)
    return np.array(dsp_ms[5:]), np.array(model_ms[5:])


if __name__ == "__main__":
    main()
