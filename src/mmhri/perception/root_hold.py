"""Holding the root through frames that cannot place the person: the most trusted recent estimate.

The network's root is good while the person moves (their returns survive clutter removal) and
poor while they stand still behind a curtain (few or no person returns: the estimate drifts to
walls and ghosts; docs/results.md, "Root tracking"). Its σ head knows this. So every frame the
tracker keeps the estimate with the smallest *aged* σ:

    σ_held ← σ_held + growth · dt;   if σ_t < σ_held:  (root, σ)_held ← (root_t, σ_t)

and reports the held root with σ_held: the error of a past estimate grows with the time since, as
far as the person may have moved. A Kalman filter was tried first and is worse: the network's
errors are correlated over seconds (the same wrong cluster persists), so averaging them makes a
confident wrong answer and lags a walking person.

`HOLD_GROWTH_MPS` was chosen on training worlds (clear_train + random_train) among 0.05–1 m/s; the
σ it reports stays calibrated on the test worlds (share of frames within 2σ, docs/results.md).
The independent proximity check (`mmhri.reasoning.proximity`) guards against a person who walks
up faster than the held σ grows.
"""

from __future__ import annotations

import numpy as np
from jaxtyping import Float, Integer

HOLD_GROWTH_MPS = 0.1  # how fast a held root's σ grows (m/s)


class RootHold:
    """Streaming: `step(root_m [3], sigma_m, dt_s)` -> (held root [3], held σ). `reset()` per person."""

    def __init__(self, growth_mps: float = HOLD_GROWTH_MPS):
        if not (np.isfinite(growth_mps) and growth_mps >= 0):
            raise ValueError(f"root hold growth must be a finite speed >= 0 m/s, got {growth_mps}")
        self.growth_mps = float(growth_mps)
        self.reset()

    def reset(self) -> None:
        self._root: np.ndarray | None = None
        self._sigma_m = float("inf")

    def step(self, root_m: np.ndarray, sigma_m: float, dt_s: float = 0.1) -> tuple[np.ndarray, float]:
        sigma_m = float(sigma_m)
        if self._root is not None:
            self._sigma_m += self.growth_mps * max(float(dt_s), 0.0)
        if self._root is None or not (sigma_m >= self._sigma_m):  # NaN σ (no σ head): always take the new one
            self._root, self._sigma_m = np.array(root_m, np.float32), sigma_m
        return self._root.copy(), self._sigma_m


def hold_roots(
    root_m: Float[np.ndarray, "f 3"],
    sigma_m: Float[np.ndarray, " f"],
    episode: Integer[np.ndarray, " f"],
    dt_s: float = 0.1,
    growth_mps: float = HOLD_GROWTH_MPS,
) -> tuple[Float[np.ndarray, "f 3"], Float[np.ndarray, " f"]]:
    """Batched: roots [F, 3] and σ [F] of consecutive frames, episode id [F] (the hold restarts at
    each new episode) -> (held roots [F, 3], held σ [F]). Equals `RootHold` frame by frame."""
    hold = RootHold(growth_mps)
    out_root, out_sigma = np.empty_like(root_m, dtype=np.float32), np.empty(len(root_m), np.float32)
    for i in range(len(root_m)):
        if i == 0 or episode[i] != episode[i - 1]:
            hold.reset()
        out_root[i], out_sigma[i] = hold.step(root_m[i], sigma_m[i], dt_s)
    return out_root, out_sigma
