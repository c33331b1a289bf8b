"""A Point Transformer (Zhao et al., 2021) for sparse, masked radar point clouds.

Vector self-attention over the k nearest neighbours (k = 16):

    y_i = Σ_j softmax_j( γ(φ(x_i) − ψ(x_j) + δ_ij) ) ⊙ (α(x_j) + δ_ij),   δ_ij = θ(p_i − p_j)

with θ a positional MLP and γ an MLP producing per-channel attention weights. Residual blocks,
one transition down (the strongest points as centres, max-pooled neighbourhoods), and a masked
global max + mean pool. Invalid points never enter a neighbourhood and never reach the pool; a
cloud with no valid point gives a zero feature (the caller flags the frame low-confidence).
"""

from __future__ import annotations

import torch
from torch import nn

NEG = -1e9


def knn(pos: torch.Tensor, mask: torch.Tensor, k: int, query: torch.Tensor | None = None) -> torch.Tensor:
    """Indices [B, M, k] of the k nearest valid points of `pos` [B, N, 3] to `query` [B, M, 3]."""
    q = pos if query is None else query
    d = torch.cdist(q, pos)  # [B, M, N]
    d = d.masked_fill(~mask[:, None, :], float("inf"))
    k = min(k, pos.shape[1])
    return d.topk(k, dim=-1, largest=False).indices


def gather(x: torch.Tensor, idx: torch.Tensor) -> torch.Tensor:
    """x [B, N, C], idx [B, M, k] -> [B, M, k, C] (rows of one flat table: several times faster on
    CPU than `Tensor.gather` with an expanded index)."""
    b, n, c = x.shape
    flat = (idx + (torch.arange(b, device=idx.device) * n)[:, None, None]).reshape(-1)
    return x.reshape(b * n, c).index_select(0, flat).reshape(*idx.shape, c)


class PointTransformerLayer(nn.Module):
    def __init__(self, dim: int, k: int = 16):
        super().__init__()
        self.k = k
        self.phi, self.psi, self.alpha = nn.Linear(dim, dim), nn.Linear(dim, dim), nn.Linear(dim, dim)
        self.theta = nn.Sequential(nn.Linear(3, dim), nn.ReLU(inplace=True), nn.Linear(dim, dim))
        self.gamma = nn.Sequential(nn.Linear(dim, dim), nn.ReLU(inplace=True), nn.Linear(dim, dim))
        self.qkv: nn.Linear | None = None  # phi, psi and alpha as one layer (`fuse_for_inference`)

    def fuse_for_inference(self) -> None:
        """phi, psi and alpha as one [dim -> 3 dim] layer: one matrix product instead of three."""
        dim = self.phi.in_features
        self.qkv = nn.Linear(dim, 3 * dim)
        with torch.no_grad():
            self.qkv.weight.copy_(torch.cat([self.phi.weight, self.psi.weight, self.alpha.weight]))
            self.qkv.bias.copy_(torch.cat([self.phi.bias, self.psi.bias, self.alpha.bias]))

    def forward(
        self, x: torch.Tensor, pos: torch.Tensor, mask: torch.Tensor, idx: torch.Tensor | None = None
    ) -> torch.Tensor:
        """`idx`: the k-nearest-neighbour indices of `pos` [B, N, k], if already computed."""
        idx = knn(pos, mask, self.k) if idx is None else idx
        delta = self.theta(pos[:, :, None, :] - gather(pos, idx))  # [B, N, k, C]
        if self.qkv is None:
            q, k, v = self.phi(x), self.psi(x), self.alpha(x)
        else:
            q, k, v = self.qkv(x).chunk(3, dim=-1)
        logits = self.gamma(q[:, :, None, :] - gather(k, idx) + delta)
        if torch.compiler.is_compiling() or not bool(mask.all()):  # (eager, all valid: every neighbour is)
            nb_valid = gather(mask[..., None].float(), idx)[..., 0] > 0  # [B, N, k]
            logits = logits.masked_fill(~nb_valid[..., None], NEG)
        attn = torch.softmax(logits, dim=2)
        return (attn * (gather(v, idx) + delta)).sum(2)


class PointTransformerBlock(nn.Module):
    def __init__(self, dim: int, k: int = 16):
        super().__init__()
        self.lin_in, self.lin_out = nn.Linear(dim, dim), nn.Linear(dim, dim)
        self.attn = PointTransformerLayer(dim, k)
        self.norm1, self.norm2 = nn.LayerNorm(dim), nn.LayerNorm(dim)

    def forward(
        self, x: torch.Tensor, pos: torch.Tensor, mask: torch.Tensor, idx: torch.Tensor | None = None
    ) -> torch.Tensor:
        y = self.attn(self.norm1(self.lin_in(x)).relu(), pos, mask, idx)
        return (x + self.lin_out(self.norm2(y).relu())) * mask[..., None]


class TransitionDown(nn.Module):
    """Keep `n_out` centres (the first `n_out` points: the caller sorts them strongest first).

    The centres' neighbourhoods are the first `n_out` rows of the points' own kNN (`idx`), when
    the caller has it: the same distances, computed once."""

    def __init__(self, c_in: int, c_out: int, n_out: int, k: int = 16):
        super().__init__()
        self.n_out, self.k = n_out, k
        self.mlp = nn.Sequential(nn.Linear(c_in + 3, c_out), nn.LayerNorm(c_out), nn.ReLU(inplace=True))

    def forward(self, x, pos, mask, idx: torch.Tensor | None = None):
        c_pos, c_mask = pos[:, : self.n_out], mask[:, : self.n_out]
        idx = knn(pos, mask, self.k, query=c_pos) if idx is None else idx[:, : self.n_out]
        feat = self.mlp(torch.cat([gather(x, idx), gather(pos, idx) - c_pos[:, :, None, :]], dim=-1))
        if torch.compiler.is_compiling() or not bool(mask.all()):
            nb_valid = gather(mask[..., None].float(), idx)[..., 0] > 0
            feat = feat.masked_fill(~nb_valid[..., None], NEG)
        feat = feat.amax(2)
        return feat * c_mask[..., None], c_pos, c_mask


class PointTransformerEncoder(nn.Module):
    """[B, N, 3 + F] points (xyz first) with mask [B, N] -> feature [B, out_dim]."""

    def __init__(self, in_features: int, dim: int = 32, out_dim: int = 64, k: int = 16, n_down: int = 64):
        super().__init__()
        self.embed = nn.Sequential(nn.Linear(3 + in_features, dim), nn.ReLU(inplace=True), nn.Linear(dim, dim))
        self.block1 = PointTransformerBlock(dim, k)
        self.down = TransitionDown(dim, 2 * dim, n_down, k)
        self.block2 = PointTransformerBlock(2 * dim, k)
        self.head = nn.Linear(4 * dim, out_dim)
        self.out_dim = out_dim

    def fuse_for_inference(self) -> PointTransformerEncoder:
        """Each attention layer's phi, psi, alpha as one layer (`PointTransformerLayer.fuse_for_inference`).
        Same function; for inference (training would update the unfused weights)."""
        for block in (self.block1, self.block2):
            block.attn.fuse_for_inference()
        return self

    def per_point(self, points: torch.Tensor, mask: torch.Tensor, idx: torch.Tensor | None = None) -> torch.Tensor:
        """Features of every input point after the first block: [B, N, dim] (full resolution).
        `idx`: `knn(points[..., :3], mask, k)`, if already computed."""
        return self.block1(self.embed(points) * mask[..., None], points[..., :3], mask, idx)

    def centres(
        self, points: torch.Tensor, mask: torch.Tensor, x1: torch.Tensor | None = None, idx: torch.Tensor | None = None
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Per-centre features after the last block: (x [B, M, 2·dim], pos [B, M, 3], mask [B, M]).
        `x1`, `idx`: the `per_point` features and the points' kNN, if already computed."""
        if idx is None:
            idx = knn(points[..., :3], mask, self.block1.attn.k)
        x = self.per_point(points, mask, idx) if x1 is None else x1
        x, pos, mask = self.down(x, points[..., :3], mask, idx)
        return self.block2(x, pos, mask), pos, mask

    def pool(self, x: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        """Masked mean + max of centre features -> [B, out_dim]."""
        m = mask[..., None].float()
        n = m.sum(1).clamp(min=1.0)
        mean = (x * m).sum(1) / n
        mx = x.masked_fill(m == 0, NEG).amax(1)
        mx = torch.where(mask.any(1, keepdim=True), mx, torch.zeros_like(mx))
        return self.head(torch.cat([mean, mx], dim=-1))

    def forward(self, points: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        x, _, mask = self.centres(points, mask)
        return self.pool(x, mask)
