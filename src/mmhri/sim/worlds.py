"""Training worlds by domain randomisation: a seeded generator of scenes.

A model that learns in the shipped presets learns those rooms. `sample_world(seed)` draws a new
room instead — its size and surfaces, a furniture set, 0–2 occluders of any kind between the
robot and the person, the radar's mounting and receiver, the robot's arm motion and where the
person stands — from `WorldRanges`, a plain dataclass of [min, max] ranges, so a sampled world
is a function of its seed alone and can be replayed from the scene TOML it is written as
(`world_to_toml`).

The shipped presets with an occluder or clutter are *test worlds*: `near_test_world` compares a
scene with each of them on the numbers that define it (room walls, radar mounting, occluder
place and loss, the furniture), and the generator redraws any sample that comes near one, so no
training world is a copy — or a close cousin — of a world the model is judged in. The clear
`office` stays the paper's clear training scene and is not guarded.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np
import tomli_w

from mmhri.embodiment import RobotArms
from mmhri.sim.scene import (
    Box,
    Curtain,
    PersonArea,
    RadarMount,
    Receiver,
    Reflection,
    Room,
    Scene,
    load_scene,
    scene_to_dict,
)

TEST_WORLDS = ("office-curtain", "ward-curtain", "office-curtain-metal-box", "office-curtain-paper-box")
Range = tuple[float, float]


@dataclass(frozen=True)
class WorldRanges:
    """What a training world may be: uniform [min, max] ranges (metres, dB, degrees)."""

    room_half_width_m: Range = (1.4, 3.6)  # each side wall's distance from the radar, drawn per side
    room_behind_m: Range = (0.3, 1.2)  # wall behind the robot
    room_depth_m: Range = (3.6, 7.5)  # wall behind the person, from the radar
    room_height_m: Range = (2.3, 3.6)
    reflection: Range = (0.05, 0.65)  # amplitude reflection of walls and floor (ceiling: half)
    wall_rcs_m2: Range = (0.5, 8.0)
    radar_height_m: Range = (0.7, 1.6)
    radar_tilt_deg: Range = (-10.0, 10.0)
    noise_figure_db: Range = (12.0, 19.0)
    channel_gain_std_db: Range = (0.0, 1.0)  # residual mismatch after calibration
    channel_phase_std_deg: Range = (0.0, 6.0)
    person_near_m: Range = (1.0, 2.6)  # nearest range of the person area
    person_far_m: float = 4.5  # farthest
    person_depth_m: Range = (0.8, 2.2)
    person_width_m: Range = (0.8, 2.6)
    p_table: float = 0.75  # a work table in front of the robot
    n_furniture: tuple[int, int] = (0, 5)  # pieces of furniture besides the table
    n_occluders: tuple[int, int] = (0, 2)
    p_occluder: float = 0.8  # probability of at least one occluder
    occluder_loss_db: Range = (0.0, 12.0)  # one pass
    occluder_reflectivity_rcs_m2_per_m2: Range = (0.002, 0.1)
    flutter_amplitude_m: Range = (0.0, 0.025)
    flutter_hz: Range = (0.1, 0.7)
    p_arms_still: float = 0.2
    reach_period_s: Range = (4.0, 14.0)
    ghost_dynamic_range_db: Range = (30.0, 46.0)
    max_ghosts: tuple[int, int] = (60, 220)


# Furniture sets: static RCS (m²), mirror-top reflection, one-pass loss (dB), and typical sizes (m).
FURNITURE = {
    "wooden": {
        "kinds": ("cabinet", "shelf", "desk", "chair"),
        "rcs_m2": (0.2, 2.0),
        "reflection": (0.0, 0.3),
        "loss_db": (0.0, 0.0),
    },
    "metal": {
        "kinds": ("locker", "filing_cabinet", "metal_box", "trolley"),
        "rcs_m2": (1.5, 10.0),
        "reflection": (0.3, 0.85),
        "loss_db": (0.0, 0.0),
    },
    "soft": {
        "kinds": ("sofa", "bed", "armchair", "paper_box"),
        "rcs_m2": (0.1, 1.5),
        "reflection": (0.0, 0.15),
        "loss_db": (0.0, 4.0),
    },
}
OCCLUDERS = ("curtain", "partition", "screen")


def _u(rng: np.random.Generator, r: Range) -> float:
    """Uniform in [lo, hi]; an empty range (hi < lo, e.g. a narrow room) gives lo."""
    return float(rng.uniform(r[0], max(r[0], r[1])))


def _r(x: float, nd: int = 3) -> float:
    return float(round(x, nd))


def sample_world(
    seed: int, ranges: WorldRanges = WorldRanges(), name: str | None = None, max_tries: int = 100
) -> Scene:
    """The training world of `seed` (deterministic); never near a test world (redrawn if so)."""
    for attempt in range(max_tries):
        rng = np.random.default_rng([seed, attempt, 0x6D6D4852])  # "mmHR"
        scene = _draw(rng, ranges, name or f"world-{seed}")
        if not near_test_world(scene):
            return scene
    raise RuntimeError(f"world {seed}: {max_tries} draws all came near a test world; widen WorldRanges")


def _draw(rng: np.random.Generator, wr: WorldRanges, name: str) -> Scene:
    x_lo, x_hi = -_u(rng, wr.room_half_width_m), _u(rng, wr.room_half_width_m)
    near = _u(rng, wr.person_near_m)
    far = min(wr.person_far_m, near + _u(rng, wr.person_depth_m))
    depth = max(_u(rng, wr.room_depth_m), far + 0.6)
    room_h = _u(rng, wr.room_height_m)
    ref = Reflection(*(_r(_u(rng, wr.reflection)) for _ in range(4)), ceiling=_r(_u(rng, wr.reflection) / 2))
    room = Room(
        x_m=(_r(x_lo), _r(x_hi)),
        y_m=(_r(-_u(rng, wr.room_behind_m)), _r(depth)),
        height_m=_r(room_h),
        reflection=ref,
        wall_rcs_m2=_r(_u(rng, wr.wall_rcs_m2)),
    )
    radar = RadarMount(
        height_m=_r(min(_u(rng, wr.radar_height_m), room_h - 0.3)), tilt_deg=_r(_u(rng, wr.radar_tilt_deg), 2)
    )
    receiver = Receiver(
        noise_figure_db=_r(_u(rng, wr.noise_figure_db), 2),
        channel_gain_std_db=_r(_u(rng, wr.channel_gain_std_db)),
        channel_phase_std_deg=_r(_u(rng, wr.channel_phase_std_deg), 2),
    )
    width = min(_u(rng, wr.person_width_m), (x_hi - x_lo) - 0.8)
    cx = _u(rng, (x_lo + 0.4 + width / 2, x_hi - 0.4 - width / 2))
    person = PersonArea(x_m=(_r(cx - width / 2), _r(cx + width / 2)), y_m=(_r(near), _r(far)))

    boxes: list[Box] = []
    if rng.random() < wr.p_table:
        w, d, h = _u(rng, (0.8, 1.6)), _u(rng, (0.5, 0.8)), _u(rng, (0.65, 0.85))
        boxes.append(
            Box(
                "table",
                (_r(_u(rng, (-0.2, 0.2))), _r(_u(rng, (0.45, 0.7)) + d / 2 - 0.3), _r(h / 2)),
                (_r(w), _r(d), _r(h)),
                rcs_m2=_r(_u(rng, (0.4, 2.5))),
                reflection=_r(_u(rng, (0.0, 0.7))),
            )
        )
    for _ in range(int(rng.integers(wr.n_furniture[0], wr.n_furniture[1] + 1))):
        box = _furniture(rng, room, person)
        if box is not None:
            boxes.append(box)

    curtains: list[Curtain] = []
    n_occ = 0 if rng.random() > wr.p_occluder else int(rng.integers(max(1, wr.n_occluders[0]), wr.n_occluders[1] + 1))
    for k in range(n_occ):
        kind = OCCLUDERS[int(rng.integers(len(OCCLUDERS)))]
        # between the radar (and its table) and the person: the second sits further out
        y_lo, y_hi = 0.55 + 0.25 * k, near - 0.3
        if y_hi <= y_lo:
            continue
        y = _u(rng, (y_lo, y_hi))
        loss = _r(_u(rng, wr.occluder_loss_db), 2)
        if kind == "curtain":
            bottom = _u(rng, (0.0, 0.4))
            curtains.append(
                Curtain(
                    y_m=_r(y),
                    x_m=(
                        _r(max(x_lo, person.x_m[0] - _u(rng, (0.3, 1.5)))),
                        _r(min(x_hi, person.x_m[1] + _u(rng, (0.3, 1.5)))),
                    ),
                    bottom_m=_r(bottom),
                    top_m=_r(min(room_h - 0.05, _u(rng, (1.8, 2.4)))),
                    one_pass_loss_db=loss,
                    reflectivity_rcs_m2_per_m2=_r(_u(rng, wr.occluder_reflectivity_rcs_m2_per_m2), 4),
                    flutter_amplitude_m=_r(_u(rng, wr.flutter_amplitude_m), 4),
                    flutter_hz=_r(_u(rng, wr.flutter_hz)),
                )
            )
        else:  # a rigid panel: a thin box (partitions reach the floor, screens stand on feet)
            w = _u(rng, (person.x_m[1] - person.x_m[0] + 0.4, person.x_m[1] - person.x_m[0] + 2.0))
            h = _u(rng, (1.5, 2.0)) if kind == "partition" else _u(rng, (1.4, 1.8))
            lift = 0.0 if kind == "partition" else _u(rng, (0.1, 0.3))
            panel_cx = (
                float(np.clip(cx + _u(rng, (-0.3, 0.3)), x_lo + w / 2, x_hi - w / 2))
                if w < x_hi - x_lo
                else (x_lo + x_hi) / 2
            )
            w = min(w, x_hi - x_lo - 0.02)
            boxes.append(
                Box(
                    kind,
                    (_r(panel_cx), _r(y), _r(lift + h / 2)),
                    (_r(w), _r(_u(rng, (0.02, 0.06))), _r(h)),
                    rcs_m2=_r(_u(rng, (0.1, 3.0))),
                    reflection=0.0,
                    one_pass_loss_db=max(loss, 0.01),
                )
            )

    arms = RobotArms(
        enabled=True,
        motion="still" if rng.random() < wr.p_arms_still else "reach",
        reach_period_s=_r(_u(rng, wr.reach_period_s)),
    )
    return Scene(
        name=name,
        radar=radar,
        receiver=receiver,
        room=room,
        boxes=tuple(boxes),
        curtains=tuple(curtains),
        arms=arms,
        person=person,
        ghost_dynamic_range_db=_r(_u(rng, wr.ghost_dynamic_range_db), 1),
        max_ghosts=int(rng.integers(wr.max_ghosts[0], wr.max_ghosts[1] + 1)),
        description="randomised training world (mmhri.sim.worlds)",
    )


def _furniture(rng: np.random.Generator, room: Room, person: PersonArea) -> Box | None:
    """One piece of furniture from a random set, anywhere in the room but the person's area."""
    kit = FURNITURE[("wooden", "metal", "soft")[int(rng.integers(3))]]
    kind = kit["kinds"][int(rng.integers(len(kit["kinds"])))]
    size = np.array([_u(rng, (0.3, 1.2)), _u(rng, (0.3, 2.0)), _u(rng, (0.3, 2.0))])
    for _ in range(10):
        c = np.array(
            [
                _u(rng, (room.x_m[0] + size[0] / 2, room.x_m[1] - size[0] / 2)),
                _u(rng, (0.6 + size[1] / 2, room.y_m[1] - size[1] / 2)),
                size[2] / 2,
            ]
        )
        if c[0] + size[0] / 2 <= room.x_m[0] or c[0] - size[0] / 2 >= room.x_m[1]:
            continue
        clear_x = c[0] + size[0] / 2 < person.x_m[0] - 0.2 or c[0] - size[0] / 2 > person.x_m[1] + 0.2
        clear_y = c[1] + size[1] / 2 < person.y_m[0] - 0.2 or c[1] - size[1] / 2 > person.y_m[1] + 0.2
        if clear_x or clear_y:
            return Box(
                kind,
                (_r(c[0]), _r(c[1]), _r(c[2])),
                (_r(size[0]), _r(size[1]), _r(size[2])),
                rcs_m2=_r(_u(rng, kit["rcs_m2"])),
                reflection=_r(_u(rng, kit["reflection"])),
                one_pass_loss_db=_r(_u(rng, kit["loss_db"]), 2),
            )
    return None


# ------------------------------------------------------------------------ test worlds
def _signature(scene: Scene) -> np.ndarray:
    """The numbers that define a world, for `near_test_world`."""
    r = scene.room
    occ = sorted(
        [(c.y_m, c.one_pass_loss_db) for c in scene.curtains]
        + [(b.centre_m[1], b.one_pass_loss_db) for b in scene.boxes if b.one_pass_loss_db > 0]
    )
    first = occ[0] if occ else (0.0, 0.0)
    return np.array(
        [
            r.x_m[0],
            r.x_m[1],
            r.y_m[1],
            r.height_m,
            scene.radar.height_m,
            scene.radar.tilt_deg / 10,
            first[0],
            first[1] / 4,
            len(occ),
            len(scene.boxes),
        ]
    )


# how close (per signature entry) counts as "the same world": walls within 0.35 m, radar height
# within 0.15 m and tilt 3°, first occluder within 0.25 m and 2 dB, same occluder and box counts
_NEAR = np.array([0.35, 0.35, 0.35, 0.2, 0.15, 0.3, 0.25, 0.5, 0.5, 0.5])


@lru_cache(maxsize=1)
def _test_signatures() -> tuple[tuple[str, np.ndarray], ...]:
    return tuple((n, _signature(load_scene(n))) for n in TEST_WORLDS)


def near_test_world(scene: Scene) -> str | None:
    """The name of the test world `scene` is a close copy of, or None."""
    sig = _signature(scene)
    for name, test in _test_signatures():
        if np.all(np.abs(sig - test) <= _NEAR):
            return name
    return None


# ---------------------------------------------------------------------------- TOML
def world_to_toml(scene: Scene) -> str:
    """The scene as a TOML file that `load_scene` reads back to an equal scene."""
    d = scene_to_dict(scene)
    d.pop("name")
    return f"# {scene.name}: {scene.description}\n" + tomli_w.dumps(_lists(d))


def _lists(x):
    if isinstance(x, dict):
        return {k: _lists(v) for k, v in x.items()}
    if isinstance(x, (tuple, list)):
        return [_lists(v) for v in x]
    return x


def describe(scene: Scene) -> dict:
    """A few numbers of a world for manifests and reports."""
    occ = [("curtain", c.one_pass_loss_db) for c in scene.curtains] + [
        (b.kind, b.one_pass_loss_db) for b in scene.boxes if b.kind in ("partition", "screen")
    ]
    return {
        "room_m": [scene.room.x_m[1] - scene.room.x_m[0], scene.room.y_m[1] - scene.room.y_m[0]],
        "radar_height_m": scene.radar.height_m,
        "tilt_deg": scene.radar.tilt_deg,
        "occluders": [f"{k} {loss:.1f} dB" for k, loss in occ],
        "boxes": len(scene.boxes),
    }
