"""Windows cut at load time: the 20-frame RDT tensor and the 4-frame point stack ending at a frame.

`WindowDataset` indexes every frame of a split that has a full history (`min_history` frames,
default the RDT length) and returns numpy arrays; the perception layer wraps it for PyTorch.
Pose targets come root-normalised (joint − root), as the model predicts them.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

from mmhri.data.format import Dataset
from mmhri.dsp.pointcloud import POINT_STACK_FRAMES, stack_frames
from mmhri.dsp.rdt import RDT_FRAMES


def cut_window(
    arrays: dict[str, np.ndarray], end: int, rdt_frames: int = RDT_FRAMES, stack: int = POINT_STACK_FRAMES
) -> dict[str, np.ndarray]:
    """The inputs and labels of the window ending at frame `end` of one episode's arrays."""
    out: dict[str, np.ndarray] = {}
    if "rd" in arrays:
        start = end - rdt_frames + 1
        idx = np.clip(np.arange(start, end + 1), 0, None)  # before the first frame: repeat it
        out["rdt"] = arrays["rd"][idx]
        out["rdt_valid"] = np.arange(start, end + 1) >= 0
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
