"""DSP throughput: RD map + point cloud frames/s, single thread, reference profile.

Compares mmHRI's `FrameProcessor` with a straightforward per-frame numpy implementation written
the way public radar scripts do it (loops over channels and detected points, np.apply_along_axis),
on the same frames, in the same process, and prints both and the ratio. Then streams a large
capture file through the reader + DSP in a child process and reports its peak resident memory.

    python benchmarks/dsp.py [--frames 40] [--big-file-gb 1.0]

Frames come from the scene simulator (office-curtain, episode seed 0).
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("MKL_NUM_THREADS", "1")

import argparse  # noqa: E402
import resource  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

from mmhri.dsp.pipeline import FrameProcessor  # noqa: E402
from mmhri.radar.profiles import load_profile  # noqa: E402
from mmhri.sim.episodes import EpisodeSpec, build_episode  # noqa: E402
from mmhri.sim.scene import load_scene  # noqa: E402
from mmhri.sim.simulator import SceneSimulator  # noqa: E402


def naive_frame(frame: np.ndarray, cfg, range_min_m=0.5, range_max_m=5.0, top_k=128, threshold_db=12.0):
    """The per-frame chain as public scripts write it (the baseline; same outputs in spirit)."""
    loops, n_tx, n_rx, n_samples = frame.shape
    range_m = np.arange(n_samples) * cfg.range_resolution_m
    keep = np.where((range_m >= range_min_m) & (range_m <= range_max_m))[0]
    win_r = np.hanning(n_samples)
    win_d = np.hanning(loops)
    rd_sum = np.zeros((len(keep), loops))
    cube = np.zeros((loops, n_tx * n_rx, len(keep)), dtype=complex)
    for tx in range(n_tx):
        for rx in range(n_rx):
            ch = frame[:, tx, rx, :]
            rp = np.apply_along_axis(lambda c: np.fft.fft(c * win_r), 1, ch)[:, keep]
            rp = rp - rp.mean(axis=0)
            dop = np.apply_along_axis(lambda c: np.fft.fftshift(np.fft.fft(c * win_d)), 0, rp)
            cube[:, tx * n_rx + rx, :] = dop
            rd_sum += np.abs(dop).T
    rd_db = 20 * np.log10(rd_sum / (n_tx * n_rx) + 1e-6)
    floor = np.median(rd_db)
    order = np.argsort(rd_db.ravel())[::-1][:top_k]
    va = cfg.virtual_array
    vel = cfg.velocity_axis_mps()
    points = []
    for idx in order:
        r, d = np.unravel_index(idx, rd_db.shape)
        if rd_db[r, d] < floor + threshold_db:
            continue
        snap = cube[d, :, r].copy()
        for ch in range(n_tx * n_rx):
            slot = ch // n_rx
            snap[ch] *= np.exp(-1j * 4 * np.pi / cfg.wavelength_m * vel[d] * slot * cfg.chirp_period_s)
        az = np.zeros(64, dtype=complex)
        el = np.zeros(64, dtype=complex)
        for ch in range(n_tx * n_rx):
            if va.a_z[ch] == 0:
                az[va.a_x[ch]] = snap[ch]
            else:
                el[va.a_x[ch]] = snap[ch]
        az_fft = np.fft.fft(az)
        el_fft = np.fft.fft(el)
        k = np.argmax(np.abs(az_fft))
        u = 2 * k / 64 if k < 32 else 2 * k / 64 - 2
        w = np.angle(az_fft[k] * np.conj(el_fft[k])) / np.pi
        if u * u + w * w > 1:
            continue
        rng = range_m[keep][r]
        points.append([rng * u, rng * np.sqrt(1 - u * u - w * w), rng * w, vel[d], rd_db[r, d]])
    return rd_db, np.array(points)


def frames_per_second(fn, frames, repeat=2) -> float:
    best = float("inf")
    for _ in range(repeat):
        t0 = time.perf_counter()
        for f in frames:
            fn(f)
        best = min(best, time.perf_counter() - t0)
    return len(frames) / best


def stream_child(path: str, gb: float) -> None:
    """Child process: stream the capture through reader + DSP; print frames and peak RSS."""
    from mmhri.radar.dca1000 import Dca1000File

    cfg = load_profile()
    proc = FrameProcessor(cfg)
    t0 = time.perf_counter()
    with Dca1000File(path, cfg) as cap:
        n = 0
        for frame in cap.iter_frames():
            proc(frame)
            n += 1
    dt = time.perf_counter() - t0
    rss_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print(f"{n} {dt:.3f} {rss_mb:.1f}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--frames", type=int, default=40)
    ap.add_argument("--big-file-gb", type=float, default=1.0, help="size of the streamed capture (0 to skip)")
    ap.add_argument("--stream-child", nargs=2, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.stream_child:
        stream_child(args.stream_child[0], float(args.stream_child[1]))
        return

    cfg = load_profile()
    print(f"profile: {cfg.n_loops} loops x {cfg.n_tx} TX x {cfg.n_rx} RX x {cfg.n_samples} samples, single thread")
    spec = EpisodeSpec("bench", "bench", "office-curtain", "S01", 1, seed=0, duration_s=args.frames / 10)
    episode, surface = build_episode(spec)
    frames = [
        f for f, _ in SceneSimulator(cfg, load_scene("office-curtain"), seed=0).run(episode, surface, args.frames)
    ]
    proc = FrameProcessor(cfg)
    naive_n = max(4, args.frames // 4)
    fast = frames_per_second(proc, frames, repeat=3)
    naive = frames_per_second(lambda f: naive_frame(f, cfg), frames[:naive_n], repeat=3)
    n_pts = [int(proc(f).cloud.valid.sum()) for f in frames[:naive_n]]
    n_naive = [len(naive_frame(f, cfg)[1]) for f in frames[:naive_n]]
    print(
        f"mmhri FrameProcessor : {fast:8.1f} frames/s  ({fast * cfg.frame_period_s:.1f}x real time at "
        f"{1 / cfg.frame_period_s:g} Hz)"
    )
    print(f"straightforward numpy: {naive:8.1f} frames/s")
    print(f"ratio                : {fast / naive:8.1f}x")
    print(f"valid points per frame (first {naive_n} frames): mmhri {n_pts}, straightforward {n_naive}")

    if args.big_file_gb > 0:
        n_big = int(args.big_file_gb * 2**30 // cfg.bytes_per_frame)
        with tempfile.TemporaryDirectory(dir=os.environ.get("MMHRI_BENCH_TMP")) as tmp:
            path = Path(tmp) / "big.bin"
            words = np.random.default_rng(0).integers(-2000, 2000, size=cfg.bytes_per_frame // 2, dtype=np.int16)
            with open(path, "wb") as f:
                for _ in range(n_big):
                    words.tofile(f)
            size_gb = path.stat().st_size / 2**30
            res = subprocess.run(
                [sys.executable, __file__, "--stream-child", str(path), str(size_gb)],
                capture_output=True,
                text=True,
                check=True,
            )
            n, dt, rss = res.stdout.split()
            print(
                f"streamed {size_gb:.2f} GiB capture ({n} frames) through reader + DSP: {int(n) / float(dt):.1f} "
                f"frames/s, peak RSS {float(rss):.0f} MB"
            )


if __name__ == "__main__":
    main()
