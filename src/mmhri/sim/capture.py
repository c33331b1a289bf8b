"""Synthetic captures as a recording session would leave them: `.cfg` + DCA1000 `.bin` + labels."""

from __future__ import annotations

from collections.abc import Callable, Iterable, Iterator
from pathlib import Path

import numpy as np

from mmhri.labels import ACTIONS, JOINTS
from mmhri.radar.cfg import to_cfg_text
from mmhri.radar.config import RadarConfig
from mmhri.radar.dca1000 import Dca1000Writer
from mmhri.sim.body import SurfaceModel
from mmhri.sim.episodes import EpisodeSpec, build_episode
from mmhri.sim.motion import Episode, Segment
from mmhri.sim.simulator import FrameLabels, SceneSimulator


def parse_script(text: str) -> list[Segment]:
    """'static:3,azimuth_wave:2.5,body_move:3:approach' -> segments (action[:seconds[:move]])."""
    from mmhri.errors import MmhriError

    segs = []
    for item in filter(None, (t.strip() for t in text.split(","))):
        parts = item.split(":")
        if parts[0] not in ACTIONS:
            raise MmhriError(f"--script: unknown action {parts[0]!r} (actions: {', '.join(ACTIONS)})")
        try:
            dur = float(parts[1]) if len(parts) > 1 else 3.0
        except ValueError:
            raise MmhriError(f"--script: bad duration in {item!r}") from None
        if dur <= 0:
            raise MmhriError(f"--script: duration must be positive in {item!r}")
        move = parts[2] if len(parts) > 2 else "step"
        if move not in ("step", "approach", "leave", "turn", "sidestep"):
            raise MmhriError(f"--script: unknown body move {move!r} in {item!r}")
        segs.append(Segment(ACTIONS.index(parts[0]), dur, move=move))
    if not segs:
        raise MmhriError("--script is empty")
    return segs


def scripted_episode(
    scene: str, segments: list[Segment], seed: int = 0, subject: str = "C01"
) -> tuple[Episode, SurfaceModel]:
    """A person of the scene (random habits and place from `seed`) acting out `segments`."""

    spec = EpisodeSpec(
        id="capture",
        split="capture",
        scene=scene,
        subject=subject,
        subject_seed=seed * 1000 + 1,
        seed=seed,
        duration_s=sum(s.duration_s for s in segments),
    )
    base, surface = build_episode(spec)
    return Episode(base.subject, segments, base.start_xy_m, 0.0, seed=seed, walkable_xy_m=base.walkable_xy_m), surface


def scripted_frames(
    cfg: RadarConfig,
    scene: str = "office-curtain",
    seed: int = 0,
    script: str = "static:2,azimuth_wave:2.5,static:12,radial_wave:2.5,static:10",
) -> Iterator[tuple[np.ndarray, float]]:
    """An endless stream of (ADC frame, share of bytes received: 1.0) of a scripted person in
    `scene` (a live stand-in)."""
    from mmhri.sim.scene import load_scene

    episode, surface = scripted_episode(scene, parse_script(script), seed, subject="S01")
    sim = SceneSimulator(cfg, load_scene(scene), seed=seed)
    f = 0
    while True:
        frame, _ = sim.frame(episode, surface, f)
        yield frame, 1.0
        f += 1


def write_capture(
    cfg: RadarConfig, frames: Iterable[np.ndarray], out_dir: Path, name: str = "adc_data"
) -> tuple[Path, Path]:
    """Write `name.cfg` and `name.bin` (plain 2-lane DCA1000 layout) into `out_dir`."""
    cfg_path, bin_path = out_dir / f"{name}.cfg", out_dir / f"{name}.bin"
    cfg_path.write_text(to_cfg_text(cfg))
    with Dca1000Writer(bin_path) as w:
        for frame in frames:
            w.write(frame)
    return cfg_path, bin_path


def simulate_capture(
    sim: SceneSimulator,
    episode: Episode,
    surface: SurfaceModel,
    n_frames: int,
    out_dir: Path,
    on_frame: Callable[[], None] | None = None,
) -> tuple[Path, Path, Path]:
    """Simulate `n_frames` of an episode into a capture + `labels.npz` beside it."""
    labels: list[FrameLabels] = []

    def frames():
        for frame, lab in sim.run(episode, surface, n_frames):
            assert lab is not None  # an episode's frames carry the person's labels
            labels.append(lab)
            if on_frame:
                on_frame()
            yield frame

    cfg_path, bin_path = write_capture(sim.cfg, frames(), out_dir)
    labels_path = out_dir / "labels.npz"
    np.savez(
        labels_path,
        action=np.array([lab.action for lab in labels], np.int8),
        root_m=np.array([lab.root_m for lab in labels], np.float32),
        joints_m=np.array([lab.joints_m for lab in labels], np.float32),
        timestamp_s=np.array([lab.t_s for lab in labels]),
        classes=np.array(ACTIONS),
        joints=np.array(JOINTS),
    )
    return cfg_path, bin_path, labels_path


def scripted_words(
    cfg: RadarConfig, scene: str = "office-curtain", seed: int = 0, n_frames: int | None = None
) -> Iterator[bytes]:
    """`scripted_frames` as the DCA1000 sends them (int16 words of each frame, bytes), for the
    board emulator (`mmhri radar emulate --source sim`)."""
    from mmhri.radar.dca1000 import frame_to_words

    for i, (frame, _) in enumerate(scripted_frames(cfg, scene, seed)):
        if n_frames is not None and i >= n_frames:
            return
        yield frame_to_words(frame).tobytes()
