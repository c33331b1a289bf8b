"""A learned track of the pose: the habits one frame cannot tell, carried through an episode.

The network's pose is the class's usual pose plus what one frame's features add; it does not know
which hand a person waves with or whether they sit, and those habits are most of its error (the
left-handed subjects 14–15 cm against 9–13 for the right-handed: docs/results.md, "What a pose
prior could know"). One frame's cloud does tell the hand while it moves: the waving hand's
returns are the fast ones, on one side of the person. Around the served root, the sign of their
mean lateral offset names the waving hand in 81–99 % of the wave frames that have such returns
(96–100 % of them; `benchmarks/constant_guess.py --checkpoint`, docs/results.md "The served pose
from a learned pose track"), and a person keeps their hand for the whole episode.

So the pose track is a small GRU over the frames, like the root track (`root_track`), reading
per frame: the network's pose in the radial frame of the served root (`person_frame`), the
class probabilities, and geometric cues of the points around the served root (`pose_cues`):

    hand side  |v|-weighted mean lateral offset x' (m) of the moving returns (|v| > MOVING_MPS)
               within NEAR_M of the root, horizontally; 0 without any
    moving     log(1 + Σ |v|) of those returns (how much the hand side says)
    top        the highest near return's height above the root (m); 0 without any
    near       log(1 + the number of near returns)

and, with `points=E` (`DRPConfig.pose_track_points`), a learned embedding of size E of the
strongest `NEAR_POINTS` returns near the root themselves (`PointEmbedding`: each return's offset
from the root in its radial frame, its radial speed, energy and age, through a shared MLP, max- and
mean-pooled), from which the track can gather over an episode what the four cues do not hold:
how tall the person is, whether they sit, which way they face. It adds a residual to the network's
pose (its last layer starts at zero: a new track serves the network's pose). It is trained after
the network and its root track, on their frozen outputs over whole episodes
(`train_track.train_track(..., pose=True)`). Streaming and batched are the same code.
"""

from __future__ import annotations

from typing import NamedTuple

import torch
from jaxtyping import Bool, Float
from torch import nn

from mmhri.perception.person_frame import from_radial, to_radial

MOVING_MPS = 0.15  # a return this fast (radial speed) moves: a waving hand's, not the still body's
NEAR_M = 1.0  # horizontal distance from the root within which a return is the person's
N_CUES = 4
NEAR_POINTS = 96  # the strongest returns near the root a point-reading track sees (a person's: ~50 a frame)
POINT_FEATURES = 6  # of each: x', y', z' from the root in its radial frame (m), v (m/s), energy and age features


class PointsSeen(NamedTuple):
    """What a pose track reads of the points around the served root, per frame [..., T]."""

    cues: Float[torch.Tensor, "*b q"]  # `pose_cues`
    near: Float[torch.Tensor, "*b k f"]  # the strongest NEAR_POINTS near returns (`near_points`)
    near_mask: Bool[torch.Tensor, "*b k"]

    def frame(self, t: int) -> PointsSeen:
        """The frame t of frames [B, T, ...]."""
        return PointsSeen(self.cues[:, t], self.near[:, t], self.near_mask[:, t])


def points_seen(
    points: Float[torch.Tensor, "b t n f"], mask: Bool[torch.Tensor, "b t n"], root_m: Float[torch.Tensor, "b t 3"]
) -> PointsSeen:
    """The model's point inputs and the served root -> what a pose track reads of them."""
    around = _Around.of(points, mask, root_m)
    return PointsSeen(around.cues(), *around.strongest())


def pose_cues(
    points: Float[torch.Tensor, "b t n f"], mask: Bool[torch.Tensor, "b t n"], root_m: Float[torch.Tensor, "b t 3"]
) -> Float[torch.Tensor, "b t 4"]:
    """The model's point inputs (x, y, z, v, ... : `inputs.point_inputs`) and the served root ->
    the cues above [B, T, N_CUES], float32."""
    return _Around.of(points, mask, root_m).cues()


def near_points(
    points: Float[torch.Tensor, "b t n f"], mask: Bool[torch.Tensor, "b t n"], root_m: Float[torch.Tensor, "b t 3"]
) -> tuple[Float[torch.Tensor, "b t k 6"], Bool[torch.Tensor, "b t k"]]:
    """The strongest NEAR_POINTS returns within NEAR_M of the root, horizontally: x', y', z' (their
    offset from the root in its radial frame, m), v, and the energy and age features as the model's
    inputs carry them (`inputs.point_inputs`); zeros where masked. float32 holding float16 values
    (what the training cache keeps: `train_track`, so a track is served the inputs it learned on)."""
    return _Around.of(points, mask, root_m).strongest()


class _Around(NamedTuple):
    """The points as seen from the served root, computed once for the cues and the near returns."""

    pts: torch.Tensor  # [..., N, POINT_FEATURES] float32
    rel_radial: torch.Tensor  # [..., N, 3]: offsets from the root in its radial frame (m)
    near: torch.Tensor  # [..., N]: within NEAR_M of the root, horizontally, and not padding

    @staticmethod
    def of(points: torch.Tensor, mask: torch.Tensor, root_m: torch.Tensor) -> _Around:
        pts, root = points[..., :POINT_FEATURES].float(), root_m.float()
        rel = pts[..., :3] - root[..., None, :]
        return _Around(pts, to_radial(rel, root), mask & (rel[..., :2].norm(dim=-1) < NEAR_M))

    def cues(self) -> torch.Tensor:
        lateral = self.rel_radial[..., 0]  # x': to the right of the radar->person line
        near, speed = self.near, self.pts[..., 3].abs()
        w = torch.where(near & (speed > MOVING_MPS), speed, torch.zeros_like(speed))
        mass = w.sum(-1)
        side = (w * lateral).sum(-1) / mass.clamp(min=1e-6)
        height = torch.where(near, self.rel_radial[..., 2], torch.full_like(speed, -1e4)).amax(-1)
        n_near = near.sum(-1)
        top = torch.where(n_near > 0, height, torch.zeros_like(height))
        return torch.stack([side, torch.log1p(mass), top, torch.log1p(n_near.float())], dim=-1)

    def strongest(self) -> tuple[torch.Tensor, torch.Tensor]:
        pts, near = self.pts, self.near
        k = min(NEAR_POINTS, pts.shape[-2])
        top = torch.where(near, pts[..., 4], torch.full_like(pts[..., 4], -1e9)).topk(k, dim=-1).indices
        feats = torch.cat([self.rel_radial, pts[..., 3:]], dim=-1)
        feats = feats.gather(-2, top[..., None].expand(*top.shape, POINT_FEATURES))
        kept = near.gather(-1, top)
        feats = torch.where(kept[..., None], feats, torch.zeros_like(feats)).half().float()
        if k < NEAR_POINTS:
            feats = torch.cat([feats, feats.new_zeros(*feats.shape[:-2], NEAR_POINTS - k, POINT_FEATURES)], dim=-2)
            kept = torch.cat([kept, kept.new_zeros(*kept.shape[:-1], NEAR_POINTS - k)], dim=-1)
        return feats, kept


class PointEmbedding(nn.Module):
    """Near returns [..., K, 6] and their mask -> an embedding [..., E]: a shared per-return MLP,
    max- and mean-pooled over the kept returns, with log(1 + their number); zero-input where none."""

    def __init__(self, size: int, width: int = 32):
        super().__init__()
        self.per_point = nn.Sequential(
            nn.Linear(POINT_FEATURES, width), nn.ReLU(inplace=True), nn.Linear(width, width), nn.ReLU(inplace=True)
        )
        self.out = nn.Linear(2 * width + 1, size)

    def forward(self, near: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        f = self.per_point(near.float())
        kept = mask[..., None]
        n = kept.sum(-2).float()
        top = torch.where(kept, f, torch.zeros_like(f)).amax(-2)  # features are >= 0 (ReLU): 0 is the floor
        mean = torch.where(kept, f, torch.zeros_like(f)).sum(-2) / n.clamp(min=1)
        return self.out(torch.cat([top, mean, torch.log1p(n)], -1))


class PoseTrack(nn.Module):
    def __init__(self, n_joints: int, n_classes: int, hidden: int = 32, points: int = 0):
        super().__init__()
        self.n_joints, self.hidden = n_joints, hidden
        self.embedding = PointEmbedding(points) if points else None
        self.n_in = 3 * n_joints + n_classes + N_CUES + points
        self.cell = nn.GRUCell(self.n_in, hidden)
        self.residual = nn.Linear(hidden + self.n_in, 3 * n_joints)
        nn.init.zeros_(self.residual.weight)  # a new track serves the network's pose
        nn.init.zeros_(self.residual.bias)

    def _inputs(self, pose_m: torch.Tensor, p_class: torch.Tensor, seen: PointsSeen) -> torch.Tensor:
        parts = [pose_m.flatten(-2).float(), p_class.float(), seen.cues.float()]
        if self.embedding is not None:
            parts.append(self.embedding(seen.near, seen.near_mask))
        return torch.cat(parts, -1)

    def _cell(self, pose_m: torch.Tensor, x: torch.Tensor, h: torch.Tensor | None) -> tuple[torch.Tensor, torch.Tensor]:
        state = self.cell(x, x.new_zeros(x.shape[0], self.hidden) if h is None else h)
        return pose_m + self.residual(torch.cat([state, x], -1)).view_as(pose_m), state

    def step(
        self,
        pose_m: Float[torch.Tensor, "b j 3"],
        p_class: Float[torch.Tensor, "b c"],
        seen: PointsSeen,
        h: torch.Tensor | None,
    ) -> tuple[Float[torch.Tensor, "b j 3"], torch.Tensor]:
        """One frame: the network's pose in the served root's radial frame, the class
        probabilities and what the track reads of the points (of one frame: [B, ...]) -> (the
        served pose in that frame, the GRU state [B, H])."""
        return self._cell(pose_m, self._inputs(pose_m, p_class, seen), h)

    def forward(
        self,
        pose_m: Float[torch.Tensor, "b t j 3"],
        p_class: Float[torch.Tensor, "b t c"],
        seen: PointsSeen,
        h: torch.Tensor | None = None,
    ) -> tuple[Float[torch.Tensor, "b t j 3"], torch.Tensor | None]:
        """Frames [B, T] in order -> (served poses [B, T, J, 3] in the radial frame, the state after the last)."""
        x = self._inputs(pose_m, p_class, seen)  # every frame's at once: the embedding is per frame
        poses = []
        for t in range(pose_m.shape[1]):
            pose, h = self._cell(pose_m[:, t], x[:, t], h)
            poses.append(pose)
        return torch.stack(poses, 1), h

    def serve(
        self,
        pose_m: Float[torch.Tensor, "b t j 3"],
        p_class: Float[torch.Tensor, "b t c"],
        seen: PointsSeen,
        root_m: Float[torch.Tensor, "b t 3"],
        h: torch.Tensor | None = None,
    ) -> tuple[Float[torch.Tensor, "b t j 3"], torch.Tensor | None]:
        """The network's root-relative poses in the radar frame, with the served roots -> the served
        poses, root-relative in the radar frame, and the state (what evaluation and streaming run)."""
        pose, h = self(to_radial(pose_m, root_m), p_class, seen, h)
        return from_radial(pose, root_m), h
