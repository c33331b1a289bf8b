"""Realism report of a dataset: the numbers a radar engineer checks before trusting simulated data.

- points per frame, all and on the person (within 0.7 m of the labelled root horizontally), by
  split and by action, against the real-radar anchor (TI 3TX/4RX gesture recordings at 1.2–4.8 m:
  median ≈ 20, 5–95 % ≈ 1–64) and, when given, real RadHAR clouds;
- link budget through the DSP: SNR of a torso and a hand at 1–4 m, with and without a curtain;
- the Doppler range of each action (velocities of on-person points);
- what the curtain does (on-person point counts and energies, clear vs curtain splits);
- where ghosts appear (points outside the room's walls or below its floor);
- figures: RT and DT maps and point clouds of each action side by side.
"""

from __future__ import annotations

import json
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from mmhri.data.format import Dataset  # noqa: E402
from mmhri.dsp.pipeline import FrameProcessor  # noqa: E402
from mmhri.dsp.rdt import pooled_views  # noqa: E402
from mmhri.radar.cfg import parse_cfg_text  # noqa: E402
from mmhri.sim.body import BodyShape, SurfaceModel, pose_surface  # noqa: E402
from mmhri.sim.engine import SynthesisEngine, quadratic_fit  # noqa: E402
from mmhri.sim.fmcw import add_noise, quantize_adc  # noqa: E402
from mmhri.sim.frontend import FrontEnd  # noqa: E402
from mmhri.sim.motion import Episode, Segment, Subject  # noqa: E402
from mmhri.sim.scene import SceneError, load_scene  # noqa: E402

ANCHOR = {"median": 20, "p5": 1, "p95": 64}
PERSON_RADIUS_M = 0.7


def _pct(x) -> dict:
    x = np.asarray(x, float)
    if x.size == 0:
        return {"n": 0}
    return {
        "n": int(x.size),
        "median": float(np.median(x)),
        "p5": float(np.percentile(x, 5)),
        "p95": float(np.percentile(x, 95)),
        "mean": float(x.mean()),
    }


def on_person(points: np.ndarray, valid: np.ndarray, root: np.ndarray) -> np.ndarray:
    """Mask [frames, K] of valid points within PERSON_RADIUS_M of the root (horizontally)."""
    d = np.hypot(points[..., 0] - root[:, None, 0], points[..., 1] - root[:, None, 1])
    return valid & (d < PERSON_RADIUS_M)


def dataset_stats(ds: Dataset, max_episodes_per_split: int = 8) -> dict:
    out: dict = {"splits": {}, "actions": {}, "ghosts": {}}
    per_action_counts = {a: [] for a in range(len(ds.classes))}
    per_action_v = {a: [] for a in range(len(ds.classes))}
    ghost_pts: dict[str, list] = {}
    for split, ids in sorted(ds.splits.items()):
        counts_all, counts_person, energy_person, empty = [], [], [], 0
        for ep in ids[:max_episodes_per_split]:
            a = ds.load(ep, ("points", "points_valid", "action", "root_m"))
            mask = on_person(a["points"], a["points_valid"], a["root_m"])
            counts_all += a["points_valid"].sum(1).tolist()
            counts_person += mask.sum(1).tolist()
            empty += int((mask.sum(1) == 0).sum())
            energy_person += a["points"][..., 4][mask].tolist()
            for act in range(len(ds.classes)):
                sel = a["action"] == act
                per_action_counts[act] += mask[sel].sum(1).tolist()
                per_action_v[act] += a["points"][sel][..., 3][mask[sel]].tolist()
            scene = ds.meta(ep).get("scene", "")
            ghost_pts.setdefault(scene, []).append(a["points"][a["points_valid"]])
        out["splits"][split] = {
            "points_per_frame": _pct(counts_all),
            "person_points_per_frame": _pct(counts_person),
            "frames_without_person_points": empty / max(len(counts_person), 1),
            "person_point_energy_db": _pct(energy_person),
        }
    for act in per_action_counts:
        v = np.asarray(per_action_v[act])
        out["actions"][ds.classes[act]] = {
            "person_points_per_frame": _pct(per_action_counts[act]),
            "velocity_mps": _pct(v),
            "speed_mps": _pct(np.abs(v)),
        }
    for scene, pts in ghost_pts.items():
        try:
            sc = load_scene(scene)
        except SceneError:
            continue
        p = np.concatenate(pts)
        h = sc.radar.height_m
        outside = (p[:, 0] < sc.room.x_m[0]) | (p[:, 0] > sc.room.x_m[1]) | (p[:, 1] > sc.room.y_m[1]) | (p[:, 2] < -h)
        out["ghosts"][scene] = {
            "points": int(len(p)),
            "outside_room_share": float(outside.mean()),
            "below_floor_share": float((p[:, 2] < -h).mean()),
            "beyond_walls_share": float(
                ((p[:, 0] < sc.room.x_m[0]) | (p[:, 0] > sc.room.x_m[1]) | (p[:, 1] > sc.room.y_m[1])).mean()
            ),
        }
    out["_ghost_points"] = {s: np.concatenate(p) for s, p in ghost_pts.items()}
    return out


def link_budget(cfg_text: str, losses_db=(0.0, 5.0), ranges_m=(1.0, 2.0, 3.0, 4.0), seed: int = 0) -> dict:
    """SNR (peak RD cell minus noise floor, dB) of a torso and a hand through the DSP.

    RCS from the body model (1.72 m subject facing the radar); the torso sways at 2 cm/s, the hand
    moves at 1 m/s; `losses_db` are one-pass curtain losses (applied twice).
    """
    cfg = parse_cfg_text(cfg_text)
    fe = FrontEnd()
    eng = SynthesisEngine(cfg)
    proc = FrameProcessor(cfg)
    subj = Subject("link", BodyShape())
    surf_model = SurfaceModel.build(subj.shape, np.random.default_rng(seed))
    joints, fwd = Episode(subj, [Segment(0, 1.0)], (0.0, 2.0), -1.1).pose(0.5)
    posed = pose_surface(surf_model, joints, fwd)
    rcs = {"torso": float(posed.segment_rcs_m2[1]), "hand": float(posed.segment_rcs_m2[7])}
    rng = np.random.default_rng(seed)
    out = {"rcs_m2": rcs, "snr_db": {}}
    for part, speed in (("torso", 0.02), ("hand", 1.0)):
        for loss in losses_db:
            row = []
            for r in ranges_m:
                d = np.array([0.0, 1.0, 0.0])
                p0 = d * r
                q = quadratic_fit(
                    p0[None],
                    (p0 + d * speed * eng.active_s / 2)[None],
                    (p0 + d * speed * eng.active_s)[None],
                    eng.active_s,
                )
                amp = fe.amplitude_counts(cfg, np.array([rcs[part]]), np.array([r]), np.array([r]), d[None]) * 10 ** (
                    -2 * loss / 20
                )
                frame = quantize_adc(add_noise(eng.synthesize(q, amp), fe.noise_std_counts(cfg), rng))
                _, rd = proc.rd.process(frame)
                near = np.abs(proc.rd.range_m - r) < 0.1
                row.append(float(rd[near].max() - proc.pc.noise_floor_db(rd)))
            out["snr_db"][f"{part}, curtain {loss:g} dB"] = dict(zip([f"{r:g} m" for r in ranges_m], row, strict=False))
    return out


def radhar_stats(root: Path, files_per_class: int = 2) -> dict:
    from mmhri.data.radhar import RADHAR_CLASSES, list_files, read_frames

    counts = []
    taken = {c: 0 for c in range(len(RADHAR_CLASSES))}
    for f, c in list_files(root, "Test"):
        if taken[c] < files_per_class:
            counts += [len(fr) for fr in read_frames(f)]
            taken[c] += 1
    return {"points_per_frame": _pct(counts), "files": sum(taken.values())}


def action_figure(ds: Dataset, path: Path) -> Path:
    """RT map, DT map and point cloud (top view) of a 2 s window of each action, side by side."""
    examples = {}
    range_m = np.asarray(ds.manifest["range_m"])
    vel = np.asarray(ds.manifest["velocity_mps"])
    for ep in ds.episodes():
        a = ds.load(ep)
        if "rd" not in a:
            continue
        for act in range(len(ds.classes)):
            if act in examples:
                continue
            same = a["action"] == act
            run = np.convolve(same, np.ones(20), "valid") == 20
            if run.any():
                end = int(np.flatnonzero(run)[len(np.flatnonzero(run)) // 2]) + 19
                examples[act] = (
                    a["rd"][end - 19 : end + 1],
                    a["points"][end],
                    a["points_valid"][end],
                    a["root_m"][end],
                )
        if len(examples) == len(ds.classes):
            break
    n = len(ds.classes)
    fig, axes = plt.subplots(3, n, figsize=(4 * n, 10), squeeze=False)
    for act in range(n):
        ax_rt, ax_dt, ax_pc = axes[:, act]
        ax_rt.set_title(ds.classes[act])
        if act not in examples:
            ax_rt.text(0.5, 0.5, "no 2 s window", ha="center")
            continue
        rdt, pts, valid, root = examples[act]
        rt, dt = pooled_views(rdt)
        t = np.arange(-19, 1) * 0.1
        ax_rt.imshow(rt, origin="lower", aspect="auto", cmap="magma", extent=(t[0], t[-1], range_m[0], range_m[-1]))
        ax_dt.imshow(dt, origin="lower", aspect="auto", cmap="magma", extent=(t[0], t[-1], vel[0], vel[-1]))
        p = pts[valid]
        ax_pc.scatter(p[:, 0], p[:, 1], c=p[:, 3], cmap="coolwarm", vmin=-1.5, vmax=1.5, s=10)
        ax_pc.scatter([root[0]], [root[1]], marker="x", c="k", s=60, label="true root")
        ax_pc.set(xlim=(-2.5, 2.5), ylim=(0, 5), xlabel="x (m)", ylabel="y (m)")
        ax_rt.set(xlabel="time (s)", ylabel="range (m)")
        ax_dt.set(xlabel="time (s)", ylabel="velocity (m/s)")
    if examples:
        axes[2, min(examples)].legend(loc="upper left")
    fig.suptitle("Range-Time, Doppler-Time and point cloud (colour: radial velocity) of each action")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def counts_figure(stats: dict, radhar: dict | None, path: Path) -> Path:
    fig, ax = plt.subplots(figsize=(7, 4))
    names = list(stats["splits"])
    med = [stats["splits"][s]["person_points_per_frame"].get("median", 0) for s in names]
    lo = [stats["splits"][s]["person_points_per_frame"].get("p5", 0) for s in names]
    hi = [stats["splits"][s]["person_points_per_frame"].get("p95", 0) for s in names]
    x = np.arange(len(names))
    ax.errorbar(
        x,
        med,
        yerr=[np.subtract(med, lo), np.subtract(hi, med)],
        fmt="o",
        capsize=4,
        label="simulated, on the person (median, 5–95 %)",
    )
    ax.axhspan(ANCHOR["p5"], ANCHOR["p95"], color="g", alpha=0.1, label="real TI gesture data, 5–95 %")
    ax.axhline(ANCHOR["median"], color="g", ls="--", label="real TI gesture data, median")
    if radhar:
        ax.axhline(radhar["points_per_frame"]["median"], color="m", ls=":", label="RadHAR (real) median")
    ax.set_xticks(x, names, rotation=30, ha="right")
    ax.set_ylabel("valid points per frame")
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def ghost_figure(points_by_scene: dict, path: Path) -> Path | None:
    scenes = [s for s in points_by_scene if _try_scene(s)]
    if not scenes:
        return None
    fig, axes = plt.subplots(1, len(scenes), figsize=(5 * len(scenes), 5), squeeze=False)
    for ax, s in zip(axes[0], scenes, strict=False):
        sc = load_scene(s)
        p = points_by_scene[s]
        ax.scatter(p[:, 0], p[:, 1], s=1, alpha=0.2)
        r = sc.room
        ax.plot(
            [r.x_m[0], r.x_m[1], r.x_m[1], r.x_m[0], r.x_m[0]], [r.y_m[0], r.y_m[0], r.y_m[1], r.y_m[1], r.y_m[0]], "k-"
        )
        for c in sc.curtains:
            ax.plot(c.x_m, [c.y_m, c.y_m], "r-", lw=3, label="curtain")
        ax.set_title(f"{s}: all detections, top view")
        ax.set_aspect("equal")
        ax.set(xlabel="x (m)", ylabel="y (m)")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def _try_scene(name: str) -> bool:
    try:
        load_scene(name)
        return True
    except SceneError:
        return False


def write_report(ds: Dataset, out_dir: Path, radhar_root: Path | None = None) -> Path:
    stats = dataset_stats(ds)
    ghost_points = stats.pop("_ghost_points")
    budget = link_budget(ds.manifest["radar_cfg"]) if ds.manifest.get("radar_cfg") else None
    radhar = radhar_stats(radhar_root) if radhar_root else None
    figures = [
        action_figure(ds, out_dir / "actions.png"),
        counts_figure(stats, radhar, out_dir / "points_per_frame.png"),
    ]
    g = ghost_figure(ghost_points, out_dir / "ghosts.png")
    if g:
        figures.append(g)
    report = {
        "dataset": str(ds.root),
        "anchor_real_points_per_frame": ANCHOR,
        "stats": stats,
        "link_budget": budget,
        "radhar": radhar,
        "figures": [p.name for p in figures],
    }
    (out_dir / "report.json").write_text(json.dumps(report, indent=1))
    lines = [
        f"# Realism report: {ds.root}",
        "",
        "## Points per frame (valid points; on the person = within 0.7 m of the true root)",
        "",
        "| split | all: median (5–95 %) | on person: median (5–95 %) | frames with no person point | person point "
        "energy median (dB) |",
        "|---|---|---|---|---|",
    ]
    for s, v in stats["splits"].items():
        a, p = v["points_per_frame"], v["person_points_per_frame"]
        lines.append(
            f"| {s} | {a.get('median', 0):.0f} ({a.get('p5', 0):.0f}–{a.get('p95', 0):.0f}) | {p.get('median', 0):.0f} "
            f"({p.get('p5', 0):.0f}–{p.get('p95', 0):.0f}) | {v['frames_without_person_points']:.1%} | "
            f"{v['person_point_energy_db'].get('median', float('nan')):.1f} |"
        )
    lines += [
        "",
        f"Real anchor (TI 3TX/4RX gestures, 1.2–4.8 m): median {ANCHOR['median']}, 5–95 % "
        f"{ANCHOR['p5']}–{ANCHOR['p95']}.",
    ]
    if radhar:
        r = radhar["points_per_frame"]
        lines.append(
            f"RadHAR real clouds ({radhar['files']} test files): median {r['median']:.0f}, 5–95 % "
            f"{r['p5']:.0f}–{r['p95']:.0f}."
        )
    lines += [
        "",
        "## Doppler of each action (on-person points)",
        "",
        "| action | points/frame median | velocity 5–95 % (m/s) | speed median (m/s) | speed 95 % (m/s) |",
        "|---|---|---|---|---|",
    ]
    for act, v in stats["actions"].items():
        vel, spd = v["velocity_mps"], v["speed_mps"]
        if vel.get("n"):
            lines.append(
                f"| {act} | {v['person_points_per_frame']['median']:.0f} | {vel['p5']:+.2f} … {vel['p95']:+.2f} | "
                f"{spd['median']:.2f} | {spd['p95']:.2f} |"
            )
    if budget:
        lines += [
            "",
            "## Link budget through the DSP (SNR of the peak RD cell over the noise floor, dB)",
            "",
            f"RCS from the body model: torso {budget['rcs_m2']['torso']:.3f} m², hand {budget['rcs_m2']['hand']:.4f} "
            "m².",
            "",
            "| target | " + " | ".join(next(iter(budget["snr_db"].values())).keys()) + " |",
            "|---|" + "---|" * len(next(iter(budget["snr_db"].values()))),
        ]
        for k, row in budget["snr_db"].items():
            lines.append(f"| {k} | " + " | ".join(f"{x:.1f}" for x in row.values()) + " |")
    lines += [
        "",
        "## Ghosts (detections outside the room)",
        "",
        "| scene | points | outside the room | beyond walls | below the floor |",
        "|---|---|---|---|---|",
    ]
    for s, v in stats["ghosts"].items():
        lines.append(
            f"| {s} | {v['points']} | {v['outside_room_share']:.1%} | {v['beyond_walls_share']:.1%} | "
            f"{v['below_floor_share']:.1%} |"
        )
    lines += ["", "## Figures", ""] + [f"![{p.stem}]({p.name})" for p in figures]
    path = out_dir / "report.md"
    path.write_text("\n".join(lines) + "\n")
    return path
