"""The memory state-space model (MSSM): input-dependent gated recurrence over frames.

    a_t = sigmoid(g_a(x_t)),  b_t = g_b(x_t),  c_t = g_c(x_t),  d_t = g_d(x_t)   (one-layer MLPs)
    h_t = a_t ⊙ h_{t−1} + b_t ⊙ x_t
    y_t = c_t ⊙ h_t + d_t ⊙ x_t

`forward` runs the plain loop over time (the reference); `step` advances one frame for
streaming, with the state passed explicitly.
"""

from __future__ import annotations

import torch
from torch import nn


class MSSM(nn.Module):
    def __init__(self, dim: int):
        super().__init__()
        self.g_a, self.g_b, self.g_c, self.g_d = (nn.Linear(dim, dim) for _ in range(4))
        nn.init.constant_(self.g_a.bias, 1.0)  # start by remembering (a ≈ 0.73)
        self.dim = dim

    def coefficients(self, x: torch.Tensor) -> tuple[torch.Tensor, ...]:
        return torch.sigmoid(self.g_a(x)), self.g_b(x), self.g_c(x), self.g_d(x)

    def step(self, x: torch.Tensor, h: torch.Tensor | None) -> tuple[torch.Tensor, torch.Tensor]:
        """x [B, D], h [B, D] or None (zeros) -> (y [B, D], new h)."""
        a, b, c, d = self.coefficients(x)
        h = b * x if h is None else a * h + b * x
        return c * h + d * x, h

    def forward(self, x: torch.Tensor, h0: torch.Tensor | None = None) -> tuple[torch.Tensor, torch.Tensor]:
        """x [B, T ≥ 1, D] -> (y [B, T, D], final h [B, D])."""
        a, b, c, d = self.coefficients(x)
        bx = b * x
        h = bx[:, 0] if h0 is None else a[:, 0] * h0 + bx[:, 0]
        hs = [h]
        for t in range(1, x.shape[1]):
            h = a[:, t] * h + bx[:, t]
            hs.append(h)
        return c * torch.stack(hs, dim=1) + d * x, h
