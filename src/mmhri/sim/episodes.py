"""Episode specs: everything that defines one simulated episode, and the person it scripts.

An `EpisodeSpec` (subject, scene, seed, length, action mix) is all a worker needs: the subject's
habits come from `subject_seed`, the place and the action script from `seed`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mmhri.sim.body import SurfaceModel
from mmhri.sim.motion import Episode, make_subject, random_script
from mmhri.sim.scene import Scene, load_scene

DEFAULT_MIX = (0.32, 0.24, 0.24, 0.2)  # static, azimuth wave, radial wave, body move (by time)


@dataclass(frozen=True)
class EpisodeSpec:
    id: str
    split: str
    scene: str  # preset name or scene file path
    subject: str
    subject_seed: int
    seed: int
    duration_s: float
    action_mix: tuple[float, float, float, float] = DEFAULT_MIX


def build_episode(spec: EpisodeSpec, scene: Scene | None = None) -> tuple[Episode, SurfaceModel]:
    """The scripted person of an episode spec (deterministic); `scene`: the spec's scene, loaded."""
    scene = scene or load_scene(spec.scene)
    subject = make_subject(spec.subject, np.random.default_rng(spec.subject_seed))
    rng = np.random.default_rng(spec.seed)
    area = scene.person
    start = (float(rng.uniform(*area.x_m)), float(rng.uniform(*area.y_m)))
    script = random_script(rng, spec.duration_s, spec.action_mix)
    episode = Episode(
        subject,
        script,
        start,
        floor_z_m=0.0,
        seed=spec.seed,
        heading_rad=float(rng.normal(0, 0.25)),
        walkable_xy_m=scene.room.walkable_xy_m(),
    )
    surface = SurfaceModel.build(subject.shape, np.random.default_rng(spec.subject_seed + 7919))
    return episode, surface
