"""A small three-level 2D U-Net that turns a radar view into a feature vector.

Input [B, C_in, H, W] (e.g. the Range-Time view: Doppler bins as channels, range x time image).
A 1x1 convolution first reduces the many radar channels, then three encoder levels (two 3x3
convolutions each, max-pool between), a decoder with skip connections back to the first level,
and a global average + max pool to a vector [B, out_dim].

`fuse_for_inference()` folds each batch norm into its convolution and stores the weights
channels-last (the layout oneDNN's CPU convolutions are fastest in): the same function, ~35 %
faster for the streaming step (benchmarks/perception.py). Inference only.
"""

from __future__ import annotations

import torch
from torch import nn
from torch.nn.utils.fusion import fuse_conv_bn_eval


def _block(c_in: int, c_out: int) -> nn.Sequential:
    return nn.Sequential(
        nn.Conv2d(c_in, c_out, 3, padding=1, bias=False),
        nn.BatchNorm2d(c_out),
        nn.ReLU(inplace=True),
        nn.Conv2d(c_out, c_out, 3, padding=1, bias=False),
        nn.BatchNorm2d(c_out),
        nn.ReLU(inplace=True),
    )


class UNetEncoder(nn.Module):
    def __init__(self, in_channels: int, width: int = 16, out_dim: int = 64):
        super().__init__()
        w1, w2, w3 = width, 2 * width, 4 * width
        self.reduce = nn.Sequential(
            nn.Conv2d(in_channels, w1, 1, bias=False), nn.BatchNorm2d(w1), nn.ReLU(inplace=True)
        )
        self.enc1, self.enc2, self.enc3 = _block(w1, w1), _block(w1, w2), _block(w2, w3)
        self.pool = nn.MaxPool2d(2, ceil_mode=True)
        self.up3 = nn.ConvTranspose2d(w3, w2, 2, stride=2)
        self.dec2 = _block(2 * w2, w2)
        self.up2 = nn.ConvTranspose2d(w2, w1, 2, stride=2)
        self.dec1 = _block(2 * w1, w1)
        self.head = nn.Linear(2 * (w1 + w3), out_dim)
        self.out_dim = out_dim
        self.channels_last = False

    def fuse_for_inference(self) -> UNetEncoder:
        """Fold every (Conv2d, BatchNorm2d) pair into one convolution and go channels-last. In place;
        the module is put in eval mode and must stay there (the batch statistics are gone)."""
        self.eval()
        for seq in self.modules():
            if isinstance(seq, nn.Sequential):
                for i in range(len(seq) - 1):
                    conv, bn = seq[i], seq[i + 1]
                    if isinstance(conv, nn.Conv2d) and isinstance(bn, nn.BatchNorm2d):
                        seq[i], seq[i + 1] = fuse_conv_bn_eval(conv, bn), nn.Identity()
        self.to(memory_format=torch.channels_last)  # pyright: ignore[reportCallIssue] (Module.to takes it)
        self.channels_last = True
        return self

    @staticmethod
    def _fit(x: torch.Tensor, like: torch.Tensor) -> torch.Tensor:
        return x[..., : like.shape[-2], : like.shape[-1]]

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if self.channels_last:
            x = x.contiguous(memory_format=torch.channels_last)
        e1 = self.enc1(self.reduce(x))
        e2 = self.enc2(self.pool(e1))
        e3 = self.enc3(self.pool(e2))
        d2 = self.dec2(torch.cat([self._fit(self.up3(e3), e2), e2], dim=1))
        d1 = self.dec1(torch.cat([self._fit(self.up2(d2), e1), e1], dim=1))
        pooled = torch.cat([d1.mean((2, 3)), d1.amax((2, 3)), e3.mean((2, 3)), e3.amax((2, 3))], dim=1)
        return self.head(pooled)
