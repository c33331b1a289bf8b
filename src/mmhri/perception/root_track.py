"""A learned track of the root: how much of each new estimate to take, frame by frame.

The network's per-frame root is good while the person's returns are in the cloud and poor while
they are not (a still person behind a curtain: the estimate drifts to the curtain, walls and
ghosts). The root hold (`root_hold`) keeps the estimate with the smallest aged σ, one fixed rule
whose best aging rate differs between worlds (docs/results.md, "Hold rules by p_active"). The
track learns the rule instead, from whole episodes:

    est_t = est_{t-1} + k_t · (root_t − est_{t-1}),    σ_t: the track's own error estimate

with the gain k_t ∈ (0, 1) and σ_t from a small GRU over what each frame says of its estimate:
the network's σ, p_active, how far the new estimate is from the track, the track's own σ and —
for a model with the RT range readout — how far the estimate's slant range is from the range the
RT map reads and how peaked that map is. It reads no position, so what it learns is how far to
trust a frame, not where people stand in the training rooms.

It is trained after the network, on its frozen outputs over whole episodes of the training worlds
(backpropagation through every frame of each episode: seconds of memory, many episodes a batch;
`train_track`), and it replaces the hold where a checkpoint has it. Streaming and batched are the
same code: the batched form runs the streaming step over the frames.
"""

from __future__ import annotations

from typing import NamedTuple

import torch
from jaxtyping import Float
from torch import nn

MIN_SIGMA_M = 0.02  # the track's σ floor (m)


def frame_evidence(out: dict[str, torch.Tensor]) -> Float[torch.Tensor, "b t e"]:
    """What the track reads of each frame besides the root: from a locating model's outputs [B, T]
    -> [B, T, E]: log σ, p_active, and with the RT range readout its slant range minus the root's
    and how sure (E = 4, or 2 without the readout: `evidence_size`)."""
    sigma = out["root_sigma_m"]
    p_active = torch.sigmoid(out["active_logit"]) if "active_logit" in out else torch.ones_like(sigma)
    parts = [torch.log(sigma), p_active]
    if "root_range_m" in out:
        parts += [out["root_range_m"] - out["root_m"].norm(dim=-1), out["root_range_sure"]]
    return torch.stack(parts, dim=-1)


def evidence_size(root_range: bool) -> int:
    return 4 if root_range else 2


class TrackState(NamedTuple):
    """The track after a frame (None before an episode's first): GRU state [B, H], root [B, 3], σ [B]."""

    h: torch.Tensor
    root_m: torch.Tensor
    sigma_m: torch.Tensor


class RootTrack(nn.Module):
    def __init__(self, n_evidence: int, hidden: int = 16):
        super().__init__()
        self.n_in = n_evidence + 3  # + the innovation's size, the track's log σ, the new σ over the track's
        self.cell = nn.GRUCell(self.n_in, hidden)
        self.gain = nn.Linear(hidden + self.n_in, 1)
        self.sigma = nn.Linear(hidden + self.n_in, 1)
        self.hidden = hidden

    def step(
        self, root_m: Float[torch.Tensor, "b 3"], evidence: Float[torch.Tensor, "b e"], state: TrackState | None
    ) -> tuple[Float[torch.Tensor, "b 3"], Float[torch.Tensor, " b"], TrackState]:
        """One frame: the network's root [B, 3] and the frame's evidence [B, E] -> (track root, σ, state)."""
        b = root_m.shape[0]
        if state is None:  # an episode's first frame: the track starts at the estimate, with its σ
            h = root_m.new_zeros(b, self.hidden)
            est, sig = root_m, evidence[:, 0].exp()
            first = True
        else:
            h, est, sig = state
            first = False
        innovation = (root_m - est).norm(dim=-1)
        x = torch.cat([evidence, torch.stack([innovation, sig.log(), evidence[:, 0] - sig.log()], -1)], -1)
        h = self.cell(x, h)
        z = torch.cat([h, x], -1)
        k = torch.ones(b, 1, dtype=root_m.dtype) if first else torch.sigmoid(self.gain(z))
        est = est + k * (root_m - est)
        sig = nn.functional.softplus(self.sigma(z))[:, 0] + MIN_SIGMA_M
        return est, sig, TrackState(h, est, sig)

    def forward(
        self,
        root_m: Float[torch.Tensor, "b t 3"],
        evidence: Float[torch.Tensor, "b t e"],
        state: TrackState | None = None,
    ) -> tuple[Float[torch.Tensor, "b t 3"], Float[torch.Tensor, "b t"], TrackState | None]:
        """Frames [B, T] in order -> (track roots [B, T, 3], σ [B, T], the state after the last)."""
        roots, sigmas = [], []
        for t in range(root_m.shape[1]):
            est, sig, state = self.step(root_m[:, t], evidence[:, t], state)
            roots.append(est)
            sigmas.append(sig)
        return torch.stack(roots, 1), torch.stack(sigmas, 1), state
