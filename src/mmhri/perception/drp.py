"""DRP: the dual-stream radar perception network with its memory (MSSM).

    RT view  [doppler, range, time] --U-Net--> x_RT ┐
    DT view  [range, doppler, time] --U-Net--> x_DT ├─ [x_RT; x_DT; y_RPC] ─> active (sigmoid)
    4-frame point stack --Point Transformer--> x_RPC ─MSSM over frames─> y_RPC ┘          action (softmax)
                              │                   ▲                 │                      root (3) + σ
                              └─ where: p_att ────┘                 └────────────────────> pose (8 x 3, root-normalised)

Localisation (`locate=True`): a score per Point-Transformer centre, softmax over the valid
centres, gives an attention-weighted position p_att in the radar frame — the network learns which
returns are the person (moving, body-shaped) and which are walls, curtain, arms and ghosts. p_att
and whether the frame had points enter the MSSM with the point feature, so the memory carries
where the person was through frames with no person return (a still person behind a curtain).
The root is p_att plus a learned offset (from the fused feature, which holds the memory), and a
σ head estimates the root's error (metres) for reasoning to threshold.

The pose (`pose_points=True`) also reads the points around the person (`PersonPool`): a few
attention heads over the per-point features pool each point's feature together with its position
relative to p_att, so the arms' returns enter the pose as offsets from the person rather than as
positions in the room, diluted by a pool over walls, curtain and ghosts. The pose head predicts in
the person's radial frame (`pose_frame="radial"`, `mmhri.perception.person_frame`) and is turned
into the radar frame by the estimated root's azimuth: a person who faces the robot has the same
pose there wherever they stand. The person pooling then reads the points' offsets in that frame too.

The pose prior (`pose_prior=True`): the pose head predicts a residual on the training poses'
per-class median in the pose frame, mixed by the frame's class probabilities. The pose prototypes
(`pose_prototypes=K`) replace it: K prototype poses (k-means of the training poses in the pose
frame), mixed by a learned choice over them (`pose_choice`, trained on the prototype nearest the
true pose), so the prior can tell what the class does not — a seated person's hands, the hand
that waves.

The root's offset (`root_points=True`) also reads the points around p_att through a pooling of its
own (`root_pool`, the same form as the pose's): the returns of the person's body as offsets from
p_att in p_att's radial frame, so where the attention lands off the body (a curtain, a wall ghost)
the head sees by how much and in which direction. The offset is predicted in that radial frame
and turned back into the radar frame by p_att's azimuth.

The root's own attention (`root_attention=True`, with `root_points`): a second score per point
(`root_where`, over the same per-point features) gives the root its own anchor p_root, learned on
the root loss alone (and on p_root's own distance to the person), so the root can land on the body
where p_att — trained with the classification, which it feeds through the memory — lands in front
of it (p_att is 42-117 cm short in range on the test splits, docs/results.md). The root's pooling
then reads the offsets from p_root, and the root is p_root plus the offset. p_att, the memory and
the classification are unchanged.

The root's range off the RT stream (`root_range=True`): the person's range read off the RT
U-Net's last decoder map (`RangeReadout`: a softmax over its range bins, learned on the root's
slant range), given to the root's heads as its excess over the anchor's range and how peaked it
is: the range-time map sees the person's motion over the whole window, where the anchor is a
blend of the 4-frame stack's points (and lands short, on clutter in front of the person).

The served root (`root_track=True`): a learned track (`root_track.RootTrack`) over the frames
decides how much of each frame's root to take, from what the frame says of it (σ, p_active, the
RT range's agreement); the served paths (`streaming.Perceiver`, `evaluate.predict_split`) run it
after the forward pass, where the root hold runs without it, and it is trained after the network
on its frozen outputs (`train_track`). The served pose (`pose_track=True`, with a root track): a
learned track (`pose_track.PoseTrack`) adds to the network's pose what the episode so far says of
the person's habits (the waving hand: cues of the points around the served root), run after the
root track on the same paths and trained after it (`train_track.train_track(..., pose=True)`).

Three RDT streams (`rdt_stream`): "window", the paper's — each U-Net reads the whole 20-frame
view (range x time, Doppler x time) and recomputes it every frame; two frame-wise ones, where each
frame's range and Doppler profiles are encoded once (`encode_rd_frames`) and a network reads the
window of cached frame encodings (`window_rdt`), so a streaming step encodes one frame, not 20:
"frames" — 1D U-Nets pool each profile to a vector, a temporal network reads the 20 vectors;
"profiles" — each profile becomes a 4x shorter feature profile (`ProfileEncoder`), and a 2D
network (`WindowMapEncoder`) reads the window's feature profiles as a time x space map, which
keeps the range-time streak of a wave that a pooled vector loses.

Variants by configuration: `use_rdt=False` (point-cloud only), `use_mssm=False` (Fusion without
memory), `static_class=None` (datasets without a static class: no active head, the action head
covers every class).
"""

from __future__ import annotations

import copy
import math
from dataclasses import asdict, dataclass
from typing import NamedTuple

import torch
from torch import nn

from mmhri.errors import InvalidConfig, check_fields
from mmhri.labels import N_JOINTS
from mmhri.perception.nets.mssm import MEMORY_FORMS, MSSM
from mmhri.perception.nets.point_transformer import PointTransformerBlock, PointTransformerEncoder, knn
from mmhri.perception.nets.unet import (
    ProfileEncoder,
    TemporalEncoder,
    UNetEncoder,
    WindowMapEncoder,
)
from mmhri.perception.person_frame import from_radial, to_radial
from mmhri.perception.pose_track import PoseTrack
from mmhri.perception.root_track import RootTrack, evidence_size

POINT_FEATURES = 3  # after xyz: velocity, relative energy, age
RDT_STREAMS = ("window", "frames", "profiles")
FRAMEWISE_STREAMS = ("frames", "profiles")  # the streams fed per-frame RD maps (`inputs.frame_maps`)
POSE_FRAMES = ("radar", "radial")
RANGE_FEATURES = 2  # what the root's heads read of the RT range (`root_range`): its excess over the anchor's, how sure


# the overrides that drop a model's pose track (a retrained network or root track makes it stale)
NO_POSE_TRACK = {"pose_track": False, "pose_track_points": 0}


@dataclass(frozen=True)
class DRPConfig:
    range_bins: int = 92
    doppler_bins: int = 64  # after max-pooling the RD map's Doppler axis by `doppler_pool`
    doppler_pool: int = 2
    rdt_frames: int = 20
    max_points: int = 256
    n_classes: int = 4
    static_class: int | None = 0
    n_joints: int = N_JOINTS
    use_rdt: bool = True
    use_points: bool = True
    use_mssm: bool = True
    with_pose: bool = True
    unet_width: int = 16
    feature_dim: int = 64
    point_dim: int = 32
    knn: int = 16
    locate: bool = True  # root = attention-weighted point position + offset, with σ (needs points)
    head_dropout: float = 0.1  # in the fused head, while training
    rdt_stream: str = "window"  # the paper's 2D U-Nets over the whole window, "frames" or "profiles" (see above)
    memory: str = "paper"  # the MSSM's state update, "paper" or "bounded" (a running mean: `nets.mssm`)
    pose_points: bool = True  # the pose also from the points around the person (`PersonPool`; needs locate)
    pose_frame: str = (
        "radial"  # the pose head's frame: "radar", or "radial" (turned by the root's azimuth: `person_frame`)
    )
    root_points: bool = False  # the root's offset also from the points around p_att (`root_pool`; needs locate)
    root_attention: bool = False  # the root anchored on its own point attention (`root_where`; needs root_points)
    root_features: bool = False  # the root's attention and pooling read per-point features of their own (`root_embed`,
    # `root_block`: the Point Transformer's first stage, a copy trained on the root alone; needs root_attention)
    root_range: bool = False  # the root's heads also read the person's range off the RT U-Net's map (`range_read`;
    # needs locate and the window stream)
    range_first_m: float = 0.0  # the RD maps' range axis: the first bin's range (m) and the bins' spacing (m)
    range_step_m: float = 0.0  # (0: not recorded; root_range needs it)
    root_track: bool = False  # the served root from a learned track over the frames (`root_track`; needs locate),
    # in place of the root hold; trained after the network on its frozen outputs (`train_track`)
    track_hidden: int = 16  # the track's GRU state size
    pose_track: bool = False  # the served pose from a learned track over the frames (`pose_track`: the habits one
    # frame cannot tell, from cues of the points around the served root; needs root_track and with_pose), trained
    # after the root track on the frozen outputs (`train_track.train_track(..., pose=True)`)
    pose_track_hidden: int = 32  # its GRU state size
    pose_track_points: int = 0  # E > 0: the pose track also reads the points near the served root themselves,
    # through a learned embedding of size E (`pose_track.PointEmbedding`); 0: its four cues of them only
    pose_prior: bool = False  # the pose as a residual on a prior: the training poses' per-class median in the pose
    # frame (`pose_prior_m`, set by training), weighted by the frame's class probabilities (`class_probabilities`)
    pose_prototypes: int = 0  # K > 0: the pose as a residual on a mixture of K prototype poses (k-means of the
    # training poses in the pose frame, `pose_prototypes_m`, set by training), weighted by a learned choice
    # (`pose_choice`, trained on the nearest prototype): the poses a class alone cannot tell (sitting, the left hand)
    point_rank_db_per_decade: float = 0.0  # the input cap (`max_points` of the 4-frame stack) keeps the strongest
    # points by energy + this x log10(range / 1 m) (`inputs.point_inputs`): 0 energy alone, 40 the R^4 undone
    active_offset: float = 0.0  # the served decision's logit offsets (`decision_logits`): added to the active
    action_offsets: tuple[float, ...] = ()  # logit and to each non-static action's logit (empty: none) before the
    # class is decided and its probabilities served; chosen on validation worlds (`mmhri calibrate`, `calibrate`),
    # reset by a fine-tune; the tracks and the pose prior read the network's own logits, as they were trained

    def __post_init__(self) -> None:
        positive = (
            "range_bins",
            "doppler_bins",
            "doppler_pool",
            "rdt_frames",
            "max_points",
            "n_classes",
            "n_joints",
            "unet_width",
            "feature_dim",
            "point_dim",
            "knn",
        )
        checks = {name: getattr(self, name) >= 1 for name in positive}
        checks["static_class"] = self.static_class is None or 0 <= self.static_class < self.n_classes
        checks["head_dropout"] = 0 <= self.head_dropout < 1
        checks["rdt_stream"] = self.rdt_stream in RDT_STREAMS
        checks["memory"] = self.memory in MEMORY_FORMS
        checks["pose_frame"] = self.pose_frame in POSE_FRAMES
        checks["root_attention"] = not self.root_attention or (self.root_points and self.locate and self.use_points)
        checks["root_features"] = not self.root_features or self.root_attention
        checks["root_range"] = not self.root_range or (
            self.locate and self.use_points and self.use_rdt and self.rdt_stream == "window"
        )
        checks["range_step_m"] = self.range_step_m > 0 if self.root_range else self.range_step_m >= 0
        checks["root_track"] = not self.root_track or self.locate
        checks["track_hidden"] = self.track_hidden >= 1
        checks["pose_track"] = not self.pose_track or (self.root_track and self.with_pose)
        checks["pose_track_hidden"] = self.pose_track_hidden >= 1
        checks["pose_track_points"] = self.pose_track_points >= 0 and (self.pose_track or not self.pose_track_points)
        checks["point_rank_db_per_decade"] = 0 <= self.point_rank_db_per_decade <= 80
        checks["pose_prior"] = not self.pose_prior or self.with_pose
        checks["pose_prototypes"] = self.pose_prototypes == 0 or (
            self.pose_prototypes >= 2 and self.with_pose and not self.pose_prior
        )
        object.__setattr__(self, "action_offsets", tuple(float(x) for x in self.action_offsets))  # JSON: a list
        checks["active_offset"] = math.isfinite(self.active_offset) and (
            self.active_offset == 0 or self.static_class is not None  # no active logit without a static class
        )
        checks["action_offsets"] = len(self.action_offsets) in (0, self.n_action_logits) and all(
            math.isfinite(x) for x in self.action_offsets
        )
        check_fields(self, checks)
        if not (self.use_rdt or self.use_points):
            raise InvalidConfig("DRPConfig: needs at least one stream (use_rdt or use_points)")

    @property
    def n_action_logits(self) -> int:
        return self.n_classes - (0 if self.static_class is None else 1)

    def as_dict(self) -> dict:
        return asdict(self)


def _point_score(point_dim: int) -> nn.Sequential:
    """A score per point from its features [.., N, C] -> [.., N, 1] (an attention over the points)."""
    return nn.Sequential(nn.Linear(point_dim, point_dim), nn.ReLU(inplace=True), nn.Linear(point_dim, 1))


def _attended(score: torch.Tensor, pts: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """Scores [B, N], positions [B, N, 3], mask [B, N] -> the softmax-weighted position [B, 3]
    over the valid points (zeros where there are none)."""
    w = torch.softmax(score.masked_fill(~mask, -1e9), dim=-1) * mask
    return (w[..., None] * pts).sum(1)


class PersonPool(nn.Module):
    """Per-point features [N, C] and positions relative to the person [N, 3] -> [heads · dim]:
    each head a softmax over the valid points of its own score, pooling an MLP of (feature,
    relative position). An empty cloud gives zeros."""

    def __init__(self, point_dim: int, heads: int = 4, dim: int = 32):
        super().__init__()
        self.score = nn.Linear(point_dim, heads)
        self.phi = nn.Sequential(nn.Linear(point_dim + 3, 64), nn.ReLU(inplace=True), nn.Linear(64, dim))
        self.out_dim = heads * dim

    def forward(self, feat: torch.Tensor, rel_m: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        """feat [B, N, C], rel_m [B, N, 3], mask [B, N] -> [B, heads · dim]."""
        w = torch.softmax(self.score(feat).masked_fill(~mask[..., None], -1e9), dim=1) * mask[..., None]
        return torch.einsum("bnh,bnd->bhd", w, self.phi(torch.cat([feat, rel_m], -1))).flatten(1)


class RangeReadout(nn.Module):
    """Where along range the person is, read off the RT U-Net's last decoder map [N, C, R, T]:
    a score per range bin from the map's newest frame, its maximum and its mean over the window
    (two convolutions along range), a softmax over the bins -> (the expected bin [N], fractional;
    the largest bin probability [N]: how sure). The window's maximum keeps the range where a
    person who has stopped was last moving."""

    def __init__(self, channels: int, hidden: int = 32):
        super().__init__()
        self.score = nn.Sequential(
            nn.Conv1d(3 * channels, hidden, 5, padding=2), nn.ReLU(inplace=True), nn.Conv1d(hidden, 1, 5, padding=2)
        )

    def forward(self, rt_map: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        x = torch.cat([rt_map[..., -1], rt_map.amax(-1), rt_map.mean(-1)], dim=1)
        p = torch.softmax(self.score(x)[:, 0].float(), dim=-1)
        bins = torch.arange(p.shape[-1], dtype=p.dtype, device=p.device)
        return (p * bins).sum(-1), p.amax(-1)


class PointCodes(NamedTuple):
    """What the point stream gives the rest of the model, per frame [B, T, ...]; None where not built."""

    x_rpc: torch.Tensor  # the Point Transformer's pooled feature [F]
    where: torch.Tensor | None  # p_att xyz (m, radar frame) + has-points [4]
    person: torch.Tensor | None  # the points around the person, for the pose (`person_pool`)
    around_root: torch.Tensor | None  # the points around the root's anchor in its radial frame (`root_pool`)
    root_anchor: torch.Tensor | None  # the root's own anchor p_root xyz + has-points [4] (`root_where`)


class DRPModel(nn.Module):
    def __init__(self, cfg: DRPConfig):
        super().__init__()
        if not (cfg.use_rdt or cfg.use_points):
            raise ValueError("DRP needs at least one stream")
        self.cfg = cfg
        fused = 0
        self.framewise = cfg.use_rdt and cfg.rdt_stream in FRAMEWISE_STREAMS
        self.profiles = cfg.use_rdt and cfg.rdt_stream == "profiles"
        if self.profiles:
            self.rt = ProfileEncoder(cfg.doppler_bins, cfg.unet_width)
            self.dt = ProfileEncoder(cfg.range_bins, cfg.unet_width)
            self._profile_channels = c = self.rt.out_channels  # both encoders': their width
            self.rt_time = WindowMapEncoder(c, cfg.feature_dim)
            self.dt_time = WindowMapEncoder(c, cfg.feature_dim)
        elif cfg.use_rdt:
            dims = 1 if self.framewise else 2
            self.rt = UNetEncoder(cfg.doppler_bins, cfg.unet_width, cfg.feature_dim, dims)
            self.dt = UNetEncoder(cfg.range_bins, cfg.unet_width, cfg.feature_dim, dims)
            if self.framewise:
                self.rt_time = TemporalEncoder(cfg.feature_dim, cfg.feature_dim)
                self.dt_time = TemporalEncoder(cfg.feature_dim, cfg.feature_dim)
        if cfg.use_rdt:
            fused += 2 * cfg.feature_dim
        if cfg.use_points:
            self.rpc = PointTransformerEncoder(
                POINT_FEATURES, cfg.point_dim, cfg.feature_dim, cfg.knn, n_down=min(64, cfg.max_points)
            )
            self.mssm = MSSM(cfg.feature_dim, cfg.memory) if cfg.use_mssm else None
            fused += cfg.feature_dim
        self.locating = cfg.locate and cfg.use_points
        if self.locating:
            self.where = _point_score(cfg.point_dim)
            self.mem_in = nn.Linear(cfg.feature_dim + 4, cfg.feature_dim) if cfg.use_mssm else None
        self.person_pool = PersonPool(cfg.point_dim) if self.locating and cfg.with_pose and cfg.pose_points else None
        self.root_pool = PersonPool(cfg.point_dim) if self.locating and cfg.root_points else None
        self.root_where = _point_score(cfg.point_dim) if self.root_pool is not None and cfg.root_attention else None
        own = self.root_where is not None and cfg.root_features
        self.root_embed = copy.deepcopy(self.rpc.embed) if own else None
        self.root_block = PointTransformerBlock(cfg.point_dim, cfg.knn) if own else None
        self.range_read = RangeReadout(cfg.unet_width) if cfg.root_range else None
        self.track = RootTrack(evidence_size(cfg.root_range), cfg.track_hidden) if cfg.root_track else None
        self.pose_track = (
            PoseTrack(cfg.n_joints, cfg.n_classes, cfg.pose_track_hidden, cfg.pose_track_points)
            if cfg.pose_track
            else None
        )
        self.fuse = nn.Sequential(
            nn.Linear(fused, 128),
            nn.ReLU(inplace=True),
            nn.Dropout(cfg.head_dropout),
            nn.Linear(128, 128),
            nn.ReLU(inplace=True),
        )
        self.active_head = nn.Linear(128, 1) if cfg.static_class is not None else None
        self.action_head = nn.Linear(128, cfg.n_action_logits)
        if self.locating:
            root_in = 128 + 4 + (self.root_pool.out_dim if self.root_pool is not None else 0)
            root_in += RANGE_FEATURES if self.range_read is not None else 0
            self.root_head = nn.Sequential(nn.Linear(root_in, 64), nn.ReLU(inplace=True), nn.Linear(64, 3))
            self.sigma_head = nn.Linear(root_in, 1)
        else:
            self.root_head = nn.Linear(128, 3)
        pose_in = (
            (cfg.feature_dim if cfg.use_points else 0) + 128
            if self.locating
            else (cfg.feature_dim if cfg.use_points else 128)
        ) + (self.person_pool.out_dim if self.person_pool is not None else 0)
        self.pose_head = (
            nn.Sequential(nn.Linear(pose_in, 128), nn.ReLU(inplace=True), nn.Linear(128, cfg.n_joints * 3))
            if cfg.with_pose
            else None
        )
        self.pose_prior_m: torch.Tensor | None
        self.pose_prototypes_m: torch.Tensor | None
        k, with_prior = cfg.pose_prototypes, cfg.pose_prior  # both need with_pose (`DRPConfig` checks)
        self.register_buffer("pose_prior_m", torch.zeros(cfg.n_classes, cfg.n_joints, 3) if with_prior else None)
        self.register_buffer("pose_prototypes_m", torch.zeros(k, cfg.n_joints, 3) if k else None)
        # which prototypes the frame's pose is like: logits [K]; starts even (its last layer at zero)
        self.pose_choice = (
            nn.Sequential(nn.Linear(pose_in, 128), nn.ReLU(inplace=True), nn.Linear(128, k)) if k else None
        )
        if self.pose_head is not None and (with_prior or k):  # the head starts as its prior: last layer at zero
            for last in [self.pose_head[-1]] + ([self.pose_choice[-1]] if self.pose_choice is not None else []):
                assert isinstance(last, nn.Linear)
                nn.init.zeros_(last.weight)
                nn.init.zeros_(last.bias)

    def for_streaming(self) -> DRPModel:
        """An inference copy for one frame at a time: batch norms folded into the RDT networks'
        convolutions (`fuse_for_inference` of each), the point attention's three input layers as
        one. Same outputs within float rounding."""
        m = copy.deepcopy(self).eval()
        if self.cfg.use_points:
            m.rpc.fuse_for_inference()
        if m.root_block is not None:
            m.root_block.attn.fuse_for_inference()
        if self.cfg.use_rdt:
            m.rt.fuse_for_inference()
            m.dt.fuse_for_inference()
        if self.framewise:
            m.rt_time.fuse_for_inference()
            m.dt_time.fuse_for_inference()
        return m

    def encode_points(self, points: torch.Tensor, mask: torch.Tensor, poolings: bool = True) -> PointCodes:
        """Point stacks [B, T, N, 6] -> `PointCodes` [B, T, ...]; `poolings=False`: what the memory
        reads only (x_rpc and p_att; the person's and the root's poolings not run)."""
        b, t = mask.shape[:2]
        pts, msk = points.flatten(0, 1), mask.flatten(0, 1)
        idx = knn(pts[..., :3], msk, self.cfg.knn)
        x1 = self.rpc.per_point(pts, msk, idx)
        x, _, m = self.rpc.centres(pts, msk, x1, idx)
        x_rpc = self.rpc.pool(x, m).reshape(b, t, -1)
        if not self.locating:
            return PointCodes(x_rpc, None, None, None, None)
        xyz = pts[..., :3]
        has = msk.any(-1, keepdim=True).float()
        p_att = _attended(self.where(x1)[..., 0], xyz, msk) * has
        x_person = x_root = root_anchor = None
        rel_radial = None  # the points' offsets from p_att in its radial frame, computed once for both poolings
        if poolings and (self.person_pool is not None or (self.root_pool is not None and self.root_where is None)):
            rel = xyz - p_att[:, None]
            rel_radial = to_radial(rel, p_att)
            if self.person_pool is not None:  # the points as the pose head sees the person: offsets from p_att
                rel_pose = rel_radial if self.cfg.pose_frame == "radial" else rel
                x_person = (self.person_pool(x1, rel_pose, msk) * has).reshape(b, t, -1)
        if poolings and self.root_pool is not None:  # the points around the root's anchor, in the anchor's radial frame
            x1_root = x1
            if self.root_embed is not None and self.root_block is not None:  # the root's own point features
                x1_root = self.root_block(self.root_embed(pts) * msk[..., None], xyz, msk, idx)
            if self.root_where is not None:  # the root's own anchor
                anchor = _attended(self.root_where(x1_root)[..., 0], xyz, msk) * has
                root_anchor = torch.cat([anchor, has], dim=-1).reshape(b, t, 4)
                rel_radial = to_radial(xyz - anchor[:, None], anchor)
            assert rel_radial is not None  # from p_att above, or from the root's anchor
            x_root = (self.root_pool(x1_root, rel_radial, msk) * has).reshape(b, t, -1)
        where = torch.cat([p_att, has], dim=-1).reshape(b, t, 4)
        return PointCodes(x_rpc, where, x_person, x_root, root_anchor)

    def encode_rdt(self, rt: torch.Tensor, dt: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor | None]:
        """The window stream: RT/DT views [B, T, ...] -> (x_rdt [B, T, 2F], the person's range off
        the RT map [B, T, 2]: metres and how sure (`RangeReadout`), None without `root_range`)."""
        b, t = rt.shape[:2]
        assert isinstance(self.rt, UNetEncoder)  # the window stream's
        x_rt, rt_map = self.rt.encode(rt.flatten(0, 1))
        x_rdt = torch.cat([x_rt, self.dt(dt.flatten(0, 1))], dim=-1).reshape(b, t, -1)
        if self.range_read is None:
            return x_rdt, None
        bin_, sure = self.range_read(rt_map)
        range_m = self.cfg.range_first_m + self.cfg.range_step_m * bin_
        return x_rdt, torch.stack([range_m, sure], dim=-1).reshape(b, t, 2)

    def encode_rd_frames(self, maps: torch.Tensor) -> torch.Tensor:
        """A frame-wise stream, first half: normalised RD maps [B, L, R, D'] (`inputs.frame_maps`)
        -> per-frame encodings [B, L, E] (range profile with Doppler channels; Doppler profile with
        range channels): E = 2F for "frames", the two flattened feature profiles for "profiles".
        Each frame on its own: computed once per frame when streaming."""
        b, n = maps.shape[:2]
        x = maps.flatten(0, 1)
        parts = [self.rt(x.transpose(1, 2)), self.dt(x)]  # [BL, C, L'] each
        if self.profiles:  # stored [L', C], channels fastest: a window of them is a channels-last image
            parts = [p.transpose(1, 2) for p in parts]
        return torch.cat([p.flatten(1) for p in parts], dim=-1).reshape(b, n, -1)

    def window_rdt(self, frame_feats: torch.Tensor) -> torch.Tensor:
        """A frame-wise stream, second half: per-frame encodings [B, T + W − 1, E] -> x_rdt
        [B, T, 2F], frame t read over the W = `rdt_frames` frames ending at it."""
        w = self.cfg.rdt_frames
        win = frame_feats.unfold(1, w, 1).transpose(-1, -2)  # [B, T, W, E]
        b, t = win.shape[:2]
        flat = win.flatten(0, 1)
        if self.profiles:  # a frame's encoding: RT [R/4, C] then DT [D'/4, C], flattened
            c = self._profile_channels
            n_range = ProfileEncoder.out_length(self.cfg.range_bins) * c
            rt = flat[..., :n_range].unflatten(-1, (-1, c))  # [BT, W, R/4, C]
            dt = flat[..., n_range:].unflatten(-1, (-1, c))  # [BT, W, D'/4, C]
            x = torch.cat([self.rt_time(rt.permute(0, 3, 1, 2)), self.dt_time(dt.permute(0, 3, 1, 2))], dim=-1)
        else:
            f = self.cfg.feature_dim
            x = torch.cat([self.rt_time(flat[..., :f]), self.dt_time(flat[..., f:])], dim=-1)
        return x.reshape(b, t, -1)

    def heads(
        self, x_rdt, y_rpc, where=None, x_person=None, x_root=None, root_anchor=None, rt_range=None
    ) -> dict[str, torch.Tensor]:
        parts = [p for p in (x_rdt, y_rpc) if p is not None]
        z = self.fuse(torch.cat(parts, dim=-1))
        out = {"action_logits": self.action_head(z)}
        if self.locating:
            assert where is not None  # a locating model encodes points, which give `where`
            anchor = where if root_anchor is None else root_anchor  # p_att, or the root's own (`root_where`)
            read = [z, anchor] + ([] if x_root is None else [x_root])
            if rt_range is not None:
                # the RT range beyond the anchor's (the radial offset, were the RT right), and how sure
                read += [rt_range[..., :1] - anchor[..., :3].norm(dim=-1, keepdim=True), rt_range[..., 1:]]
                out["root_range_m"], out["root_range_sure"] = rt_range[..., 0], rt_range[..., 1]
            zw = torch.cat(read, dim=-1)
            offset = self.root_head(zw)
            if self.root_pool is not None:  # predicted in the anchor's radial frame, as its points were read
                offset = from_radial(offset[..., None, :], anchor[..., :3])[..., 0, :]
            out["root_m"] = anchor[..., :3] + offset
            if root_anchor is not None:
                out["root_anchor"] = root_anchor
            out["root_sigma_m"] = nn.functional.softplus(self.sigma_head(zw)[..., 0]) + 0.01
        else:
            out["root_m"] = self.root_head(z)
        if self.active_head is not None:
            out["active_logit"] = self.active_head(z)[..., 0]
        if self.pose_head is not None:
            pose_in = y_rpc if y_rpc is not None else z
            if self.locating:
                extra = [p for p in (y_rpc, x_person) if p is not None]
                pose_in = torch.cat([z, *extra], dim=-1)
            pose = self.pose_head(pose_in).reshape(*pose_in.shape[:-1], self.cfg.n_joints, 3)
            if self.pose_prior_m is not None:  # a residual on the prior of the classes the frame likely is
                probs = class_probabilities(out, self.cfg).detach()  # the pose's loss does not train the classes
                pose = pose + torch.einsum("...c,cjk->...jk", probs, self.pose_prior_m)
            if self.pose_choice is not None and self.pose_prototypes_m is not None:  # on the prototypes it is like
                logits = self.pose_choice(pose_in)
                out["pose_choice_logits"] = logits
                pose = pose + torch.einsum("...k,kjc->...jc", logits.softmax(-1), self.pose_prototypes_m)
            if self.cfg.pose_frame == "radial":  # turned by the estimated root's azimuth; no gradient into the root
                pose = from_radial(pose, out["root_m"].detach())
            out["pose_m"] = pose
        return out

    def forward(
        self, batch: dict[str, torch.Tensor], h0: torch.Tensor | None = None, head_frames: int | None = None
    ) -> dict[str, torch.Tensor]:
        """Inputs [B, T, ...] (see `mmhri.perception.inputs`) -> outputs [B, T', ...] and the MSSM state `h`.

        The point stream and the memory run over all T frames; the RDT stream and the heads over
        the last `head_frames` (all by default: T' = T). Training uses this for burn-in: the
        memory sees a long clip, the expensive U-Nets only the frames that are scored, and the
        batch's RT/DT views may hold just those frames.
        """
        x_rpc = where = x_person = x_root = root_anchor = h = None
        if self.cfg.use_points:
            pts, mask = batch["points"], batch["points_mask"]
            burn = pts.shape[1] - head_frames if head_frames is not None and self.training else 0
            if burn > 0:  # truncated BPTT: the encoder learns on scored frames, the memory on all
                with torch.no_grad():
                    early = self.encode_points(pts[:, :burn], mask[:, :burn], poolings=False)
                codes = self.encode_points(pts[:, burn:], mask[:, burn:])  # the heads' frames
                x_rpc = torch.cat([early.x_rpc, codes.x_rpc], 1)
                where = None if codes.where is None or early.where is None else torch.cat([early.where, codes.where], 1)
            else:
                codes = self.encode_points(pts, mask)
                x_rpc, where = codes.x_rpc, codes.where
            x_person, x_root, root_anchor = codes.person, codes.around_root, codes.root_anchor
        y_rpc = x_rpc
        if x_rpc is not None and self.mssm is not None:
            if self.locating:
                assert self.mem_in is not None and where is not None  # built and encoded together
                x_mem = self.mem_in(torch.cat([x_rpc, where], -1))
            else:
                x_mem = x_rpc
            y_rpc, h = self.mssm(x_mem, h0)
        if head_frames is not None:
            y_rpc = None if y_rpc is None else y_rpc[:, -head_frames:]
            where = None if where is None else where[:, -head_frames:]
            x_person = None if x_person is None else x_person[:, -head_frames:]
            x_root = None if x_root is None else x_root[:, -head_frames:]
            root_anchor = None if root_anchor is None else root_anchor[:, -head_frames:]
        x_rdt = rt_range = None
        if self.framewise:
            if "rd_frame_features" in batch:  # streaming: the window's frames, each encoded when it arrived
                feats = batch["rd_frame_features"]
            else:
                maps = batch["rd_frames"]  # [B, T' + W − 1, R, D']: every map of the scored frames' windows
                n_out = maps.shape[1] - self.cfg.rdt_frames + 1
                if head_frames is not None and n_out > head_frames:
                    maps = maps[:, n_out - head_frames :]
                feats = self.encode_rd_frames(maps)
            x_rdt = self.window_rdt(feats)
        elif self.cfg.use_rdt:
            rt, dt = batch["rt"], batch["dt"]
            if head_frames is not None and rt.shape[1] > head_frames:
                rt, dt = rt[:, -head_frames:], dt[:, -head_frames:]
            x_rdt, rt_range = self.encode_rdt(rt, dt)
        out = self.heads(x_rdt, y_rpc, where, x_person, x_root, root_anchor, rt_range)
        if h is not None:
            out["h"] = h
        return out


def decision_logits(out: dict[str, torch.Tensor], cfg: DRPConfig) -> dict[str, torch.Tensor]:
    """The class logits the served decision reads: the network's (`out`) with the config's offsets
    added (`DRPConfig.active_offset`, `action_offsets`; none: the network's own)."""
    served = {"action_logits": out["action_logits"]}
    if cfg.action_offsets:
        served["action_logits"] = served["action_logits"] + torch.tensor(
            cfg.action_offsets, dtype=out["action_logits"].dtype, device=out["action_logits"].device
        )
    if "active_logit" in out:
        served["active_logit"] = out["active_logit"] + cfg.active_offset
    return served


def class_probabilities(out: dict[str, torch.Tensor], cfg: DRPConfig) -> torch.Tensor:
    """Each class's probability per frame [..., n_classes] from the logits in `out` (the network's
    own: the pose prior and pose track read these): static 1 − p_active, each action p_active ×
    its softmax share (the action softmax alone without a static class)."""
    share = out["action_logits"].softmax(-1)
    if cfg.static_class is None:
        return share
    p_active = torch.sigmoid(out["active_logit"])[..., None]
    moving = p_active * share
    c = cfg.static_class
    return torch.cat([moving[..., :c], 1 - p_active, moving[..., c:]], dim=-1)


def class_of(active_logit: torch.Tensor | None, action_logits: torch.Tensor, static_class: int | None) -> torch.Tensor:
    """The decision rule, on logits as served: static unless the active logit is at least 0
    (p_active >= 0.5), else the action with the largest logit (without a static class: that
    action). Class index per frame."""
    act = action_logits.argmax(-1)
    if static_class is None or active_logit is None:
        return act
    non_static = [c for c in range(action_logits.shape[-1] + 1) if c != static_class]
    mapped = torch.as_tensor(non_static, device=act.device)[act]
    return torch.where(active_logit >= 0, mapped, torch.full_like(mapped, static_class))


def predicted_class(out: dict[str, torch.Tensor], cfg: DRPConfig) -> torch.Tensor:
    """The served class index per frame: `class_of` the network's logits with the config's
    offsets (`decision_logits`)."""
    served = decision_logits(out, cfg)
    return class_of(served.get("active_logit"), served["action_logits"], cfg.static_class)
