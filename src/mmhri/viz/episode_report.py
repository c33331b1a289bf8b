"""One PNG report of a closed-loop episode: radar views at a key frame, the point cloud with the
estimated skeleton and root, and the timeline (person's action, perceived action, robot stage)."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from mmhri.dsp.rdt import pooled_views  # noqa: E402
from mmhri.labels import ACTIONS, BONES  # noqa: E402
from mmhri.reasoning.stage import STAGES  # noqa: E402


def episode_report(
    path: Path,
    t_s: np.ndarray,
    true_action: np.ndarray,
    perceived: np.ndarray,
    stage: list[str],
    distance_m: np.ndarray,
    safety_m: float,
    rdt: np.ndarray,
    range_m: np.ndarray,
    velocity_mps: np.ndarray,
    points: np.ndarray,
    valid: np.ndarray,
    joints_est: np.ndarray | None,
    root_est: np.ndarray | None,
    joints_true: np.ndarray | None,
    key_t_s: float,
    title: str,
) -> Path:
    fig = plt.figure(figsize=(14, 9))
    gs = fig.add_gridspec(2, 3, height_ratios=[1, 1])
    ax = fig.add_subplot(gs[0, 0])
    ext_v = (velocity_mps[0], velocity_mps[-1])
    ax.imshow(rdt[-1], origin="lower", aspect="auto", cmap="viridis", extent=(*ext_v, range_m[0], range_m[-1]))
    ax.set(title=f"RD map at t = {key_t_s:.1f} s", xlabel="radial velocity (m/s)", ylabel="range (m)")
    rt, dt = pooled_views(rdt)
    tt = (np.arange(rdt.shape[0]) - rdt.shape[0] + 1) * 0.1 + key_t_s
    ax = fig.add_subplot(gs[0, 1])
    ax.imshow(rt.T, origin="lower", aspect="auto", cmap="magma", extent=(tt[0], tt[-1], range_m[0], range_m[-1]))
    ax.set(title="Range-Time view (2 s)", xlabel="t (s)", ylabel="range (m)")
    ax = fig.add_subplot(gs[0, 2])
    ax.imshow(dt.T, origin="lower", aspect="auto", cmap="magma", extent=(tt[0], tt[-1], *ext_v))
    ax.set(title="Doppler-Time view (2 s)", xlabel="t (s)", ylabel="radial velocity (m/s)")
    ax = fig.add_subplot(gs[1, 0])
    p = points[valid]
    sc = ax.scatter(p[:, 0], p[:, 1], c=p[:, 4], s=10, cmap="viridis", label="radar points (4 frames)")
    fig.colorbar(sc, ax=ax, label="energy (dB)")
    if joints_true is not None:
        for a, b in BONES:
            ax.plot(joints_true[[a, b], 0], joints_true[[a, b], 1], color="0.6", lw=2)
    if joints_est is not None:
        for a, b in BONES:
            ax.plot(joints_est[[a, b], 0], joints_est[[a, b], 1], color="tab:red", lw=2)
        ax.plot([], [], color="tab:red", label="estimated skeleton")
        ax.plot([], [], color="0.6", label="true skeleton")
    if root_est is not None:
        ax.plot(root_est[0], root_est[1], "r*", ms=14, label="estimated root")
    ax.set(
        title="point cloud (top view, radar frame)",
        xlabel="x (m, robot's right +)",
        ylabel="y (m, ahead)",
        xlim=(-1.5, 1.5),
        ylim=(0, 4),
    )
    ax.legend(loc="upper left", fontsize=7)
    ax = fig.add_subplot(gs[1, 1:])
    ax.step(t_s, true_action, where="post", color="0.4", lw=2, label="person's action (truth)")
    ax.step(
        t_s,
        np.where(perceived < 0, np.nan, perceived) + 0.08,
        where="post",
        color="tab:blue",
        label="perceived action (radar)",
    )
    ax.set_yticks(range(len(ACTIONS)), [a.replace("_", " ") for a in ACTIONS])
    ax.set_xlabel("t (s)")
    ax2 = ax.twinx()
    codes = np.array([STAGES.index(s) for s in stage])
    ax2.step(t_s, codes + 4.5, where="post", color="tab:green", lw=2, label="robot stage")
    ax2.set_yticks(np.arange(len(STAGES)) + 4.5, STAGES)
    ax2.set_ylim(-0.5, 10)
    ax.set_ylim(-0.5, 10)
    close = distance_m < safety_m
    for t0, t1 in _runs(t_s, close):
        ax.axvspan(t0, t1, color="tab:red", alpha=0.12)
    ax.axvline(key_t_s, color="k", ls=":", lw=1)
    ax.set_title(f"timeline (red: person inside the {safety_m:.1f} m safety distance; dotted: the frame above)")
    h1, l1 = ax.get_legend_handles_labels()
    h2, l2 = ax2.get_legend_handles_labels()
    ax.legend(h1 + h2, l1 + l2, loc="upper left", fontsize=8)
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path


def _runs(t: np.ndarray, mask: np.ndarray) -> list[tuple[float, float]]:
    out, start = [], None
    for i, m in enumerate(mask):
        if m and start is None:
            start = t[i]
        if not m and start is not None:
            out.append((start, t[i]))
            start = None
    if start is not None:
        out.append((start, t[-1]))
    return out
