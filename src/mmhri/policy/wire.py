"""The wire, typed: what a robot sends (`Observation`, with its `RadarPayload`) and what it gets
back (`Reply`), one msgpack map each way (`mmhri.policy.codec`, openpi's websocket protocol).

They are `TypedDict`s, not classes with their own encoding: on the wire and inside a policy they
stay the plain maps that openpi's `BasePolicy.infer(obs: dict) -> dict` passes around, so an
openpi client or policy needs nothing from mmHRI; the types tell a reader and the type checker
which keys exist and what they hold. Shapes are in the comments (`Float[...]` style):

    Observation["state"]    float [14]             joint positions (`policy.protocol` layout)
    Observation["images"]   {cam: uint8 [3, 224, 224]}
    RadarPayload["adc"]     int16 [words of one frame] (DCA1000 layout)   — raw, or processed:
    RadarPayload["rd_db"]   float [range, doppler] (dB), ["points"] float [K, 5], ["valid"] bool [K]
    Reply["actions"]        float [horizon ≥ 20, 14]

`parse_radar` checks a payload once, where it arrives, and gives a `RadarFrame` the server
hands to the session: every malformed field is one `ObservationError` naming the key.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NotRequired, Required, TypedDict

import numpy as np

from mmhri.dsp.pointcloud import POINT_COLUMNS
from mmhri.errors import MmhriError

POINT_FIELDS = len(POINT_COLUMNS)  # x, y, z (m), radial velocity (m/s), energy (dB)


class ObservationError(MmhriError):
    """A malformed or wrong-typed observation (answered with an error frame by the server)."""


class RadarPayload(TypedDict, total=False):
    """obs["radar"]: one radar frame, raw ("adc") or processed ("rd_db", "points", "valid")."""

    adc: np.ndarray  # int16 [n_words]
    rd_db: np.ndarray  # float [range, doppler]
    points: np.ndarray  # float [K, 5]
    valid: np.ndarray  # bool [K]
    t_s: float  # the client's clock: kept for logs, never compared with the server's
    received: float  # share of the frame's bytes that arrived (1.0 by default)
    complete: bool  # older clients: False means received = 0


class Observation(TypedDict, total=False):
    """One observation (ALOHA layout, as openpi's pi0.5 expects)."""

    state: Required[np.ndarray]  # float [14]
    images: dict[str, np.ndarray]  # IMAGE_KEYS -> uint8 [3, 224, 224]
    prompt: str  # the user's task text (the server turns it into the instruction)
    instruction: dict  # the structured `RobotInstruction` (built-in policies read it)
    task: np.ndarray  # float [8], the simulator's table state (the scripted expert only)
    radar: RadarPayload
    robot_event: str  # e.g. "delivered", "retrieved" (`reasoning`)
    action: np.ndarray  # float [14]: a teleoperated robot's own command (`serve --record` keeps it)


class Reply(TypedDict):
    """The answer to one observation."""

    actions: np.ndarray  # float [horizon, 14]
    instruction: dict  # the `RobotInstruction` the policy acted on
    human_state: dict  # `perception.state.state_dict` of the latest state
    server_timing: NotRequired[
        dict[str, float]
    ]  # ms: queue, infer, perception, policy, prev_total (the server adds it)


@dataclass(frozen=True)
class RadarFrame:
    """A checked `RadarPayload`: `adc` for a raw frame, else `points` / `valid` (and `rd_db`)."""

    received: float
    t_s: float | None
    adc: np.ndarray | None = None
    rd_db: np.ndarray | None = None
    points: np.ndarray | None = None
    valid: np.ndarray | None = None


def _number(x: object) -> bool:
    return isinstance(x, int | float | np.integer | np.floating) and not isinstance(x, bool | np.bool_)


def parse_radar(radar: object) -> RadarFrame | None:
    """obs["radar"] (or None when absent) -> `RadarFrame`; `ObservationError` names a bad key."""
    if radar is None:
        return None
    if not isinstance(radar, dict):
        raise ObservationError("observation['radar'] must be a map with 'adc' or 'rd_db'/'points'/'valid'")
    t_s = radar.get("t_s")
    t_s = float(t_s) if _number(t_s) and np.isfinite(t_s) else None  # pyright: ignore[reportArgumentType]
    received = radar.get("received", 1.0 if radar.get("complete", True) else 0.0)
    if not _number(received) or not 0 <= received <= 1:  # pyright: ignore[reportOperatorIssue]
        raise ObservationError(
            "observation['radar']['received'] must be a number in [0, 1] (the share of the frame's bytes received)"
        )
    received = float(received)  # pyright: ignore[reportArgumentType]
    if "adc" in radar:
        adc = np.asarray(radar["adc"])
        if adc.dtype != np.int16:
            raise ObservationError(f"observation['radar']['adc'] must be int16 words, got {adc.dtype}")
        return RadarFrame(received, t_s, adc=adc.reshape(-1))
    if "points" not in radar or "valid" not in radar:
        raise ObservationError("observation['radar'] must be a map with 'adc' or 'rd_db'/'points'/'valid'")
    points, valid = np.asarray(radar["points"]), np.asarray(radar["valid"])
    if points.ndim != 2 or points.shape[1] != POINT_FIELDS or points.dtype.kind not in "fiu":
        raise ObservationError(
            f"observation['radar']['points'] must be numbers of shape [K, {POINT_FIELDS}], got "
            f"{points.dtype}{list(points.shape)}"
        )
    if valid.shape != points.shape[:1] or valid.dtype != bool:
        raise ObservationError(
            f"observation['radar']['valid'] must be bool [{points.shape[0]}] (one per point), got "
            f"{valid.dtype}{list(valid.shape)}"
        )
    rd_db = radar.get("rd_db")
    if rd_db is not None:
        rd_db = np.asarray(rd_db)
        if rd_db.ndim != 2 or rd_db.dtype.kind != "f":
            raise ObservationError(
                f"observation['radar']['rd_db'] must be float [range, doppler], got {rd_db.dtype}{list(rd_db.shape)}"
            )
        if not np.isfinite(rd_db).all():
            raise ObservationError("observation['radar']['rd_db'] has NaN or inf")
    points = points.astype(np.float32)
    if not np.isfinite(points).all():
        raise ObservationError("observation['radar']['points'] has NaN or inf")
    return RadarFrame(received, t_s, rd_db=rd_db, points=points, valid=valid)
