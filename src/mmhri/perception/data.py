"""A dataset split in memory as tensors, cut into clips of consecutive frames for training.

Every frame of an episode is the end of a window: its RDT window (20 frames, padded with the
episode's first frame at the start) and its 4-frame point stack. A clip is T consecutive frames
of one episode, so the MSSM learns across time; a batch is several clips. For the frame-wise RDT
stream a clip carries each RD map of its windows once (T + 19 maps), not one window per frame.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import torch

from mmhri.data.format import Dataset
from mmhri.data.loader import window_index
from mmhri.dsp.pointcloud import POINT_STACK_FRAMES, stack_ages
from mmhri.dsp.rdt import RDT_FRAMES
from mmhri.errors import MmhriError
from mmhri.perception.drp import FRAMEWISE_STREAMS, DRPConfig
from mmhri.perception.inputs import frame_floor_db, frame_maps, point_inputs, rdt_views


def frames_since_change(action: np.ndarray, first: np.ndarray) -> np.ndarray:
    """Per frame of concatenated episodes (labels `action` [N], each frame's episode's first
    frame `first` [N]): frames since its label began, 0 on the frame of a change (an episode's
    first frame counts as one: its window holds nothing before it either). int64 [N]."""
    idx = np.arange(action.size)
    change = (idx == first) | (action != np.roll(action, 1))
    return idx - np.maximum.accumulate(np.where(change, idx, 0))


def has_roots(dataset: Dataset, episode_ids: list[str]) -> bool:
    """Whether the episodes carry the person's root, read off the first alone: a check in a moment,
    before minutes of loading or predicting (`SplitTensors` holds none if any episode lacks a pose)."""
    return not episode_ids or "root_m" in dataset.load(episode_ids[0], keys=("root_m",))


class SplitTensors:
    """All frames of the episodes of a split, concatenated, with per-frame episode bookkeeping."""

    def __init__(
        self,
        dataset: Dataset,
        split: str | list[str],
        max_points: int = 256,
        need_rd: bool = True,
        doppler_pool: int = 2,
        rdt_frames: int = RDT_FRAMES,
        episode_ids: list[str] | None = None,
        rdt_stream: str = "window",
        on_load: Callable[[int, int], None] | None = None,
        point_rank_db_per_decade: float = 0.0,
    ):
        """`episode_ids`: only these episodes of the split (a quick evaluation), in this order;
        `on_load(done, total)` after each episode is read (a progress bar)."""
        self.doppler_pool, self.rdt_frames, self.rdt_stream = doppler_pool, rdt_frames, rdt_stream
        splits = [split] if isinstance(split, str) else list(split)
        ids = [ep for s in splits for ep in dataset.episodes(s)]
        if episode_ids is not None:
            unknown = sorted(set(episode_ids) - set(ids))
            if unknown:
                raise MmhriError(f"{dataset.root}: episodes {', '.join(unknown[:3])} are not in split {split}")
            ids = list(episode_ids)
        if not ids:
            raise MmhriError(f"{dataset.root}: split {split} has no episodes")
        parts = {k: [] for k in ("rd", "points", "points_valid", "action", "root_m", "joints_m")}
        first, length = [], []
        start = 0
        self.episode_ids = ids
        self.has_rd = need_rd
        self.has_pose = True
        for done, ep in enumerate(ids, 1):
            a = dataset.load(ep)
            n = len(a["action"])
            if need_rd and "rd" not in a:
                raise MmhriError(f"{dataset.root}: episode {ep} has no RD maps; use a point-cloud-only method")
            if "joints_m" not in a:
                self.has_pose = False
            for k in parts:
                if k in a:
                    if k in ("rd", "points") and not np.isfinite(a[k]).all():
                        raise MmhriError(f"{dataset.root}: episode {ep}: NaN or inf in {k}")
                    parts[k].append(a[k])
            first.append(np.full(n, start))
            length.append(np.full(n, n))
            start += n
            if on_load is not None:
                on_load(done, len(ids))
        self.rd: torch.Tensor | None = None
        self.floor: torch.Tensor | None = None
        if need_rd:
            self.rd = torch.from_numpy(np.concatenate(parts["rd"]).astype(np.float16))
            self.floor = torch.cat([frame_floor_db(c) for c in torch.split(self.rd, 1024)])
        widest = max(p.shape[1] for p in parts["points"])  # episodes may keep different K: pad with invalid rows

        def padded(x: np.ndarray) -> np.ndarray:
            return (
                x if x.shape[1] == widest else np.pad(x, [(0, 0), (0, widest - x.shape[1])] + [(0, 0)] * (x.ndim - 2))
            )

        self.points = torch.from_numpy(np.concatenate([padded(p) for p in parts["points"]]).astype(np.float32))
        self.valid = torch.from_numpy(np.concatenate([padded(v) for v in parts["points_valid"]]))
        self.action = torch.from_numpy(np.concatenate(parts["action"]).astype(np.int64))
        self.root = (
            torch.from_numpy(np.concatenate(parts["root_m"]).astype(np.float32))
            if self.has_pose and parts["root_m"]
            else None
        )
        self.joints = (
            torch.from_numpy(np.concatenate(parts["joints_m"]).astype(np.float32))
            if self.has_pose and parts["joints_m"]
            else None
        )
        self.first = torch.from_numpy(np.concatenate(first))
        self.length = torch.from_numpy(np.concatenate(length))
        self.since_change = torch.from_numpy(frames_since_change(self.action.numpy(), self.first.numpy()))
        self.max_points, self.point_rank_db_per_decade = max_points, point_rank_db_per_decade
        self.n_frames = int(self.action.numel())

    @classmethod
    def for_model(
        cls,
        dataset: Dataset,
        split: str | list[str],
        cfg: DRPConfig,
        episode_ids: list[str] | None = None,
        on_load: Callable[[int, int], None] | None = None,
    ) -> SplitTensors:
        """The split as the model with `DRPConfig` `cfg` reads it (points kept, RD maps, window)."""
        return cls(
            dataset,
            split,
            cfg.max_points,
            need_rd=cfg.use_rdt,
            doppler_pool=cfg.doppler_pool,
            rdt_frames=cfg.rdt_frames,
            episode_ids=episode_ids,
            rdt_stream=cfg.rdt_stream,
            on_load=on_load,
            point_rank_db_per_decade=cfg.point_rank_db_per_decade,
        )

    def clip_starts(self, clip_len: int) -> np.ndarray:
        """Global frame indices where a clip of `clip_len` fits inside its episode."""
        idx = np.arange(self.n_frames)
        end_of_ep = (self.first + self.length).numpy()
        return idx[idx + clip_len <= end_of_ep]

    def episode_slices(self) -> list[tuple[str, slice]]:
        out, f = [], 0
        for ep in self.episode_ids:
            n = int(self.length[f])
            out.append((ep, slice(f, f + n)))
            f += n
        return out

    def windows(self, end: torch.Tensor, length: int) -> tuple[torch.Tensor, torch.Tensor]:
        """Global frame indices [..., length] of the window ending at each global frame `end`
        (`data.loader.window_index`: the episode's first frame repeated before it) and a mask
        of the real frames."""
        ends = end.numpy()
        idx, real = window_index(ends, length, self.first.numpy()[ends])
        return torch.from_numpy(idx), torch.from_numpy(real)

    def batch(
        self, frames: torch.Tensor, scored: int | None = None
    ) -> tuple[dict[str, torch.Tensor], dict[str, torch.Tensor]]:
        """Inputs and targets for global frame indices `frames` [B, T].

        `scored`: only the last `scored` frames get RT/DT views and targets (burn-in training:
        the point stream and the memory see all T frames).
        """
        inputs: dict[str, torch.Tensor] = {}
        tail = frames if scored is None else frames[:, -scored:]
        window = self.windows
        if self.rd is not None and self.floor is not None and self.rdt_stream in FRAMEWISE_STREAMS:
            # the scored frames are consecutive: their windows together are one window of T + W − 1 maps
            span, _ = window(tail[:, -1], tail.shape[1] + self.rdt_frames - 1)
            inputs["rd_frames"] = frame_maps(self.rd[span], self.floor[span], self.doppler_pool)
        elif self.rd is not None and self.floor is not None:
            win, _ = window(tail, self.rdt_frames)
            inputs["rt"], inputs["dt"] = rdt_views(self.rd[win], self.floor[win], self.doppler_pool)
        n = POINT_STACK_FRAMES
        st, ok = window(frames, n)  # [B, T, 4]
        pts = self.points[st]  # [B, T, 4, K, 5]
        valid = self.valid[st] & ok[..., None]
        age = torch.from_numpy(stack_ages(n)).reshape(1, 1, n, 1, 1).expand(*pts.shape[:-1], 1)
        stack = torch.cat([pts, age], dim=-1).flatten(-3, -2)
        inputs["points"], inputs["points_mask"] = point_inputs(
            stack, valid.flatten(-2), self.max_points, n, self.point_rank_db_per_decade
        )
        targets = {"action": self.action[tail], "since_change": self.since_change[tail]}
        if self.root is not None and self.joints is not None:
            targets["root_m"] = self.root[tail]
            targets["pose_m"] = self.joints[tail] - self.root[tail][..., None, :]
        return inputs, targets
