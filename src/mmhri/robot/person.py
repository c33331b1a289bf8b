"""The person of a delivery trial: picks a side, greets, waits, asks for the box back.

Script: stand still, azimuth wave (greeting: deliver), wait while the robot delivers,
sometimes step toward the robot (into the safety distance) and back, radial wave (take the box
back), wait while the robot retrieves. The side is where the person stands (the robot's left
or right of the radar).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mmhri.labels import ACTIONS
from mmhri.sim.body import SurfaceModel
from mmhri.sim.motion import Episode, Segment, make_subject
from mmhri.sim.scene import Scene

STATIC, AZIMUTH, RADIAL, MOVE = (ACTIONS.index(a) for a in ("static", "azimuth_wave", "radial_wave", "body_move"))
GREET_S = 2.5
ASK_S = 2.5
DELIVERY_WAIT_S = 13.0  # the robot's delivery takes about 6–7 s (longer when it pauses)
RETRIEVAL_WAIT_S = 9.0
APPROACH_STOP_M = 0.9  # how close an approaching person comes (root, horizontal)
CLOSE_HOLD_S = 2.0


@dataclass(frozen=True)
class TrialPerson:
    episode: Episode
    surface: SurfaceModel
    side: str  # the robot's side the person stands on
    approach: bool
    greet_s: tuple[float, float]  # azimuth wave start, end
    ask_s: tuple[float, float]  # radial wave start, end

    @property
    def duration_s(self) -> float:
        return self.episode.duration_s


def trial_person(
    scene: Scene, rng: np.random.Generator, subject_name: str, subject_seed: int, approach: bool
) -> TrialPerson:
    subject = make_subject(subject_name, np.random.default_rng(subject_seed))
    surface = SurfaceModel.build(subject.shape, np.random.default_rng(subject_seed + 7919))
    side = str(rng.choice(["left", "right"]))
    area = scene.person
    x = float(rng.uniform(0.45, max(0.5, min(0.85, abs(area.x_m[0]), abs(area.x_m[1])))))
    y = float(rng.uniform(max(area.y_m[0], 2.2), max(min(area.y_m[1], 3.0), 2.3)))
    start = (x if side == "right" else -x, y)
    t0 = float(rng.uniform(1.5, 2.5))
    segs = [Segment(STATIC, t0), Segment(AZIMUTH, GREET_S)]
    wait = DELIVERY_WAIT_S
    if approach:
        d0 = float(np.hypot(*start))
        walk_s = max(1.0, (d0 - APPROACH_STOP_M) / subject.walk_speed_mps)
        before = float(rng.uniform(0.2, 0.8))  # right after the greeting: inside while the robot delivers
        segs += [
            Segment(STATIC, before),
            Segment(MOVE, walk_s, move="approach"),
            Segment(STATIC, CLOSE_HOLD_S),
            Segment(MOVE, walk_s, move="leave"),
        ]
        wait = max(DELIVERY_WAIT_S - before, 4.0)
    segs += [Segment(STATIC, wait), Segment(RADIAL, ASK_S), Segment(STATIC, RETRIEVAL_WAIT_S)]
    bounds = np.cumsum([0.0] + [s.duration_s for s in segs])
    greet = (float(bounds[1]), float(bounds[2]))
    ask_i = len(segs) - 2
    episode = Episode(
        subject,
        segs,
        start,
        floor_z_m=0.0,
        seed=int(rng.integers(1 << 30)),
        heading_rad=float(rng.normal(0, 0.15)),
        walkable_xy_m=scene.room.walkable_xy_m(),
    )
    return TrialPerson(episode, surface, side, approach, greet, (float(bounds[ask_i]), float(bounds[ask_i + 1])))
