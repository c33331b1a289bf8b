"""The independent safety channel: a non-learned proximity check on the radar point cloud.

The learned root can be wrong (a room the model never saw, a person it lost behind a curtain).
This check does not use the network at all: it counts the radar returns of the last
`window_frames` frames that are

- inside the safety distance (horizontal range from the radar),
- moving (|radial velocity| ≥ `min_speed_mps`: static clutter is already removed by the DSP,
  and a slowly fluttering curtain or a still wall residue stays below this speed),
- outside the robot's own volumes (`exclude_m`: boxes in the radar frame around its arms'
  workspace and its table, whose motion is the robot's own),
- at least `min_snr_db` above the frame's noise floor where the floor is known (the session's own
  DSP): the check keeps the 12 dB threshold it was measured with, whatever threshold the model's
  cloud was made with (a cloud's cells are its strongest, so those above 12 dB of an 8 dB cloud
  are exactly the 12 dB cloud),

and trips when at least `min_points` such returns are found. A trip pauses the robot for at
least `hold_s`, whatever the network says (`StageTracker.hold_pause`). Its false-pause rate and
its hit rate on the test worlds are measured by `benchmarks/proximity.py` (docs/results.md).
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass

import numpy as np
from jaxtyping import Bool, Float

# the energy threshold (dB above the noise floor) of the clouds this check was measured on: the DSP's
# default (`dsp.pointcloud.DEFAULT_THRESHOLD_DB`, equal: tested; reasoning does not import the DSP)
MEASURED_SNR_DB = 12.0

# x0, x1, y0, y1, z0, z1 (m, radar frame): the robot's two arms reach ~0.65 m forward of the chest
# and work down to the table top; the table itself (static) does not produce moving returns.
ROBOT_VOLUME_M = ((-0.9, 0.9, -0.5, 0.75, -0.9, 0.6),)


@dataclass(frozen=True)
class ProximityConfig:
    enabled: bool = True
    min_speed_mps: float = 0.15
    min_points: int = 4
    window_frames: int = 2
    hold_s: float = 1.0
    min_snr_db: float = MEASURED_SNR_DB  # returns this far above the noise floor count (where it is known)
    exclude_m: tuple[tuple[float, float, float, float, float, float], ...] = ROBOT_VOLUME_M

    def __post_init__(self) -> None:
        if (
            self.min_speed_mps < 0
            or self.min_points < 1
            or self.window_frames < 1
            or self.hold_s < 0
            or self.min_snr_db < 0
        ):
            raise ValueError(
                "ProximityConfig: min_speed_mps >= 0, min_points >= 1, window_frames >= 1, hold_s >= 0 and "
                "min_snr_db >= 0 are required"
            )
        for box in self.exclude_m:
            if len(box) != 6 or box[0] > box[1] or box[2] > box[3] or box[4] > box[5]:
                raise ValueError(
                    f"ProximityConfig: exclude_m box {box} must be (x0, x1, y0, y1, z0, z1) with each min <= max"
                )


def near_returns(
    points: Float[np.ndarray, "k 5"],
    valid: Bool[np.ndarray, " k"],
    safety_distance_m: float,
    cfg: ProximityConfig,
    noise_floor_db: float | None = None,
) -> int:
    """How many returns of one frame (points [K, 5], valid [K]) are moving, inside the safety
    distance, outside the robot's own volumes and, with the frame's `noise_floor_db`, at least
    `min_snr_db` above it."""
    if noise_floor_db is not None and np.isfinite(noise_floor_db):
        valid = valid & ~(points[:, 4] < noise_floor_db + cfg.min_snr_db)  # (a non-finite energy stays: a doubt)
    p = points[valid]
    if p.size == 0:
        return 0
    finite = np.isfinite(p).all(axis=1)
    p = p[finite]
    close = np.hypot(p[:, 0], p[:, 1]) < safety_distance_m
    moving = np.abs(p[:, 3]) >= cfg.min_speed_mps
    own = np.zeros(len(p), bool)
    for x0, x1, y0, y1, z0, z1 in cfg.exclude_m:
        own |= (p[:, 0] >= x0) & (p[:, 0] <= x1) & (p[:, 1] >= y0) & (p[:, 1] <= y1) & (p[:, 2] >= z0) & (p[:, 2] <= z1)
    return int((close & moving & ~own).sum()) + int((~finite).sum())  # a non-finite return is a doubt: it counts


class ProximityCheck:
    """Feed every frame's point cloud; `update` says whether the returns trip the check."""

    def __init__(self, cfg: ProximityConfig, safety_distance_m: float):
        self.cfg, self.safety_distance_m = cfg, safety_distance_m
        self._counts: deque[int] = deque(maxlen=cfg.window_frames)

    def reset(self) -> None:
        self._counts.clear()

    def update(
        self, points: Float[np.ndarray, "k 5"], valid: Bool[np.ndarray, " k"], noise_floor_db: float | None = None
    ) -> str | None:
        """The pause reason if the check trips on this frame, else None (`noise_floor_db`: the
        frame's, where the DSP that made the cloud is known)."""
        if not self.cfg.enabled:
            return None
        self._counts.append(near_returns(points, valid, self.safety_distance_m, self.cfg, noise_floor_db))
        n = sum(self._counts)
        if n >= self.cfg.min_points:
            return (
                f"{n} moving radar returns inside the {self.safety_distance_m:.2f} m safety distance (proximity check)"
            )
        return None
