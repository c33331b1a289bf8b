"""The robot's arms as the radar sees them: metal links, driven by a joint trajectory.

The arms' geometry and kinematics are the robot's body (`mmhri.embodiment`): a base at the chest
beside the radar, joints (yaw, shoulder pitch, elbow pitch), links upper arm -> forearm ->
gripper. Here each link is a metal cylinder; its RCS toward the radar is

    σ(ψ) = (2π·a·L² / λ) · cos²ψ · sinc²(2·L·sinψ / λ)

with ψ the angle between the line of sight and the plane normal to the link (broadside: ψ = 0):
a bright flash when a link passes broadside, little otherwise, plus a small edge term.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from mmhri.embodiment import SIM_ARM_ORDER, RobotArms, arm_chain_m

ArmJoints = Callable[[float], np.ndarray]  # t_s -> joint angles [2 arms in SIM_ARM_ORDER, 3] (rad)
POINTS_PER_LINK = 3
EDGE_RCS_M2 = 2e-3


def reach_motion(arms: RobotArms, phase: float = 0.0) -> ArmJoints:
    """A slow scripted reaching motion of both arms (the default workspace activity)."""

    def joints(t: float) -> np.ndarray:
        w = 2 * np.pi * t / arms.reach_period_s + phase
        right = [0.25 * np.sin(w), -0.6 + 0.45 * np.sin(w + 0.7), 0.9 + 0.5 * np.sin(w + 1.9)]
        left = [-0.25 * np.sin(w + 2.0), -0.6 + 0.45 * np.sin(w + 2.5), 0.9 + 0.5 * np.sin(w + 3.1)]
        return np.array([right, left])

    return joints


def still_motion() -> ArmJoints:
    return lambda t: np.array([[0.0, -1.2, 1.4], [0.0, -1.2, 1.4]])


def link_points(arms: RobotArms, radar_world_m: np.ndarray, joints: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Sample points [..., 2 arms * 3 links * POINTS_PER_LINK, 3] (world) of the arms at joint
    angles `joints` [..., 2, 3] (any leading instants), and the link index of each point."""
    pts, link_id = [], []
    f = (np.arange(POINTS_PER_LINK) + 0.5) / POINTS_PER_LINK
    for arm, name in enumerate(SIM_ARM_ORDER):
        chain, d1, d2 = arm_chain_m(arms, radar_world_m, name, *np.moveaxis(joints[..., arm, :], -1, 0))
        starts = chain[:3]
        dirs = [d1, d2, d2]
        for li, (s, d, length) in enumerate(zip(starts, dirs, arms.link_lengths_m, strict=False)):
            pts.append(np.asarray(s)[..., None, :] + f[:, None] * length * d[..., None, :])
            link_id.append(np.full(POINTS_PER_LINK, arm * 3 + li))
    return np.concatenate(pts, axis=-2), np.concatenate(link_id)


def link_rcs_m2(
    arms: RobotArms, points_world: np.ndarray, radar_world_m: np.ndarray, link_axis: np.ndarray, wavelength_m: float
) -> np.ndarray:
    """RCS per sample point [N]: each link's aspect-dependent RCS shared by its points."""
    los = points_world - radar_world_m
    los /= np.linalg.norm(los, axis=-1, keepdims=True)
    sin_psi = np.abs(np.sum(los * link_axis, axis=-1))
    cos_psi = np.sqrt(np.maximum(1 - sin_psi**2, 0))
    lengths = np.repeat(np.tile(arms.link_lengths_m, 2), POINTS_PER_LINK)
    broadside = 2 * np.pi * arms.link_radius_m * lengths**2 / wavelength_m
    sigma = broadside * cos_psi**2 * np.sinc(2 * lengths * sin_psi / wavelength_m) ** 2
    return sigma / POINTS_PER_LINK + EDGE_RCS_M2


def link_axes(points: np.ndarray) -> np.ndarray:
    """Unit axis of the link each point belongs to, from consecutive points [N, 3]."""
    p = points.reshape(-1, POINTS_PER_LINK, 3)
    d = p[:, -1] - p[:, 0]
    d /= np.linalg.norm(d, axis=-1, keepdims=True)
    return np.repeat(d, POINTS_PER_LINK, axis=0)
