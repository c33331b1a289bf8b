"""`mmhri demos`: demonstrations recorded in simulation as a LeRobot v3.0 dataset."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from mmhri.commands._common import VideoCodec, err, one_of, progress, scene_list
from mmhri.data.lerobot import DEFAULT_VIDEO_CODEC
from mmhri.errors import MmhriError

app = typer.Typer(help="Demonstrations (LeRobot v3.0 datasets).", no_args_is_help=True, rich_markup_mode=None)


@app.command("record")
def record_cmd(
    out_dir: Annotated[Path, typer.Option("-o", "--out-dir", help="new LeRobot dataset directory")],
    scenes: Annotated[
        str, typer.Option(help="comma-separated scene presets or files")
    ] = "office,office-curtain,ward-curtain",
    episodes: Annotated[int, typer.Option(help="episodes per scene (sides, people, approaches alternate)")] = 10,
    seed: Annotated[int, typer.Option(help="seed (episode k of a scene: seed*1000 + k, as the trials)")] = 0,
    human: Annotated[
        str, typer.Option(help="truth (the simulator's person) | radar (the shipped perception) | camera")
    ] = "truth",
    video_codec: VideoCodec = DEFAULT_VIDEO_CODEC,
) -> None:
    """Run the closed loop with the scripted expert and write every control step (cameras as
    video, joint state and action, the structured instruction as the task, the human state)."""
    from mmhri.data.lerobot import VIDEO_CODECS
    from mmhri.robot.demos import HUMAN_SOURCES, record_demos

    names = scene_list(scenes)
    if episodes < 1:
        raise MmhriError(f"--episodes must be >= 1, got {episodes}")
    one_of("--human", human, HUMAN_SOURCES)
    one_of("--video-codec", video_codec, VIDEO_CODECS)
    if out_dir.exists() and (not out_dir.is_dir() or any(out_dir.iterdir())):
        raise MmhriError(f"-o {out_dir}: exists and is not an empty directory (nothing was overwritten)")
    with progress() as bar:
        task = bar.add_task("episodes", total=len(names) * episodes)
        summary = record_demos(
            out_dir, names, episodes, seed, human, video_codec, on_episode=lambda i, info: bar.advance(task)
        )
    err.print(
        f"wrote {out_dir}: {summary['episodes']} episodes, {summary['frames']} frames "
        f"({summary['sim_seconds']:.0f} s simulated in {summary['wall_s']:.0f} s); "
        f"deliveries {summary['delivered']}, retrievals {summary['retrieved']}"
    )
