"""The human state the perception layer hands to reasoning (DESIGN.md)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class HumanState:
    """One frame's estimate.

    p_active: probability that a non-static action is present; p_action: probabilities over the
    non-static actions (azimuth wave, radial wave, body move); root_m [3] and joints_m [8, 3]
    (absolute, radar frame); valid: False when the estimate must not be trusted (no radar points
    in the last 4 frames, an incomplete or corrupt frame) — `reason` says why; root_sigma_m: the
    model's estimate of its root error (metres; NaN from a model without a σ head); quality: the
    share of the radar frame's bytes that arrived (lost packets are zero-filled; 1.0: complete),
    which reasoning thresholds.
    """

    timestamp_s: float
    p_active: float
    p_action: np.ndarray
    root_m: np.ndarray
    joints_m: np.ndarray
    valid: bool
    n_points: int = 0
    reason: str = ""
    root_sigma_m: float = float("nan")
    quality: float = 1.0

    @classmethod
    def invalid(cls, timestamp_s: float, reason: str) -> HumanState:
        """A state that must not be acted on (no radar, a camera that cannot see, ...)."""
        return cls(
            timestamp_s,
            0.0,
            np.full(3, 1 / 3, np.float32),
            np.zeros(3, np.float32),
            np.zeros((8, 3), np.float32),
            False,
            0,
            reason,
        )

    @property
    def action(self) -> int:
        """Most likely class: 0 static, else 1 + the most likely non-static action."""
        return 0 if self.p_active < 0.5 else 1 + int(np.argmax(self.p_action))
