"""Per-frame weights of the classification's losses (`train.losses`' `class_weight`).

Two reasons a frame's weight differs from 1, which multiply:

- onset (`TrainConfig.onset_weight`): the frames within `onset_s` of a label change, a wave's first
  second, when the 2 s window holds little of it;
- place (`TrainConfig.place_balance`): how rare the place the person stands is in the training
  split. Randomised worlds put the person area 1-4.5 m from the radar (`sim.worlds`), and 87 % of
  the training frames within 1-4.5 m of ground range and 40° of boresight; the few waves nearer,
  further or wider are where the shipped model misses most (docs/results.md, "The
  decision's operating point"). Frames are binned by the root's ground range (PLACE_BIN_M) and
  azimuth (PLACE_BIN_DEG) in the radar frame, and weigh count(bin) ** -balance, capped at
  PLACE_WEIGHT_MAX times the smallest weight and scaled to a mean of 1 over the split. Every frame
  of a bin weighs alike whatever its label, so the balance of static against active at each place
  is kept. The bins are of the recorded roots; the training's rotation augmentation (±20° a clip)
  turns a clip after its weights are read, so a weight follows the place the frame was made at.
  Measured on held-out rooms it moved the active decision's operating point and taught
  nothing about those places (docs/results.md, "Weighing the rare places, and where the range
  window ends").
"""

from __future__ import annotations

import numpy as np
import torch

from mmhri.perception.person_frame import azimuth_cos_sin

PLACE_BIN_M = 0.5
PLACE_BIN_DEG = 10.0
PLACE_WEIGHT_MAX = 8.0  # the rarest place weighs at most this many times the commonest


def onset_weights(since_change: torch.Tensor, onset_weight: float, onset_frames: int) -> torch.Tensor | None:
    """1 + `onset_weight` on the frames less than `onset_frames` after their label began
    (`SplitTensors.since_change`), 1 elsewhere; None when `onset_weight` is 0."""
    if onset_weight == 0:
        return None
    return 1.0 + onset_weight * (since_change < onset_frames).float()


def place_bins(root_m: torch.Tensor) -> tuple[np.ndarray, np.ndarray]:
    """Roots [N, 3] in the radar frame -> their (ground range, azimuth) bin indices [N] each."""
    c, s = azimuth_cos_sin(root_m)
    ground_m = torch.linalg.vector_norm(root_m[:, :2].float(), dim=-1).numpy()
    azimuth_deg = np.degrees(torch.atan2(s, c).numpy())
    return (ground_m // PLACE_BIN_M).astype(np.int64), np.floor(azimuth_deg / PLACE_BIN_DEG).astype(np.int64)


def place_weights(root_m: torch.Tensor, balance: float) -> torch.Tensor:
    """Each frame's weight by how rare its person's place is among the frames of `root_m` [N, 3]
    (the module's docstring): float32 [N], mean 1; 1 everywhere when `balance` is 0, every occupied
    bin the same total weight (up to the cap) when it is 1."""
    if balance == 0:
        return torch.ones(root_m.shape[0])
    r, a = place_bins(root_m)
    _, where, count = np.unique(np.stack([r, a], axis=1), axis=0, return_inverse=True, return_counts=True)
    w = count[where.reshape(-1)].astype(np.float64) ** -balance
    w = np.minimum(w, PLACE_WEIGHT_MAX * w.min())
    return torch.from_numpy(w / w.mean()).float()


def class_weights(
    since_change: torch.Tensor, onset_weight: float, onset_frames: int, place: torch.Tensor | None
) -> torch.Tensor | None:
    """The weights of a batch's scored frames: their onset weights times their place weights
    (`place`, gathered for the same frames [B, T]), None where neither applies."""
    onset = onset_weights(since_change, onset_weight, onset_frames)
    if place is None:
        return onset
    return place if onset is None else onset * place
