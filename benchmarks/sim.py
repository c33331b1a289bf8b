"""Simulator throughput: frames/s for the reference profile with a person in a full scene.

Measures, in one run, single thread:
- the whole frame (person + curtain + arms + ghosts + static scene + noise + ADC) through
  `SceneSimulator.frame`;
- the whole frame again with the engine's direct product in place of its NUFFT (the baseline of
  the NUFFT speed-up, same process);
- the synthesis step alone (`SynthesisEngine.synthesize`) on that frame's scatterers, NUFFT and
  direct, against a naive loop that adds the exact radar-data-model term of one scatterer at a
  time (per chirp, per sample, per channel), timed on a subset and scaled to the same count.

    python benchmarks/sim.py [--frames 30] [--scene office-curtain] [--seed 0]
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402

from mmhri.constants import SPEED_OF_LIGHT_MPS  # noqa: E402
from mmhri.radar.profiles import load_profile  # noqa: E402
from mmhri.sim.engine import SynthesisEngine  # noqa: E402
from mmhri.sim.episodes import EpisodeSpec, build_episode  # noqa: E402
from mmhri.sim.scene import load_scene  # noqa: E402
from mmhri.sim.simulator import SceneSimulator  # noqa: E402


def naive_synthesis(cfg, q: np.ndarray, amp: np.ndarray) -> np.ndarray:
    """One scatterer at a time, the full phase of the radar data model for every sample."""
    loops, n_tx, n_rx, n = cfg.frame_shape
    va = cfg.virtual_array
    out = np.zeros((loops, n_tx, n_rx, n), dtype=np.complex128)
    t = np.arange(loops)[:, None] * cfg.loop_period_s + np.arange(n_tx)[None, :] * cfg.chirp_period_s
    samples = np.arange(n)
    beta = 2 * cfg.profile.slope_hz_per_s / SPEED_OF_LIGHT_MPS / cfg.profile.sample_rate_hz
    for p in range(len(q)):
        pos = q[p, 0] + q[p, 1] * t[..., None] + q[p, 2] * t[..., None] ** 2  # [loops, tx, 3]
        r = np.linalg.norm(pos, axis=-1)
        u, w = pos[..., 0] / r, pos[..., 2] / r
        for tx in range(n_tx):
            for rx in range(n_rx):
                v = tx * n_rx + rx
                phase = (
                    2 * np.pi * beta * r[:, tx, None] * samples
                    + 4 * np.pi / cfg.wavelength_m * r[:, tx, None]
                    + np.pi * (va.a_x[v] * u[:, tx, None] - va.a_z[v] * w[:, tx, None])
                )
                out[:, tx, rx, :] += amp[p] * np.exp(1j * phase)
    return out.astype(np.complex64)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--frames", type=int, default=30)
    ap.add_argument("--scene", default="office-curtain")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    cfg = load_profile()
    scene = load_scene(args.scene)
    spec = EpisodeSpec("bench", "bench", args.scene, "S01", 1, seed=args.seed, duration_s=args.frames / 10)
    episode, surface = build_episode(spec)

    def whole_frames_per_s(method: str) -> float:
        sim = SceneSimulator(cfg, scene, seed=args.seed)
        sim.engine = SynthesisEngine(cfg, sim.engine.blocks, method=method)
        sim.frame(episode, surface, 0)  # warm up
        t0 = time.perf_counter()
        for f in range(args.frames):
            sim.frame(episode, surface, f)
        return args.frames / (time.perf_counter() - t0)

    direct_fps = whole_frames_per_s("direct")
    full_fps = whole_frames_per_s("nufft")
    sim = SceneSimulator(cfg, scene, seed=args.seed)

    # the scatterers of one frame, as the simulator would synthesise them
    captured = {}

    class Capturing(SynthesisEngine):
        def synthesize(self, q: np.ndarray, amplitudes: np.ndarray, channel_gain=None) -> np.ndarray:
            captured["q"], captured["a"] = q, amplitudes
            return super().synthesize(q, amplitudes, channel_gain)

    sim.engine = Capturing(cfg, sim.engine.blocks)
    sim.frame(episode, surface, 5)
    q, a = captured["q"], captured["a"]
    engine_synth = SynthesisEngine(cfg, sim.engine.blocks).synthesize
    reps = 5
    t0 = time.perf_counter()
    for _ in range(reps):
        engine_synth(q, a)
    fast_s = (time.perf_counter() - t0) / reps
    direct = SynthesisEngine(cfg, sim.engine.blocks, method="direct")
    t0 = time.perf_counter()
    for _ in range(reps):
        direct.synthesize(q, a)
    direct_s = (time.perf_counter() - t0) / reps
    nufft_err = np.linalg.norm(engine_synth(q, a) - direct.synthesize(q, a)) / np.linalg.norm(direct.synthesize(q, a))
    n_naive = min(10, len(q))
    t0 = time.perf_counter()
    naive = naive_synthesis(cfg, q[:n_naive], a[:n_naive])
    naive_s = (time.perf_counter() - t0) / n_naive * len(q)
    err = np.linalg.norm(engine_synth(q[:n_naive], a[:n_naive]) - naive) / np.linalg.norm(naive)
    print(
        f"profile {cfg.n_loops} loops x {cfg.n_tx} TX x {cfg.n_rx} RX x {cfg.n_samples} samples; scene {args.scene}; "
        f"{len(q)} scatterers/paths in frame 5"
    )
    print(f"load average {' '.join(f'{x:.2f}' for x in os.getloadavg())} on {os.cpu_count()} cores, one thread")
    print(f"whole simulated frame (person, curtain, arms, ghosts, noise, ADC): {full_fps:7.1f} frames/s")
    print(f"  the same with the direct product                             : {direct_fps:7.1f} frames/s")
    print(f"  ratio                                                        : {full_fps / direct_fps:7.2f}x")
    print(f"synthesis engine (NUFFT)                                       : {1 / fast_s:7.1f} frames/s")
    print(
        f"synthesis engine (direct product)                              : {1 / direct_s:7.1f} frames/s   "
        f"(NUFFT within {nufft_err:.1e} of it)"
    )
    print(f"naive per-scatterer loop (timed on {n_naive}, scaled to {len(q)})          : {1 / naive_s:7.2f} frames/s")
    print(
        f"ratio engine / naive                                           : {naive_s / fast_s:7.1f}x   (relative "
        f"difference of the two signals: {err:.3%})"
    )


if __name__ == "__main__":
    main()
