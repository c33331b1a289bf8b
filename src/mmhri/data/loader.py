"""Windows cut at load time: the 20-frame RDT tensor and the 4-frame point stack ending at a frame.

The convention, defined once (`window_index`): the window of W frames ending at frame `end`
holds frames end − W + 1 .. end; before the episode's first frame the first frame is repeated
and flagged as not real. `WindowDataset` (numpy, a window at a time: for users of any framework)
and the training tensors (`mmhri.perception.data.SplitTensors`, batches of clips) both cut by it.
Pose targets come root-normalised (joint − root), as the model predicts them.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

from mmhri.data.format import Dataset
from mmhri.dsp.pointcloud import POINT_STACK_FRAMES, stack_frames
from mmhri.dsp.rdt import RDT_FRAMES


def window_index(end: int | np.ndarray, frames: int, first: int | np.ndarray = 0) -> tuple[np.ndarray, np.ndarray]:
    """Frame indices [..., frames] of the window ending at each `end` (an int or an integer array
    of any shape; `first`: each one's episode start, broadcast like `end`), and which of them are
    real frames (False where the window reaches back before `first`, which is repeated there)."""
    raw = np.asarray(end)[..., None] - frames + 1 + np.arange(frames)
    start = np.asarray(first)[..., None]
    return np.maximum(raw, start), raw >= start


def cut_window(
    arrays: dict[str, np.ndarray], end: int, rdt_frames: int = RDT_FRAMES, stack: int = POINT_STACK_FRAMES
) -> dict[str, np.ndarray]:
    """The inputs and labels of the window ending at frame `end` of one episode's arrays."""
    out: dict[str, np.ndarray] = {}
    if "rd" in arrays:
        idx, out["rdt_valid"] = window_index(end, rdt_frames)
        out["rdt"] = arrays["rd"][idx]
    lo = max(0, end - stack + 1)
    pts, mask = stack_frames(arrays["points"][lo : end + 1], arrays["points_valid"][lo : end + 1], stack)
    out["points"], out["points_mask"] = pts, mask
    out["action"] = np.asarray(arrays["action"][end], np.int64)
    if "root_m" in arrays:
        out["root_m"] = arrays["root_m"][end]
    if "joints_m" in arrays:
        root = arrays["root_m"][end] if "root_m" in arrays else 0.0
        out["pose_m"] = arrays["joints_m"][end] - root
    return out


class WindowDataset:
    """All windows of a split: `ds[i]` -> dict of arrays (see `cut_window`)."""

    def __init__(
        self,
        dataset: Dataset | str,
        split: str,
        rdt_frames: int = RDT_FRAMES,
        stack: int = POINT_STACK_FRAMES,
        min_history: int | None = None,
        cache_episodes: int = 8,
    ):
        self.dataset = dataset if isinstance(dataset, Dataset) else Dataset(dataset)
        self.rdt_frames, self.stack = rdt_frames, stack
        first = rdt_frames - 1 if min_history is None else max(0, min_history - 1)
        self.index = [
            (ep, end) for ep in self.dataset.episodes(split) for end in range(first, self.dataset.meta(ep)["n_frames"])
        ]
        self._load = lru_cache(maxsize=cache_episodes)(self.dataset.load)

    def __len__(self) -> int:
        return len(self.index)

    def __getitem__(self, i: int) -> dict[str, np.ndarray]:
        ep, end = self.index[i]
        return cut_window(self._load(ep), end, self.rdt_frames, self.stack)

    def labels(self) -> np.ndarray:
        """Action label of every window, int64 [len]."""
        out = np.empty(len(self), np.int64)
        for k, (ep, end) in enumerate(self.index):
            out[k] = self._load(ep)["action"][end]
        return out
