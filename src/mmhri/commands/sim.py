"""`mmhri sim`: scenes and synthetic captures."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated

import numpy as np
import typer

from mmhri.commands._common import err, out, progress
from mmhri.commands.perceive import perceive_capture

app = typer.Typer(help="The radar scene simulator: scenes, captures.", no_args_is_help=True, rich_markup_mode=None)


@app.command("scenes")
def scenes() -> None:
    """List the shipped scene presets."""
    from mmhri.sim.scene import load_scene, preset_names

    for name in preset_names():
        s = load_scene(name)
        out.print(f"{name:28s} {s.description}")


@app.command("capture")
def capture(
    out_dir: Annotated[Path, typer.Option("-o", "--out-dir", help="directory for adc_data.cfg/.bin and labels.npz")],
    scene: Annotated[str, typer.Option(help="scene preset name or TOML file")] = "office-curtain",
    seconds: Annotated[float, typer.Option(help="capture length (a --script sets its own)")] = 10.0,
    script: Annotated[
        str | None, typer.Option(help="actions, e.g. 'static:3,azimuth_wave:3,radial_wave:3' (default: random)")
    ] = None,
    seed: Annotated[int, typer.Option(help="seed of the episode, subject and noise")] = 0,
    cfg: Annotated[Path | None, typer.Option(help="chirp configuration (.cfg); default: the reference profile")] = None,
) -> None:
    """Write one simulated episode as a real recording session would: .cfg + DCA1000 .bin + labels."""
    from mmhri.io_utils import check_writable_dir
    from mmhri.radar.cfg import load_cfg
    from mmhri.radar.profiles import load_profile
    from mmhri.sim.capture import parse_script, scripted_episode, simulate_capture
    from mmhri.sim.motion import random_script
    from mmhri.sim.scene import load_scene, scene_to_dict
    from mmhri.sim.simulator import SceneSimulator

    if seconds <= 0:
        raise typer.BadParameter("must be positive", param_hint="--seconds")
    sc = load_scene(scene)
    radar = load_cfg(cfg) if cfg else load_profile()
    segments = parse_script(script) if script else random_script(np.random.default_rng(seed), seconds)
    check_writable_dir(out_dir)
    episode, surface = scripted_episode(scene, segments, seed)
    if script:
        seconds = episode.duration_s  # a script sets the length
    n = max(1, int(round(seconds / radar.frame_period_s)))
    sim = SceneSimulator(radar, sc, seed=seed)
    with progress() as bar:
        task = bar.add_task(f"simulating {scene}", total=n)
        paths = simulate_capture(sim, episode, surface, n, out_dir, on_frame=lambda: bar.advance(task))
    (out_dir / "scene.json").write_text(json.dumps(scene_to_dict(sc), indent=1))
    with np.load(paths[2]) as z:
        counts = np.bincount(z["action"], minlength=4)
    err.print(f"wrote {paths[0]}, {paths[1]} ({n} frames), {paths[2]}; frames per action {counts.tolist()}")


app.command("perceive")(perceive_capture)
