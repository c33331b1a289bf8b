"""Figures of processed radar data: RD map, range-time and Doppler-time views, point cloud.

Matplotlib with the Agg backend (files only, no screen needed).
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from mmhri.dsp.rdt import RDT_FRAMES, pooled_views  # noqa: E402


def _extent(x: np.ndarray) -> tuple[float, float]:
    step = float(x[1] - x[0]) if x.size > 1 else 1.0
    return float(x[0]) - step / 2, float(x[-1]) + step / 2


def plot_rd_map(rd_db: np.ndarray, range_m: np.ndarray, velocity_mps: np.ndarray, path: Path, title: str = "") -> Path:
    """rd_db [range, doppler] as an image: velocity across, range up."""
    fig, ax = plt.subplots(figsize=(6, 5))
    im = ax.imshow(
        rd_db, origin="lower", aspect="auto", cmap="viridis", extent=(*_extent(velocity_mps), *_extent(range_m))
    )
    ax.set_xlabel("radial velocity (m/s, + away)")
    ax.set_ylabel("range (m)")
    ax.set_title(title or "range-Doppler map")
    fig.colorbar(im, ax=ax, label="mean |X| over channels (dB)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_time_views(
    rdt: np.ndarray, range_m: np.ndarray, velocity_mps: np.ndarray, frame_period_s: float, path: Path
) -> Path:
    """The pooled Range-Time and Doppler-Time views of an RDT window [time, range, doppler]."""
    rt, dt = pooled_views(rdt)
    t = (np.arange(rdt.shape[0]) - rdt.shape[0] + 1) * frame_period_s
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.5))
    for ax, img, y, label, name in (
        (axes[0], rt, range_m, "range (m)", "Range-Time (max over Doppler)"),
        (axes[1], dt, velocity_mps, "radial velocity (m/s)", "Doppler-Time (max over range)"),
    ):
        im = ax.imshow(img, origin="lower", aspect="auto", cmap="magma", extent=(*_extent(t), *_extent(y)))
        ax.set_xlabel("time (s, 0 = this frame)")
        ax.set_ylabel(label)
        ax.set_title(name)
        fig.colorbar(im, ax=ax, label="dB")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_point_cloud(points: np.ndarray, valid: np.ndarray, path: Path, title: str = "") -> Path:
    """points [K, 5] (x, y, z, v, energy): top view (x-y) and front view (x-z), coloured by velocity."""
    p = points[valid]
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.8))
    vmax = max(float(np.abs(p[:, 3]).max()) if p.size else 1.0, 0.1)
    for ax, (i, j), names in (
        (axes[0], (0, 1), ("x (m, right)", "y (m, boresight)")),
        (axes[1], (0, 2), ("x (m, right)", "z (m, up)")),
    ):
        sc = ax.scatter(
            p[:, i],
            p[:, j],
            c=p[:, 3],
            cmap="coolwarm",
            vmin=-vmax,
            vmax=vmax,
            s=8 + 30 * (p[:, 4] - p[:, 4].min()) / (np.ptp(p[:, 4]) + 1e-6) if p.size else 10,
        )
        ax.scatter([0], [0], marker="^", c="k", s=60, label="radar")
        ax.set_xlabel(names[0])
        ax.set_ylabel(names[1])
        ax.set_aspect("equal", adjustable="datalim")
        ax.grid(alpha=0.3)
    fig.colorbar(sc, ax=axes, label="radial velocity (m/s)")
    axes[0].legend(loc="upper right")
    fig.suptitle(title or f"point cloud ({int(valid.sum())} valid points)")
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def save_frame_figures(arrays: dict, frame: int, out_dir: Path, frame_period_s: float = 0.1) -> list[Path]:
    """The three figures of one frame of a processed capture (`mmhri radar process` arrays)."""
    rd = arrays["rd"]
    start = max(0, frame - RDT_FRAMES + 1)
    return [
        plot_rd_map(
            rd[frame],
            arrays["range_m"],
            arrays["velocity_mps"],
            out_dir / f"rd_frame{frame:05d}.png",
            f"range-Doppler map, frame {frame}",
        ),
        plot_time_views(
            rd[start : frame + 1],
            arrays["range_m"],
            arrays["velocity_mps"],
            frame_period_s,
            out_dir / f"rt_dt_frame{frame:05d}.png",
        ),
        plot_point_cloud(
            arrays["points"][frame],
            arrays["points_valid"][frame],
            out_dir / f"points_frame{frame:05d}.png",
            f"point cloud, frame {frame} ({int(arrays['points_valid'][frame].sum())} valid points)",
        ),
    ]
