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

and adding a residual to the network's pose (its last layer starts at zero: a new track serves
the network's pose). It is trained after the network and its root track, on their frozen outputs
over whole episodes (`train_track.train_track(..., pose=True)`). Streaming and batched are the same code.
"""

from __future__ import annotations

import torch
from jaxtyping import Bool, Float
from torch import nn

from mmhri.perception.person_frame import from_radial, to_radial

MOVING_MPS = 0.15  # a return this fast (radial speed) moves: a waving hand's, not the still body's
NEAR_M = 1.0  # horizontal distance from the root within which a return is the person's
N_CUES = 4


def pose_cues(
    points: Float[torch.Tensor, "b t n f"], mask: Bool[torch.Tensor, "b t n"], root_m: Float[torch.Tensor, "b t 3"]
) -> Float[torch.Tensor, "b t 4"]:
    """The model's point inputs (x, y, z, v, ... : `inputs.point_inputs`) and the served root ->
    the cues above [B, T, N_CUES], float32."""
    pts, root = points[..., :4].float(), root_m.float()
    rel = pts[..., :3] - root[..., None, :]
    lateral = to_radial(rel, root)[..., 0]  # x': to the right of the radar->person line
    near = mask & (rel[..., :2].norm(dim=-1) < NEAR_M)
    speed = pts[..., 3].abs()
    w = torch.where(near & (speed > MOVING_MPS), speed, torch.zeros_like(speed))
    mass = w.sum(-1)
    side = (w * lateral).sum(-1) / mass.clamp(min=1e-6)
    height = torch.where(near, rel[..., 2], torch.full_like(speed, -1e4)).amax(-1)
    n_near = near.sum(-1)
    top = torch.where(n_near > 0, height, torch.zeros_like(height))
    return torch.stack([side, torch.log1p(mass), top, torch.log1p(n_near.float())], dim=-1)


class PoseTrack(nn.Module):
    def __init__(self, n_joints: int, n_classes: int, hidden: int = 32):
        super().__init__()
        self.n_joints, self.hidden = n_joints, hidden
        self.n_in = 3 * n_joints + n_classes + N_CUES
        self.cell = nn.GRUCell(self.n_in, hidden)
        self.residual = nn.Linear(hidden + self.n_in, 3 * n_joints)
        nn.init.zeros_(self.residual.weight)  # a new track serves the network's pose
        nn.init.zeros_(self.residual.bias)

    def step(
        self,
        pose_m: Float[torch.Tensor, "b j 3"],
        p_class: Float[torch.Tensor, "b c"],
        cues: Float[torch.Tensor, "b q"],
        h: torch.Tensor | None,
    ) -> tuple[Float[torch.Tensor, "b j 3"], torch.Tensor]:
        """One frame: the network's pose in the served root's radial frame, the class
        probabilities and the cues -> (the served pose in that frame, the GRU state [B, H])."""
        x = torch.cat([pose_m.flatten(1).float(), p_class.float(), cues.float()], -1)
        state = self.cell(x, x.new_zeros(x.shape[0], self.hidden) if h is None else h)
        return pose_m + self.residual(torch.cat([state, x], -1)).view_as(pose_m), state

    def forward(
        self,
        pose_m: Float[torch.Tensor, "b t j 3"],
        p_class: Float[torch.Tensor, "b t c"],
        cues: Float[torch.Tensor, "b t q"],
        h: torch.Tensor | None = None,
    ) -> tuple[Float[torch.Tensor, "b t j 3"], torch.Tensor | None]:
        """Frames [B, T] in order -> (served poses [B, T, J, 3] in the radial frame, the state after the last)."""
        poses = []
        for t in range(pose_m.shape[1]):
            pose, h = self.step(pose_m[:, t], p_class[:, t], cues[:, t], h)
            poses.append(pose)
        return torch.stack(poses, 1), h

    def serve(
        self,
        pose_m: Float[torch.Tensor, "b t j 3"],
        p_class: Float[torch.Tensor, "b t c"],
        cues: Float[torch.Tensor, "b t q"],
        root_m: Float[torch.Tensor, "b t 3"],
        h: torch.Tensor | None = None,
    ) -> tuple[Float[torch.Tensor, "b t j 3"], torch.Tensor | None]:
        """The network's root-relative poses in the radar frame, with the served roots -> the served
        poses, root-relative in the radar frame, and the state (what evaluation and streaming run)."""
        pose, h = self(to_radial(pose_m, root_m), p_class, cues, h)
        return from_radial(pose, root_m), h
