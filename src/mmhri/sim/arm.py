"""The robot's arms as metal links, driven by a joint trajectory.

Each arm: a base at the chest (beside the radar), joints (yaw, shoulder pitch, elbow pitch), links
upper arm -> forearm -> gripper. A link is a metal cylinder; its RCS toward the radar is

    σ(ψ) = (2π·a·L² / λ) · cos²ψ · sinc²(2·L·sinψ / λ)

with ψ the angle between the line of sight and the plane normal to the link (broadside: ψ = 0):
a bright flash when a link passes broadside, little otherwise, plus a small edge term.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from mmhri.sim.scene import RobotArms

ArmJoints = Callable[[float], np.ndarray]  # t_s -> joint angles [2 arms in SIM_ARM_ORDER, 3] (rad)
SIM_ARM_ORDER = ("right", "left")  # the rows of ArmJoints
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


def arm_base_m(arms: RobotArms, radar_world_m: np.ndarray, arm: str) -> np.ndarray:
    """Shoulder (base) of an arm (world): the right arm at +x of the radar, the left mirrored."""
    sx = 1.0 if arm == "right" else -1.0
    ox, oy, oz = arms.base_offset_m
    return np.asarray(radar_world_m, float) + np.array([sx * ox, oy, oz])


def arm_chain_m(
    arms: RobotArms, radar_world_m: np.ndarray, arm: str, yaw: float, pitch1: float, pitch2: float
) -> tuple[list[np.ndarray], np.ndarray, np.ndarray]:
    """Forward kinematics of one arm (the one definition the simulator and the robot share):
    the joints [base, elbow, wrist, tool tip] (world) and the unit directions of the upper arm
    and of the forearm (the gripper link continues the forearm)."""
    d1 = np.array([np.sin(yaw) * np.cos(pitch1), np.cos(yaw) * np.cos(pitch1), np.sin(pitch1)])
    p2 = pitch1 + pitch2
    d2 = np.array([np.sin(yaw) * np.cos(p2), np.cos(yaw) * np.cos(p2), np.sin(p2)])
    l1, l2, l3 = arms.link_lengths_m
    base = arm_base_m(arms, radar_world_m, arm)
    elbow = base + l1 * d1
    wrist = elbow + l2 * d2
    return [base, elbow, wrist, wrist + l3 * d2], d1, d2


def link_points(arms: RobotArms, radar_world_m: np.ndarray, joints: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Sample points [2 arms * 3 links * POINTS_PER_LINK, 3] (world) and the link index of each."""
    pts, link_id = [], []
    for arm, name in enumerate(SIM_ARM_ORDER):
        chain, d1, d2 = arm_chain_m(arms, radar_world_m, name, *joints[arm])
        starts = chain[:3]
        dirs = [d1, d2, d2]
        for li, (s, d, length) in enumerate(zip(starts, dirs, arms.link_lengths_m, strict=False)):
            f = (np.arange(POINTS_PER_LINK) + 0.5) / POINTS_PER_LINK
            pts.append(s + f[:, None] * length * d)
            link_id.append(np.full(POINTS_PER_LINK, arm * 3 + li))
    return np.concatenate(pts), np.concatenate(link_id)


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
