"""`mmhri sim perceive`: simulate a capture, read it back as a real one, perceive with the shipped model."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import numpy as np
import typer
from rich.table import Table

from mmhri.commands._common import out, progress
from mmhri.labels import ACTIONS


def perceive(result) -> list:
    """Run the shipped DRP + MSSM checkpoint frame by frame over a processed capture."""
    from mmhri.perception.checkpoint import load_checkpoint, shipped_checkpoint
    from mmhri.perception.streaming import Perceiver

    model, _ = load_checkpoint(shipped_checkpoint())
    perceiver = Perceiver(model, *result.rd.shape[1:])
    return [
        perceiver.step(
            result.rd[i],
            result.points[i],
            result.points_valid[i],
            float(result.timestamp_s[i]),
            bool(result.frame_complete[i]),
        )
        for i in range(result.rd.shape[0])
    ]


DEMO_SCRIPT = "static:1.5,azimuth_wave:2.5,static:1,radial_wave:2.5,body_move:2:approach"


def perceive_capture(
    out_dir: Annotated[Path, typer.Option("-o", "--out-dir", help="where the capture, arrays and figures go")] = Path(
        "perceive-out"
    ),
    scene: Annotated[str, typer.Option(help="scene preset or file")] = "office-curtain",
    seed: Annotated[int, typer.Option(help="seed")] = 0,
    script: Annotated[str, typer.Option(help="the person's actions")] = DEMO_SCRIPT,
) -> None:
    """Simulate a person behind a curtain, record it, process it as a real capture, perceive them
    with the shipped model."""
    from mmhri.dsp.pipeline import FrameProcessor, process_frames
    from mmhri.io_utils import check_writable_dir
    from mmhri.perception.checkpoint import shipped_checkpoint, trained_dsp_options
    from mmhri.radar.cfg import load_cfg
    from mmhri.radar.dca1000 import open_capture
    from mmhri.radar.profiles import load_profile
    from mmhri.sim.capture import parse_script, scripted_episode, simulate_capture
    from mmhri.sim.scene import load_scene
    from mmhri.sim.simulator import SceneSimulator
    from mmhri.viz.radar_plots import save_frame_figures

    check_writable_dir(out_dir)
    sc = load_scene(scene)
    cfg = load_profile()
    episode, surface = scripted_episode(scene, parse_script(script), seed, subject="D01")
    n = int(round(episode.duration_s / cfg.frame_period_s))
    with progress() as bar:
        task = bar.add_task(f"simulating {scene}", total=n)
        cfg_path, bin_path, labels_path = simulate_capture(
            SceneSimulator(cfg, sc, seed=seed), episode, surface, n, out_dir, on_frame=lambda: bar.advance(task)
        )
    radar = load_cfg(cfg_path)
    with open_capture(bin_path, radar) as cap, progress() as bar:
        task = bar.add_task("processing capture", total=cap.n_frames)
        result = process_frames(
            FrameProcessor.from_options(radar, trained_dsp_options(shipped_checkpoint())),  # the model's DSP
            cap.iter_frames(),
            cap.n_frames,
            cap.frame_complete,
            on_frame=lambda i: bar.advance(task),
        )
    arrays = result.as_arrays()
    arrays["frame_period_s"] = np.asarray(radar.frame_period_s, np.float64)
    np.savez(out_dir / "processed.npz", allow_pickle=False, **arrays)
    labels = np.load(labels_path)
    states = perceive(result)
    figures = []
    for i in sorted(
        {int(np.flatnonzero(labels["action"] == a)[-1]) for a in range(4) if (labels["action"] == a).any()}
    ):
        figures += save_frame_figures(arrays, i, out_dir, radar.frame_period_s)

    t = Table(title=f"mmHRI demo: a simulated person in '{scene}' ({sc.description}), seen through the DSP")
    for col in (
        "t (s)",
        "true action",
        "perceived action",
        "p_active",
        "valid points",
        "true root x, y (m)",
        "perceived root x, y (m)",
    ):
        t.add_column(col)
    for i in range(0, n, 5):
        v = result.points_valid[i]
        root = labels["root_m"][i]
        s = states[i]
        t.add_row(
            f"{i / 10:.1f}",
            ACTIONS[labels["action"][i]],
            ACTIONS[s.action] + ("" if s.valid else " (low confidence)"),
            f"{s.p_active:.2f}",
            str(int(v.sum())),
            f"{root[0]:+.2f}, {root[1]:.2f}",
            f"{s.root_m[0]:+.2f}, {s.root_m[1]:.2f}",
        )
    out.print(t)
    acc = np.mean([s.action == a for s, a in zip(states, labels["action"], strict=False)])
    out.print(
        f"shipped DRP + MSSM model: {acc:.0%} of the {n} frames classified as labelled (this scene, this person, seed "
        f"{seed})"
    )
    out.print(
        f"capture: {cfg_path}, {bin_path}, {labels_path}\narrays:  {out_dir / 'processed.npz'}\nfigures: "
        f"{out_dir}/*.png ({len(figures)})"
    )
