"""Baselines, re-implemented in PyTorch and trained/evaluated on the same windows as DRP.

- RadHAR (Singh et al., 2019): per-frame voxel grids 10 x 32 x 32 of the point cloud over a 2 s
  window (a fixed metric grid, not the original per-frame min/max), a time-distributed 3D CNN and
  a bidirectional LSTM.
- WaveMan-style: the Range-Time view through a CNN with squeeze-and-excitation channel attention.
- AGCN (Shi et al., 2019) over the 8-joint skeleton sequence of the window, fed either by a
  simulated camera (true joints + detection noise; no output where a curtain hides the person:
  the RGB reference) or by per-frame poses from a point-cloud model (PointTransformer + AGCN).

All classify the window ending at each frame into the dataset's classes (HAR only).
"""

from __future__ import annotations

import numpy as np
import torch
from torch import nn

from mmhri.dsp.rdt import RDT_FRAMES
from mmhri.labels import BONES, N_JOINTS
from mmhri.perception.data import SplitTensors
from mmhri.perception.inputs import rdt_views

# Fixed metric voxel grid (radar frame): x right, y boresight, z up (radar at z = 0).
VOXEL_BOUNDS_M = ((-2.5, 2.5), (0.5, 5.0), (-1.6, 1.4))
VOXEL_SHAPE = (32, 32, 10)  # x, y, z cells
CAMERA_NOISE_M = 0.03


def voxelize(points: torch.Tensor, valid: torch.Tensor) -> torch.Tensor:
    """points [..., K, 5], valid [..., K] -> occupancy counts [..., 1, Z, Y, X] on the fixed grid."""
    lead = points.shape[:-2]
    cells = []
    for a, (lo, hi) in enumerate(VOXEL_BOUNDS_M):
        n = VOXEL_SHAPE[a]
        cells.append(((points[..., a] - lo) / (hi - lo) * n).floor().long())
    inside = valid.clone()
    for a, c in enumerate(cells):
        inside &= (c >= 0) & (c < VOXEL_SHAPE[a])
    nx, ny, nz = VOXEL_SHAPE
    flat = (cells[2].clamp(0, nz - 1) * ny + cells[1].clamp(0, ny - 1)) * nx + cells[0].clamp(0, nx - 1)
    grid = torch.zeros(*lead, nz * ny * nx)
    grid.scatter_add_(-1, flat, inside.float())
    return grid.reshape(*lead, 1, nz, ny, nx)


class RadHARNet(nn.Module):
    def __init__(self, n_classes: int):
        super().__init__()
        self.cnn = nn.Sequential(
            nn.Conv3d(1, 8, 3, stride=(1, 2, 2), padding=1),
            nn.ReLU(inplace=True),
            nn.Conv3d(8, 16, 3, stride=2, padding=1),
            nn.ReLU(inplace=True),
            nn.Conv3d(16, 16, 3, stride=2, padding=1),
            nn.ReLU(inplace=True),
            nn.AdaptiveMaxPool3d((1, 4, 4)),
        )
        self.proj = nn.Linear(16 * 16, 64)
        self.lstm = nn.LSTM(64, 32, batch_first=True, bidirectional=True)
        self.out = nn.Sequential(nn.Dropout(0.3), nn.Linear(64, n_classes))

    def forward(self, vox: torch.Tensor) -> torch.Tensor:
        b, t = vox.shape[:2]
        f = self.proj(self.cnn(vox.flatten(0, 1)).flatten(1)).relu().reshape(b, t, -1)
        y, _ = self.lstm(f)
        return self.out(y[:, -1])


class SEBlock(nn.Module):
    def __init__(self, c_in: int, c_out: int):
        super().__init__()
        self.conv = nn.Sequential(nn.Conv2d(c_in, c_out, 3, padding=1), nn.BatchNorm2d(c_out), nn.ReLU(inplace=True))
        self.se = nn.Sequential(
            nn.Linear(c_out, max(c_out // 4, 4)),
            nn.ReLU(inplace=True),
            nn.Linear(max(c_out // 4, 4), c_out),
            nn.Sigmoid(),
        )

    def forward(self, x):
        x = self.conv(x)
        return x * self.se(x.mean((2, 3)))[..., None, None]


class WaveManNet(nn.Module):
    """RT view [B, D', R, T] -> class logits."""

    def __init__(self, doppler_channels: int, n_classes: int):
        super().__init__()
        self.net = nn.Sequential(
            SEBlock(doppler_channels, 32),
            nn.MaxPool2d(2, ceil_mode=True),
            SEBlock(32, 64),
            nn.MaxPool2d(2, ceil_mode=True),
            SEBlock(64, 64),
        )
        self.out = nn.Sequential(nn.Dropout(0.3), nn.Linear(128, n_classes))

    def forward(self, rt):
        x = self.net(rt)
        return self.out(torch.cat([x.mean((2, 3)), x.amax((2, 3))], 1))


class AdaptiveGraphConv(nn.Module):
    """Spatial graph convolution with A_k + B_k (learned) + C_k (data-dependent), k over 3 subsets."""

    def __init__(self, c_in: int, c_out: int, adjacency: torch.Tensor):
        super().__init__()
        self.register_buffer("A", adjacency)  # [3, J, J]
        self.B = nn.Parameter(torch.zeros_like(adjacency))
        self.theta = nn.Conv2d(c_in, 8, 1)
        self.phi = nn.Conv2d(c_in, 8, 1)
        self.conv = nn.ModuleList(nn.Conv2d(c_in, c_out, 1) for _ in range(adjacency.shape[0]))
        self.bn = nn.BatchNorm2d(c_out)
        self.res = nn.Conv2d(c_in, c_out, 1) if c_in != c_out else nn.Identity()

    def forward(self, x):  # x [B, C, T, J]
        emb = torch.einsum("bctj,bctk->bjk", self.theta(x), self.phi(x)) / x.shape[2]
        c = torch.softmax(emb, dim=-1)
        y = 0
        for k, conv in enumerate(self.conv):
            a = self.A[k] + self.B[k] + c  # pyright: ignore[reportIndexIssue] (registered buffers: tensors)
            y = y + conv(torch.einsum("bctj,bjk->bctk", x, a))
        return torch.relu(self.bn(y) + self.res(x))


class AGCN(nn.Module):
    """Skeleton sequence [B, T, J, 3] -> class logits."""

    def __init__(self, n_classes: int, n_joints: int = N_JOINTS, edges=BONES):
        super().__init__()
        eye = torch.eye(n_joints)
        inward = torch.zeros(n_joints, n_joints)
        for i, j in edges:
            inward[j, i] = 1.0

        def norm(m):
            return m / m.sum(0, keepdim=True).clamp(min=1)

        adjacency = torch.stack([eye, norm(inward), norm(inward.T)])
        self.bn_in = nn.BatchNorm1d(3 * n_joints)
        layers, c = [], 3
        for c_out in (32, 32, 64):
            layers += [
                AdaptiveGraphConv(c, c_out, adjacency),
                nn.Conv2d(c_out, c_out, (9, 1), padding=(4, 0)),
                nn.BatchNorm2d(c_out),
                nn.ReLU(inplace=True),
            ]
            c = c_out
        self.layers = nn.Sequential(*layers)
        self.out = nn.Linear(c, n_classes)

    def forward(self, joints):
        b, t, j, _ = joints.shape
        x = self.bn_in(joints.reshape(b, t, j * 3).transpose(1, 2)).reshape(b, j, 3, t).permute(0, 2, 3, 1)
        return self.out(self.layers(x).mean((2, 3)))


def window_inputs(
    kind: str,
    data: SplitTensors,
    frames: torch.Tensor,
    joints_source: torch.Tensor | None = None,
    rng: torch.Generator | None = None,
) -> torch.Tensor:
    """The input tensor of baseline `kind` for the windows ending at `frames` [B]."""
    idx, real = data.windows(frames, RDT_FRAMES)
    if kind == "radhar":
        return voxelize(data.points[idx], data.valid[idx] & real[..., None])
    if kind == "waveman":
        if data.rd is None or data.floor is None:
            raise ValueError("the waveman baseline needs RD maps")
        return rdt_views(data.rd[idx], data.floor[idx], 2)[0]
    if kind == "agcn":
        if joints_source is None:
            raise ValueError("the agcn baseline needs joints")
        j = joints_source[idx]
        return j - j[:, -1:, :1]  # relative to the last frame's head: position-invariant
    raise ValueError(kind)


def camera_joints(data: SplitTensors, visible: np.ndarray, seed: int = 0) -> tuple[torch.Tensor, torch.Tensor]:
    """Simulated RGB skeletons: true joints + Gaussian detection noise; `visible` [F] frames only."""
    if data.joints is None:
        raise ValueError("camera skeletons need the true joints (a dataset with pose labels)")
    g = torch.Generator().manual_seed(seed)
    noisy = data.joints + CAMERA_NOISE_M * torch.randn(data.joints.shape, generator=g)
    return noisy, torch.from_numpy(np.asarray(visible, bool))
