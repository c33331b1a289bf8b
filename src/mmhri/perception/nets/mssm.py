"""The memory state-space model (MSSM): input-dependent gated recurrence over frames.

    a_t = sigmoid(g_a(x_t)),  b_t = g_b(x_t),  c_t = g_c(x_t),  d_t = g_d(x_t)   (one-layer MLPs)
    h_t = a_t ⊙ h_{t−1} + b_t ⊙ x_t                 form "paper"
    h_t = a_t ⊙ h_{t−1} + (1 − a_t) ⊙ b_t ⊙ x_t     form "bounded"
    y_t = c_t ⊙ h_t + d_t ⊙ x_t

Both start at h_0 = b_0 ⊙ x_0. The paper's form lets the state grow as 1 / (1 − a): a memory
trained on short clips that learns a ≈ 1 drifts over a stream of minutes (measured on RadHAR,
docs/results.md). The bounded form makes h a running mean of b ⊙ x, so |h| never exceeds
max_t |b_t ⊙ x_t| however long the stream, and a constant input keeps h = b ⊙ x from the first
frame: a clip of 4 frames and a stream of an hour see states of the same size.

`forward` runs the plain loop over time (the reference); `step` advances one frame for
streaming, with the state passed explicitly.
"""

from __future__ import annotations

import torch
from torch import nn

MEMORY_FORMS = ("paper", "bounded")


class MSSM(nn.Module):
    def __init__(self, dim: int, form: str = "paper"):
        super().__init__()
        if form not in MEMORY_FORMS:
            raise ValueError(f"MSSM form must be one of {MEMORY_FORMS}, got {form!r}")
        self.g_a, self.g_b, self.g_c, self.g_d = (nn.Linear(dim, dim) for _ in range(4))
        nn.init.constant_(self.g_a.bias, 1.0)  # start by remembering (a ≈ 0.73)
        self.dim, self.form = dim, form

    def coefficients(self, x: torch.Tensor) -> tuple[torch.Tensor, ...]:
        """(a, b ⊙ x, c, d, u): u is what enters the state each frame after the first."""
        a = torch.sigmoid(self.g_a(x))
        bx = self.g_b(x) * x
        u = bx if self.form == "paper" else (1 - a) * bx
        return a, bx, self.g_c(x), self.g_d(x), u

    def step(self, x: torch.Tensor, h: torch.Tensor | None) -> tuple[torch.Tensor, torch.Tensor]:
        """x [B, D], h [B, D] or None (zeros) -> (y [B, D], new h)."""
        a, bx, c, d, u = self.coefficients(x)
        h = bx if h is None else a * h + u
        return c * h + d * x, h

    def forward(self, x: torch.Tensor, h0: torch.Tensor | None = None) -> tuple[torch.Tensor, torch.Tensor]:
        """x [B, T ≥ 1, D] -> (y [B, T, D], final h [B, D])."""
        a, bx, c, d, u = self.coefficients(x)
        h = bx[:, 0] if h0 is None else a[:, 0] * h0 + u[:, 0]
        hs = [h]
        for t in range(1, x.shape[1]):
            h = a[:, t] * h + u[:, t]
            hs.append(h)
        return c * torch.stack(hs, dim=1) + d * x, h
