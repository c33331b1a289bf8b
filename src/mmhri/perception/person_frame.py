"""The person's radial frame: the radar frame turned about z so the person's root lies on +y.

A person in front of a robot mostly faces it (the simulator: facing the radar, heading spread
~14°), so their root-normalised pose is nearly the same in this frame wherever they stand, while
in the radar frame it turns with their azimuth — 45° to the side the shoulders (~0.2 m out) move
~15 cm. A pose head that predicts in this frame and is turned back by the root's azimuth does not
have to learn that rotation from the features (`DRPConfig.pose_frame = "radial"`).

Axes: y' = the horizontal direction from the radar to the root, z' = z, x' = y' × z' (to the
right as seen from the radar, as x is). With the root at azimuth φ (x = r sin φ, y = r cos φ):

    v'_x = v_x cos φ − v_y sin φ,   v'_y = v_x sin φ + v_y cos φ,   v'_z = v_z

Rotations about z commute with this (the training's rotation augmentation leaves a radial-frame
pose unchanged). One definition, in torch; numpy callers pass tensors. Computed in float32
whatever the inputs' dtype: under bfloat16 autocast a root's x and y carry 8 bits of mantissa.
"""

from __future__ import annotations

import torch

MIN_RANGE_M = 0.3  # below this horizontal range the azimuth is ill-defined: treat the root as on +y


def azimuth_cos_sin(root_m: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Root [..., 3] -> (cos φ, sin φ) [...] of its azimuth from boresight (φ = 0 on +y), float32."""
    x, y = root_m[..., 0].float(), root_m[..., 1].float()
    r = torch.sqrt(x * x + y * y)
    far = r >= MIN_RANGE_M
    safe = torch.where(far, r, torch.ones_like(r))
    return torch.where(far, y / safe, torch.ones_like(r)), torch.where(far, x / safe, torch.zeros_like(r))


def to_radial(v_m: torch.Tensor, root_m: torch.Tensor) -> torch.Tensor:
    """Vectors v [..., J, 3] in the radar frame -> the radial frame of `root_m` [..., 3]."""
    c, s = (a[..., None] for a in azimuth_cos_sin(root_m))
    x, y = v_m[..., 0].float(), v_m[..., 1].float()
    return torch.stack([x * c - y * s, x * s + y * c, v_m[..., 2].float()], dim=-1)


def from_radial(v_m: torch.Tensor, root_m: torch.Tensor) -> torch.Tensor:
    """Vectors v' [..., J, 3] in the radial frame of `root_m` [..., 3] -> the radar frame."""
    c, s = (a[..., None] for a in azimuth_cos_sin(root_m))
    x, y = v_m[..., 0].float(), v_m[..., 1].float()
    return torch.stack([x * c + y * s, -x * s + y * c, v_m[..., 2].float()], dim=-1)
