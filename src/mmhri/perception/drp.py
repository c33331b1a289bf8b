"""DRP: the dual-stream radar perception network with its memory (MSSM).

    RT view  [doppler, range, time] --U-Net--> x_RT ┐
    DT view  [range, doppler, time] --U-Net--> x_DT ├─ [x_RT; x_DT; y_RPC] ─> active (sigmoid)
    4-frame point stack --Point Transformer--> x_RPC ─MSSM over frames─> y_RPC ┘          action (softmax)
                                                               │                          root (3)
                                                               └────────────────────────> pose (8 x 3, root-normalised)

Variants by configuration: `use_rdt=False` (point-cloud only), `use_mssm=False` (Fusion without
memory), `static_class=None` (datasets without a static class: no active head, the action head
covers every class).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import torch
from torch import nn

from mmhri.perception.nets.mssm import MSSM
from mmhri.perception.nets.point_transformer import PointTransformerEncoder
from mmhri.perception.nets.unet import UNetEncoder

POINT_FEATURES = 3  # after xyz: velocity, relative energy, age


@dataclass(frozen=True)
class DRPConfig:
    range_bins: int = 92
    doppler_bins: int = 64  # after max-pooling the RD map's Doppler axis by `doppler_pool`
    doppler_pool: int = 2
    rdt_frames: int = 20
    max_points: int = 256
    n_classes: int = 4
    static_class: int | None = 0
    n_joints: int = 8
    use_rdt: bool = True
    use_points: bool = True
    use_mssm: bool = True
    with_pose: bool = True
    unet_width: int = 16
    feature_dim: int = 64
    point_dim: int = 32
    knn: int = 16

    @property
    def n_action_logits(self) -> int:
        return self.n_classes - (0 if self.static_class is None else 1)

    def as_dict(self) -> dict:
        return asdict(self)


class DRPModel(nn.Module):
    def __init__(self, cfg: DRPConfig):
        super().__init__()
        if not (cfg.use_rdt or cfg.use_points):
            raise ValueError("DRP needs at least one stream")
        self.cfg = cfg
        fused = 0
        if cfg.use_rdt:
            self.rt = UNetEncoder(cfg.doppler_bins, cfg.unet_width, cfg.feature_dim)
            self.dt = UNetEncoder(cfg.range_bins, cfg.unet_width, cfg.feature_dim)
            fused += 2 * cfg.feature_dim
        if cfg.use_points:
            self.rpc = PointTransformerEncoder(POINT_FEATURES, cfg.point_dim, cfg.feature_dim, cfg.knn, n_down=min(64, cfg.max_points))
            self.mssm = MSSM(cfg.feature_dim) if cfg.use_mssm else None
            fused += cfg.feature_dim
        self.fuse = nn.Sequential(nn.Linear(fused, 128), nn.ReLU(inplace=True), nn.Dropout(0.1), nn.Linear(128, 128), nn.ReLU(inplace=True))
        self.active_head = nn.Linear(128, 1) if cfg.static_class is not None else None
        self.action_head = nn.Linear(128, cfg.n_action_logits)
        self.root_head = nn.Linear(128, 3)
        pose_in = cfg.feature_dim if cfg.use_points else 128
        self.pose_head = nn.Sequential(nn.Linear(pose_in, 128), nn.ReLU(inplace=True), nn.Linear(128, cfg.n_joints * 3)) if cfg.with_pose else None

    def encode_frames(self, batch: dict[str, torch.Tensor]) -> tuple[torch.Tensor | None, torch.Tensor | None]:
        """Per-frame features of [B, T, ...] inputs -> (x_rdt [B, T, 2F] or None, x_rpc [B, T, F] or None)."""
        b, t = batch["points_mask"].shape[:2] if "points_mask" in batch else batch["rt"].shape[:2]
        x_rdt = x_rpc = None
        if self.cfg.use_rdt:
            rt = self.rt(batch["rt"].flatten(0, 1))
            dt = self.dt(batch["dt"].flatten(0, 1))
            x_rdt = torch.cat([rt, dt], dim=-1).reshape(b, t, -1)
        if self.cfg.use_points:
            x_rpc = self.rpc(batch["points"].flatten(0, 1), batch["points_mask"].flatten(0, 1)).reshape(b, t, -1)
        return x_rdt, x_rpc

    def heads(self, x_rdt, y_rpc) -> dict[str, torch.Tensor]:
        parts = [p for p in (x_rdt, y_rpc) if p is not None]
        z = self.fuse(torch.cat(parts, dim=-1))
        out = {"action_logits": self.action_head(z), "root_m": self.root_head(z)}
        if self.active_head is not None:
            out["active_logit"] = self.active_head(z)[..., 0]
        if self.pose_head is not None:
            pose_in = y_rpc if y_rpc is not None else z
            out["pose_m"] = self.pose_head(pose_in).reshape(*pose_in.shape[:-1], self.cfg.n_joints, 3)
        return out

    def forward(self, batch: dict[str, torch.Tensor], h0: torch.Tensor | None = None) -> dict[str, torch.Tensor]:
        """Inputs [B, T, ...] (see `mmhri.perception.inputs`) -> outputs [B, T, ...] and the MSSM state `h`."""
        x_rdt, x_rpc = self.encode_frames(batch)
        h = None
        y_rpc = x_rpc
        if x_rpc is not None and self.mssm is not None:
            y_rpc, h = self.mssm(x_rpc, h0)
        out = self.heads(x_rdt, y_rpc)
        out["h"] = h
        return out


def predicted_class(out: dict[str, torch.Tensor], cfg: DRPConfig) -> torch.Tensor:
    """Class index per frame: static unless p_active >= 0.5, else the most likely action."""
    act = out["action_logits"].argmax(-1)
    if cfg.static_class is None:
        return act
    non_static = [c for c in range(cfg.n_classes) if c != cfg.static_class]
    mapped = torch.as_tensor(non_static, device=act.device)[act]
    return torch.where(out["active_logit"] >= 0, mapped, torch.full_like(mapped, cfg.static_class))
