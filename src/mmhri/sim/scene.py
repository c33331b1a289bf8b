"""Scenes: rooms, tables, curtains, clutter, the robot's arms and where people stand.

Scene files are TOML (see `scenes/*.toml` for the shipped presets). World coordinates: x to the
radar's right, y along the radar's horizontal boresight, z up from the floor; the radar sits at
(0, 0, radar.height_m) and may be tilted down by radar.tilt_deg. Every unknown key, wrong type or
impossible value is a `SceneError` naming the key.
"""

from __future__ import annotations

import dataclasses
import tomllib
import typing
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

from mmhri.embodiment import RobotArms
from mmhri.errors import MmhriError


class SceneError(MmhriError):
    pass


@dataclass(frozen=True)
class RadarMount:
    height_m: float = 1.1
    tilt_deg: float = 0.0  # positive: boresight tilted down


@dataclass(frozen=True)
class Receiver:
    """The radar's receiver as built: noise figure and the per-virtual-channel gain/phase error
    left after calibration (0: ideal). Defaults are `mmhri.sim.frontend.FrontEnd`'s."""

    noise_figure_db: float = 15.0
    channel_gain_std_db: float = 0.0
    channel_phase_std_deg: float = 0.0


@dataclass(frozen=True)
class Reflection:
    """Amplitude reflection coefficients of the room surfaces (0..1)."""

    side: float = 0.35
    back: float = 0.4
    front: float = 0.3
    floor: float = 0.3
    ceiling: float = 0.15


BODY_CLEARANCE_M = 0.3  # a standing body's half width and a little: how near a wall a person's root comes


@dataclass(frozen=True)
class Room:
    x_m: tuple[float, float] = (-2.5, 2.5)  # side walls
    y_m: tuple[float, float] = (-0.6, 5.5)  # wall behind the robot, wall behind the person
    height_m: float = 2.8
    reflection: Reflection = Reflection()
    wall_rcs_m2: float = 3.0  # static specular return of each wall toward the radar

    def walkable_xy_m(self, clearance_m: float = BODY_CLEARANCE_M) -> tuple[tuple[float, float], tuple[float, float]]:
        """Where a person's root can be on the floor: inside the walls, `clearance_m` off each
        (x range, y range in the radar frame)."""
        (x0, x1), (y0, y1) = self.x_m, self.y_m
        return (x0 + clearance_m, x1 - clearance_m), (y0 + clearance_m, y1 - clearance_m)


@dataclass(frozen=True)
class Box:
    """An axis-aligned box: tables, beds, cabinets, boxes of objects.

    reflection > 0 makes its top a mirror (near-grazing multipath: a ghost below the person);
    one_pass_loss_db > 0 makes it an occluder of everything behind it.
    """

    kind: str
    centre_m: tuple[float, float, float]
    size_m: tuple[float, float, float]
    rcs_m2: float = 0.5
    reflection: float = 0.0
    one_pass_loss_db: float = 0.0


@dataclass(frozen=True)
class Curtain:
    """A privacy curtain: a vertical sheet at y = y_m between the robot and the person."""

    y_m: float = 1.3
    x_m: tuple[float, float] = (-1.6, 1.6)
    bottom_m: float = 0.1
    top_m: float = 2.0
    one_pass_loss_db: float = 4.0
    reflectivity_rcs_m2_per_m2: float = 0.02
    flutter_amplitude_m: float = 0.01
    flutter_hz: float = 0.3
    points_per_m2: float = 6.0


@dataclass(frozen=True)
class PersonArea:
    x_m: tuple[float, float] = (-1.0, 1.0)
    y_m: tuple[float, float] = (1.8, 3.6)


@dataclass(frozen=True)
class Scene:
    name: str
    radar: RadarMount = RadarMount()
    receiver: Receiver = Receiver()
    room: Room = Room()
    boxes: tuple[Box, ...] = ()
    curtains: tuple[Curtain, ...] = ()
    arms: RobotArms = RobotArms()
    person: PersonArea = PersonArea()
    ghost_dynamic_range_db: float = 40.0
    max_ghosts: int = 160
    description: str = ""

    def __post_init__(self) -> None:
        _check(self)

    @property
    def camera_sees_person(self) -> bool:
        """Whether a camera beside the radar would see the person: no curtain, no box that
        attenuates (the RGB reference of Table I and the trials acts only then)."""
        return not self.curtains and not any(b.one_pass_loss_db > 0 for b in self.boxes)


def _check(s: Scene) -> None:
    def need(cond: bool, key: str, why: str) -> None:
        if not cond:
            raise SceneError(f"scene {s.name!r}: {key}: {why}")

    r = s.room
    need(r.x_m[0] < 0 < r.x_m[1], "room.x_m", "the radar (x = 0) must be inside the room")
    need(r.y_m[0] < 0 < r.y_m[1], "room.y_m", "the radar (y = 0) must be inside the room")
    need(0 < s.radar.height_m < r.height_m, "radar.height_m", "must be between the floor and the ceiling")
    need(-45 <= s.radar.tilt_deg <= 45, "radar.tilt_deg", "must be within ±45°")
    need(0 <= s.receiver.noise_figure_db <= 40, "receiver.noise_figure_db", "must be in [0, 40] dB")
    need(
        s.receiver.channel_gain_std_db >= 0 and s.receiver.channel_phase_std_deg >= 0,
        "receiver",
        "mismatch std must be >= 0",
    )
    for name in ("side", "back", "front", "floor", "ceiling"):
        need(0 <= getattr(r.reflection, name) <= 1, f"room.reflection.{name}", "must be in [0, 1]")
    for i, b in enumerate(s.boxes):
        need(all(v > 0 for v in b.size_m), f"boxes[{i}].size_m", "must be positive")
        need(0 <= b.reflection <= 1, f"boxes[{i}].reflection", "must be in [0, 1]")
    for i, c in enumerate(s.curtains):
        need(
            r.y_m[0] < c.y_m < r.y_m[1] and c.y_m > 0,
            f"curtains[{i}].y_m",
            "must be in front of the radar, inside the room",
        )
        need(c.bottom_m < c.top_m, f"curtains[{i}].top_m", "must be above bottom_m")
        need(c.one_pass_loss_db >= 0, f"curtains[{i}].one_pass_loss_db", "must be >= 0")
    need(s.arms.motion in ("reach", "still", "external"), "arms.motion", "must be reach, still or external")
    p = s.person
    need(p.x_m[0] <= p.x_m[1] and p.y_m[0] <= p.y_m[1], "person", "ranges must be [min, max]")
    need(
        r.x_m[0] < p.x_m[0] and p.x_m[1] < r.x_m[1] and 0.5 < p.y_m[0] and p.y_m[1] < r.y_m[1],
        "person",
        "the person area must be inside the room, beyond 0.5 m",
    )


# ------------------------------------------------------------------------------------- loading
def _build(cls, data: dict, where: str):
    if not isinstance(data, dict):
        raise SceneError(f"{where}: expected a table")
    hints = typing.get_type_hints(cls)
    names = {f.name for f in dataclasses.fields(cls)}
    for key in data:
        if key not in names:
            raise SceneError(f"{where}: unknown key {key!r} (known: {', '.join(sorted(names))})")
    kwargs = {}
    for key, value in data.items():
        kwargs[key] = _convert(hints[key], value, f"{where}.{key}" if where else key)
    try:
        return cls(**kwargs)
    except TypeError as e:
        raise SceneError(f"{where or 'scene'}: {e}") from None


def _convert(tp, value, where: str):
    origin = typing.get_origin(tp)
    if dataclasses.is_dataclass(tp):
        return _build(tp, value, where)
    if origin is tuple:
        args = typing.get_args(tp)
        if not isinstance(value, list):
            raise SceneError(f"{where}: expected a list")
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_convert(args[0], v, f"{where}[{i}]") for i, v in enumerate(value))
        if len(value) != len(args):
            raise SceneError(f"{where}: expected {len(args)} numbers, got {len(value)}")
        return tuple(_convert(a, v, f"{where}[{i}]") for i, (a, v) in enumerate(zip(args, value, strict=False)))
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise SceneError(f"{where}: expected a number, got {value!r}")
        return float(value)
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise SceneError(f"{where}: expected an integer, got {value!r}")
        return value
    if tp is bool:
        if not isinstance(value, bool):
            raise SceneError(f"{where}: expected true or false, got {value!r}")
        return value
    if tp is str:
        if not isinstance(value, str):
            raise SceneError(f"{where}: expected a string, got {value!r}")
        return value
    raise SceneError(f"{where}: unsupported value {value!r}")


def scene_from_dict(data: dict, source: str = "<scene>") -> Scene:
    data = dict(data)
    data.setdefault("name", Path(source).stem)
    try:
        return _build(Scene, data, "")
    except SceneError as e:
        raise SceneError(f"{source}: {e}") from None


def load_scene(path_or_preset: str | Path) -> Scene:
    """A scene from a TOML file, or a shipped preset by name (`preset_names()`)."""
    text_path = Path(path_or_preset)
    if str(path_or_preset) in preset_names():
        text = resources.files("mmhri.sim").joinpath("scenes", f"{path_or_preset}.toml").read_text()
        source = f"{path_or_preset}.toml"
    else:
        try:
            text = text_path.read_text(encoding="utf-8")
        except FileNotFoundError:
            raise SceneError(
                f"{text_path}: no such scene file or preset (presets: {', '.join(preset_names())})"
            ) from None
        except UnicodeDecodeError as e:
            raise SceneError(f"{text_path}: not a UTF-8 text file ({e.reason} at byte {e.start})") from None
        except (IsADirectoryError, PermissionError) as e:
            raise SceneError(f"{text_path}: cannot read ({e.strerror})") from None
        source = str(text_path)
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise SceneError(f"{source}: not valid TOML ({e})") from None
    if not data:
        raise SceneError(f"{source}: empty scene file (see the shipped presets: mmhri sim scenes)")
    return scene_from_dict(data, source)


def preset_names() -> list[str]:
    return sorted(
        p.name.removesuffix(".toml")
        for p in resources.files("mmhri.sim").joinpath("scenes").iterdir()
        if p.name.endswith(".toml")
    )


def scene_to_dict(scene: Scene) -> dict:
    return dataclasses.asdict(scene)
