"""`mmhri demo`: the main job — one closed-loop delivery episode on the embedded default.

The occluded office: a person behind the privacy curtain greets (azimuth wave), waits, steps
toward the robot, goes back, asks for the box back (radial wave). Each 100 ms the radar
simulator renders the scene with the robot's arms as they actually move; DSP + the shipped DRP
+ MSSM model give the human state; HTR writes the instruction; the policy (the scripted expert, or
`--policy learned`) carries it out.
Prints the timeline live; writes the radar frames as a DCA1000 capture, the timeline, and a PNG
report.
"""

from __future__ import annotations

import contextlib
import json
from pathlib import Path
from typing import Annotated

import numpy as np
import typer

from mmhri.commands._common import PolicySpec, out, progress
from mmhri.labels import ACTIONS


def demo(
    out_dir: Annotated[Path, typer.Option("-o", "--out-dir", help="where the capture, timeline and report go")] = Path(
        "demo-out"
    ),
    scene: Annotated[str, typer.Option(help="scene preset or file")] = "office-curtain",
    seed: Annotated[int, typer.Option(help="seed of the person, the table and the radar noise")] = 0,
    approach: Annotated[bool, typer.Option(help="the person steps into the safety distance mid-delivery")] = True,
    policy: PolicySpec = "scripted",
    config: Annotated[
        Path | None,
        typer.Option("--config", help="runtime configuration TOML (the one `serve`, `live` and `trials` take)"),
    ] = None,
) -> None:
    """Run one closed-loop episode: radar -> perception -> instruction -> policy -> robot."""
    import torch

    from mmhri.dsp.pointcloud import POINT_STACK_FRAMES
    from mmhri.dsp.rdt import RDT_FRAMES
    from mmhri.io_utils import check_writable_dir
    from mmhri.radar.cfg import to_cfg_text
    from mmhri.radar.dca1000 import Dca1000Writer
    from mmhri.radar.profiles import load_profile
    from mmhri.robot.trials import run_trial, score
    from mmhri.runtime.config import runtime_config
    from mmhri.viz.episode_report import episode_report

    runtime = runtime_config(config)
    check_writable_dir(out_dir)
    robot_policy = None
    if policy != "scripted":
        from mmhri.policy.specs import policy_maker

        robot_policy = policy_maker(policy)()
    out.print(runtime.describe() + f"; policy {policy}")
    torch.set_num_threads(1)
    model = runtime.load_model(load_profile())
    perceiver = runtime.perceiver(model)
    keep: dict = {}
    last = {"stage": None, "t": -1.0}
    files = contextlib.ExitStack()

    def on_frame(log, session, info):
        if "writer" not in keep:  # the session's radar config is the capture's
            (out_dir / "adc_data.cfg").write_text(to_cfg_text(session.radar_cfg))
            keep["writer"] = files.enter_context(Dca1000Writer(out_dir / "adc_data.bin"))
            keep["axes"] = (session.dsp.range_m, session.dsp.velocity_mps)
        keep["writer"].write(info["radar_frame"])
        bar.advance(task)
        t, stage = log.t_s[-1], log.stage[-1]
        s = session.state
        res = session.last_frame
        keep.setdefault("rd", []).append(res.rd_db.astype(np.float16))
        keep.setdefault("points", []).append((res.cloud.points, res.cloud.valid))
        keep.setdefault("est", []).append((s.joints_m.copy(), s.root_m.copy()))
        keep.setdefault("truth", []).append(info["truth"].joints_m.copy())
        if stage != last["stage"] or t - last["t"] >= 2.0:
            perceived = ACTIONS[s.action] if s.valid else f"— ({s.reason})"
            out.print(
                f"t={t:5.1f} s  person: {ACTIONS[log.true_action[-1]]:<12} {log.true_distance_m[-1]:.1f} m | radar: "
                f"{perceived:<12} p_active {s.p_active:.2f} | "
                f"stage: {stage:<8} | {session.instruction.text}"
            )
            last.update(stage=stage, t=t)

    with files, progress() as bar:
        task = bar.add_task(f"closed-loop episode in {scene}", total=None)
        log = run_trial(
            scene,
            "radar",
            seed,
            perceiver=perceiver,
            approach=approach,
            on_frame=on_frame,
            runtime=runtime,
            policy=robot_policy,
        )
    s = score(log, runtime.tracker)
    t = np.asarray(log.t_s)
    key = int(np.argmin(np.abs(t - (log.greet_s[0] + log.greet_s[1]) / 2)))
    start = max(0, key - RDT_FRAMES + 1)
    rdt = np.stack([r.astype(np.float32) for r in keep["rd"][start : key + 1]])
    clouds = keep["points"][max(0, key - POINT_STACK_FRAMES + 1) : key + 1]
    pts, val = np.concatenate([p for p, _ in clouds]), np.concatenate([v for _, v in clouds])
    range_m, velocity_mps = keep["axes"]
    report = episode_report(
        out_dir / "report.png",
        t,
        np.asarray(log.true_action),
        np.asarray(log.perceived_action),
        log.stage,
        np.asarray(log.true_distance_m),
        runtime.tracker.safety_distance_m,
        rdt,
        range_m,
        velocity_mps,
        pts,
        val,
        keep["est"][key][0],
        keep["est"][key][1],
        keep["truth"][key],
        float(t[key]),
        f"mmHRI closed loop: '{scene}', seed {seed}, person on the robot's {log.side}",
    )
    timeline = {
        "scene": scene,
        "seed": seed,
        "side": log.side,
        "approach": log.approach,
        "greet_s": log.greet_s,
        "ask_s": log.ask_s,
        "t_s": log.t_s,
        "true_action": log.true_action,
        "perceived_action": log.perceived_action,
        "stage": log.stage,
        "instruction": log.instruction_text,
        "true_distance_m": log.true_distance_m,
        "scores": {k: [None if x is None else bool(x) for x in v] for k, v in s.items()},
    }
    (out_dir / "timeline.json").write_text(json.dumps(timeline))
    out.print("\n[bold]outcome[/bold] (perception correct / task done):")
    for k, (pa, ok) in s.items():
        out.print(
            f"  {k:<26} {'n/a' if pa is None else ('yes' if pa else 'no'):>4} / "
            f"{'n/a' if ok is None else ('yes' if ok else 'no')}"
        )
    out.print(
        f"capture: {out_dir / 'adc_data.cfg'}, {out_dir / 'adc_data.bin'} (mmhri radar process reads it)\ntimeline: "
        f"{out_dir / 'timeline.json'}\nreport:  {report}"
    )
