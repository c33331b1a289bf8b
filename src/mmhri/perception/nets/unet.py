"""A small three-level U-Net that turns a radar view into a feature vector, in 2D or 1D.

2D (the paper's RDT stream): input [B, C_in, H, W], e.g. the Range-Time view of a whole window
(Doppler bins as channels, range x time image). 1D (the frame-wise stream, `TemporalEncoder`
after it): input [B, C_in, L], one frame's range profile (Doppler bins as channels) or Doppler
profile (range bins as channels).

A 1x1 convolution first reduces the many radar channels, then three encoder levels (two size-3
convolutions each, max-pool between), a decoder with skip connections back to the first level,
and a global average + max pool to a vector [B, out_dim].

The third RDT stream ("profiles") splits the 2D U-Net's work the same way but keeps space:
`ProfileEncoder` turns one frame's profile into a short feature profile (two 1D levels, 4x
shorter), cached per frame; `WindowMapEncoder` runs two 2D levels over the window's stacked
feature profiles (time x space) and pools them to a vector.

`fuse_for_inference()` folds each batch norm into its convolution (and, in 2D, stores the weights
channels-last, the layout oneDNN's CPU convolutions are fastest in): the same function, ~35 %
faster for the streaming step (benchmarks/perception.py). Inference only.
"""

from __future__ import annotations

from typing import Self

import torch
from torch import nn
from torch.nn.utils.fusion import fuse_conv_bn_eval

_LAYERS = {
    1: (nn.Conv1d, nn.BatchNorm1d, nn.MaxPool1d, nn.ConvTranspose1d),
    2: (nn.Conv2d, nn.BatchNorm2d, nn.MaxPool2d, nn.ConvTranspose2d),
}


def _block(c_in: int, c_out: int, dims: int) -> nn.Sequential:
    conv, norm = _LAYERS[dims][:2]
    return nn.Sequential(
        conv(c_in, c_out, 3, padding=1, bias=False),
        norm(c_out),
        nn.ReLU(inplace=True),
        conv(c_out, c_out, 3, padding=1, bias=False),
        norm(c_out),
        nn.ReLU(inplace=True),
    )


def fuse_batch_norms(module: nn.Module) -> None:
    """Fold every (convolution, batch norm) pair of the module's Sequentials into one convolution.
    In place; the module must be in eval mode and stay there (the batch statistics are gone)."""
    for seq in module.modules():
        if isinstance(seq, nn.Sequential):
            for i in range(len(seq) - 1):
                conv, bn = seq[i], seq[i + 1]
                if isinstance(conv, nn.Conv1d | nn.Conv2d) and isinstance(bn, nn.BatchNorm1d | nn.BatchNorm2d):
                    seq[i], seq[i + 1] = fuse_conv_bn_eval(conv, bn), nn.Identity()


class _Fusable(nn.Module):
    """An RDT network that can be made an inference copy: `fuse_for_inference()`."""

    fuse_to_channels_last = False  # 2D networks: weights stored channels-last when fused
    channels_last = False  # set by the fusion: inputs are then converted on the way in

    def fuse_for_inference(self) -> Self:
        """Batch norms folded into the convolutions (`fuse_batch_norms`), 2D weights channels-last.
        In place; the module is put in eval mode and must stay there."""
        self.eval()
        fuse_batch_norms(self)
        if self.fuse_to_channels_last:
            self.to(memory_format=torch.channels_last)  # pyright: ignore[reportCallIssue] (Module.to takes it)
            self.channels_last = True
        return self


class UNetEncoder(_Fusable):
    def __init__(self, in_channels: int, width: int = 16, out_dim: int = 64, dims: int = 2):
        super().__init__()
        if dims not in _LAYERS:
            raise ValueError(f"UNetEncoder: dims must be 1 or 2, got {dims}")
        conv, norm, pool, up = _LAYERS[dims]
        w1, w2, w3 = width, 2 * width, 4 * width
        self.reduce = nn.Sequential(conv(in_channels, w1, 1, bias=False), norm(w1), nn.ReLU(inplace=True))
        self.enc1, self.enc2, self.enc3 = _block(w1, w1, dims), _block(w1, w2, dims), _block(w2, w3, dims)
        self.pool = pool(2, ceil_mode=True)
        self.up3 = up(w3, w2, 2, stride=2)
        self.dec2 = _block(2 * w2, w2, dims)
        self.up2 = up(w2, w1, 2, stride=2)
        self.dec1 = _block(2 * w1, w1, dims)
        self.head = nn.Linear(2 * (w1 + w3), out_dim)
        self.out_dim = out_dim
        self.dims = dims
        self.fuse_to_channels_last = dims == 2

    def _fit(self, x: torch.Tensor, like: torch.Tensor) -> torch.Tensor:
        return x[..., : like.shape[-1]] if self.dims == 1 else x[..., : like.shape[-2], : like.shape[-1]]

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.encode(x)[0]

    def encode(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """x [N, C, *space] -> (the code [N, out_dim], the last decoder stage's map [N, width, *space])."""
        if self.channels_last:
            x = x.contiguous(memory_format=torch.channels_last)
        e1 = self.enc1(self.reduce(x))
        e2 = self.enc2(self.pool(e1))
        e3 = self.enc3(self.pool(e2))
        d2 = self.dec2(torch.cat([self._fit(self.up3(e3), e2), e2], dim=1))
        d1 = self.dec1(torch.cat([self._fit(self.up2(d2), e1), e1], dim=1))
        space = tuple(range(2, x.ndim))
        pooled = torch.cat([d1.mean(space), d1.amax(space), e3.mean(space), e3.amax(space)], dim=1)
        return self.head(pooled), d1


class TemporalEncoder(_Fusable):
    """Per-frame feature vectors of a window [B, T, C_in] -> one vector [B, out_dim].

    Three size-3 convolutions over time (dilations 1, 2, 4: a 15-frame receptive field), then the
    time-average, time-max and the last frame's features, mixed by a linear layer. The frame-wise
    RDT stream's second half: each frame is encoded once (`UNetEncoder(dims=1)`) and this runs over
    the cached window, so a streaming step costs one frame's encoding, not the whole window's.
    """

    def __init__(self, in_dim: int, out_dim: int = 64, width: int = 64):
        super().__init__()
        layers: list[nn.Module] = []
        c = in_dim
        for dilation in (1, 2, 4):
            layers += [
                nn.Conv1d(c, width, 3, padding=dilation, dilation=dilation, bias=False),
                nn.BatchNorm1d(width),
                nn.ReLU(inplace=True),
            ]
            c = width
        self.convs = nn.Sequential(*layers)
        self.head = nn.Linear(3 * width, out_dim)
        self.out_dim = out_dim

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        y = self.convs(x.transpose(1, 2))  # [B, width, T]
        return self.head(torch.cat([y.mean(-1), y.amax(-1), y[..., -1]], dim=1))


class ProfileEncoder(_Fusable):
    """One frame's profile [B, C_in, L] -> a feature profile [B, 2·width, ceil(L / 4)].

    A 1x1 reduction of the radar channels, then two 1D levels (two size-3 convolutions each,
    max-pool after each): the per-frame half of the "profiles" RDT stream. Spatial, unlike
    `UNetEncoder`: the range (or Doppler) axis is kept, 4x coarser, for `WindowMapEncoder`.
    """

    def __init__(self, in_channels: int, width: int = 16):
        super().__init__()
        w1, w2 = width, 2 * width
        self.reduce = nn.Sequential(
            nn.Conv1d(in_channels, w1, 1, bias=False), nn.BatchNorm1d(w1), nn.ReLU(inplace=True)
        )
        self.enc1, self.enc2 = _block(w1, w1, 1), _block(w1, w2, 1)
        self.pool = nn.MaxPool1d(2, ceil_mode=True)
        self.out_channels = w2

    @staticmethod
    def out_length(length: int) -> int:
        """The feature profile's length for a profile of `length` bins (two ceil-mode pools)."""
        return (length + 3) // 4

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.pool(self.enc2(self.pool(self.enc1(self.reduce(x)))))


class WindowMapEncoder(_Fusable):
    """A window of feature profiles [B, C_in, T, L] (time x space) -> one vector [B, out_dim].

    Two 2D levels (a size-3 convolution each, max-pool between), then the mean and max over time
    and space of both levels and the newest frames' row of the second (max over space), mixed by
    a linear layer. The window half of the "profiles" RDT stream: its input is cached per frame,
    so a streaming step runs only this over the 20 x 23 (or 20 x 16) map.
    """

    fuse_to_channels_last = True

    def __init__(self, in_channels: int, out_dim: int = 64, width: int = 64):
        super().__init__()
        self.level1 = nn.Sequential(
            nn.Conv2d(in_channels, width, 3, padding=1, bias=False), nn.BatchNorm2d(width), nn.ReLU(inplace=True)
        )
        self.level2 = nn.Sequential(
            nn.Conv2d(width, width, 3, padding=1, bias=False), nn.BatchNorm2d(width), nn.ReLU(inplace=True)
        )
        self.pool = nn.MaxPool2d(2, ceil_mode=True)
        self.head = nn.Linear(5 * width, out_dim)
        self.out_dim = out_dim

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if self.channels_last:
            x = x.contiguous(memory_format=torch.channels_last)
        y1 = self.level1(x)
        y2 = self.level2(self.pool(y1))
        newest = y2[:, :, -1].amax(-1)  # the newest frames' row, max over space
        pooled = [y1.mean((2, 3)), y1.amax((2, 3)), y2.mean((2, 3)), y2.amax((2, 3)), newest]
        return self.head(torch.cat(pooled, dim=1))
