"""`mmhri trials`: closed-loop delivery trials in simulation -> the Table II analogue."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated

import typer

from mmhri.commands._common import PolicySpec, err, one_of, out, progress
from mmhri.errors import MmhriError


def trials(
    condition: Annotated[
        str, typer.Option(help="clear | occlusion | cross-env | unseen-subjects | unseen-clutter")
    ] = "occlusion",
    scene: Annotated[str | None, typer.Option(help="any scene file or preset instead of the condition's scene")] = None,
    fault: Annotated[
        str,
        typer.Option(
            help="none | loss-1 | loss-5 (packet loss %) | stall (radar silent 3 s mid-delivery) | overload (1 frame "
            "in 3 perceived)"
        ),
    ] = "none",
    modes: Annotated[str, typer.Option(help="comma-separated subset of radar,gt,rgb")] = "radar,gt,rgb",
    episodes: Annotated[
        int, typer.Option(help="trials (each run with radar, ground-truth states and the RGB reference)")
    ] = 30,
    seed: Annotated[int, typer.Option(help="seed of the trial people and scenes")] = 0,
    workers: Annotated[int, typer.Option(help="processes (0: all cores)")] = 0,
    checkpoint: Annotated[
        Path | None, typer.Option(help="perception checkpoint (default: the shipped DRP + MSSM)")
    ] = None,
    config: Annotated[
        Path | None, typer.Option("--config", help="runtime configuration TOML (the one `serve` and `live` take)")
    ] = None,
    policy: PolicySpec = "scripted",
    json_out: Annotated[bool, typer.Option("--json", help="print the table as one JSON object")] = False,
    save: Annotated[
        Path | None, typer.Option(help="also write the table (Markdown + JSON) to this path prefix")
    ] = None,
) -> None:
    """Run delivery trials (person greets, waits, steps close, asks for the box back) and score them."""
    from mmhri.robot.faults import FAULTS
    from mmhri.robot.table2 import markdown, run_table, trial_specs
    from mmhri.robot.trials import CONDITIONS, GENERALISATION, MODES
    from mmhri.runtime.config import runtime_config
    from mmhri.sim.scene import load_scene

    scenes = {**CONDITIONS, **GENERALISATION}
    one_of("--condition", condition, scenes)
    if episodes < 1:
        raise MmhriError("--episodes must be at least 1")
    one_of("--fault", fault, FAULTS)
    chosen = tuple(m.strip() for m in modes.split(",") if m.strip())
    if not chosen or any(m not in MODES for m in chosen):
        raise MmhriError(f"--modes: a comma-separated subset of {','.join(MODES)}, got {modes!r}")
    if scene is not None:
        load_scene(scene)  # one clear error before any work
        scenes = {**scenes, condition: scene}
    runtime = runtime_config(config, checkpoint)
    if policy != "scripted":
        from mmhri.policy.specs import policy_maker

        policy_maker(policy)  # one clear error before any work
    err.print(runtime.describe() + f"; policy {policy}")
    specs = trial_specs(scenes[condition], episodes, seed, unseen_subjects=condition == "unseen-subjects")
    with progress() as bar:
        task = bar.add_task(f"trials ({condition}, fault {fault})", total=len(specs) * len(chosen))
        tab, _ = run_table(
            specs,
            modes=chosen,
            workers=workers,
            runtime=runtime,
            on_done=lambda: bar.advance(task),
            fault=FAULTS[fault],
            policy=policy,
        )
    result = {
        "condition": condition,
        "scene": scenes[condition],
        "fault": fault,
        "episodes": episodes,
        "seed": seed,
        "policy": policy,
        "runtime": runtime.describe(),
        "table": tab,
    }
    md = markdown(
        tab,
        f"Table II analogue — {condition} ({scenes[condition]}), fault {fault}, policy {policy}, "
        f"{episodes} trials, seed {seed}",
    )
    if save is not None:
        Path(f"{save}.json").write_text(json.dumps(result, indent=1))
        Path(f"{save}.md").write_text(md + "\n")
    if json_out:
        print(json.dumps(result))
    else:
        out.print(md)
