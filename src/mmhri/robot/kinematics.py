"""Dual-arm kinematics in the ALOHA joint layout.

The 14-number joint state (and every action step) is, as in ALOHA/openpi (the layout is defined
in `mmhri.policy.protocol`): `[left waist, left shoulder, left elbow, left forearm roll, left wrist
pitch, left wrist roll, left gripper, right ... (same 7)]`, radians, gripper 0 (closed) .. 1 (open).

The waist / shoulder / elbow joints are the radar simulator's arm joints (yaw, shoulder pitch,
elbow pitch; `mmhri.sim.arm`), so the arm the radar sees is the arm the policy moves. The wrist
joints do not move the tool point in this model (the gripper link continues the forearm).
Positions here are in the world frame of the scene (z up, radar at (0, 0, height)).
"""

from __future__ import annotations

import numpy as np

from mmhri.policy.protocol import (  # noqa: F401 - the action layout, defined by the policy seam, re-exported here
    ACTION_DIM,
    ARMS,
    GRIPPER,
    GRIPPER_CLOSED,
    GRIPPER_OPEN,
    JOINTS_PER_ARM,
    arm_slice,
)
from mmhri.sim.arm import SIM_ARM_ORDER, arm_base_m, arm_chain_m
from mmhri.sim.scene import RobotArms

HOME_ARM = np.array([0.0, 1.25, -2.18, 0.0, 0.0, 0.0, GRIPPER_OPEN])  # tool 0.31 m ahead of the shoulder, just below it
HOME = np.concatenate([HOME_ARM, HOME_ARM])
# The arm's mechanical range per joint (rad; the gripper closed .. open): the waist a half turn
# ahead, the shoulder from slightly below horizontal to past vertical, the elbow folded up to
# straight (this model's elbow-up convention), the wrist joints a full turn. The scripted expert
# works inside it (waist −0.65 .. 0.69, shoulder 0.02 .. 1.25, elbow −2.18 .. −0.47 in its
# demonstrations); the robot clamps every joint target to it, whatever a policy sends.
ARM_LOW = np.array([-np.pi / 2, -0.3, -2.8, -np.pi, -np.pi, -np.pi, GRIPPER_CLOSED])
ARM_HIGH = np.array([np.pi / 2, 1.8, 0.0, np.pi, np.pi, np.pi, GRIPPER_OPEN])
JOINT_LOW, JOINT_HIGH = np.tile(ARM_LOW, len(ARMS)), np.tile(ARM_HIGH, len(ARMS))


base_m = arm_base_m  # the arm's shoulder, as the simulator places it


def tool_m(arms: RobotArms, radar_world_m: np.ndarray, arm: str, q_arm: np.ndarray) -> np.ndarray:
    """Gripper tip position of one arm from its 7 joints (the simulator's forward kinematics)."""
    return arm_chain_m(arms, radar_world_m, arm, float(q_arm[0]), float(q_arm[1]), float(q_arm[2]))[0][3]


def solve_ik(arms: RobotArms, radar_world_m: np.ndarray, arm: str, target_m: np.ndarray) -> np.ndarray:
    """Waist, shoulder, elbow [3] placing the gripper tip at `target_m` (elbow up; clamped to reach)."""
    p = np.asarray(target_m, float) - base_m(arms, radar_world_m, arm)
    l1, l2 = arms.link_lengths_m[0], arms.link_lengths_m[1] + arms.link_lengths_m[2]
    yaw = float(np.arctan2(p[0], p[1]))
    rho, z = float(np.hypot(p[0], p[1])), float(p[2])
    dist = float(np.clip(np.hypot(rho, z), abs(l1 - l2) + 1e-3, l1 + l2 - 1e-3))
    scale = dist / max(np.hypot(rho, z), 1e-9)
    rho, z = rho * scale, z * scale
    cos_elbow = (dist**2 - l1**2 - l2**2) / (2 * l1 * l2)
    p2 = -float(np.arccos(np.clip(cos_elbow, -1.0, 1.0)))  # elbow above the line shoulder -> tool
    p1 = float(np.arctan2(z, rho) - np.arctan2(l2 * np.sin(p2), l1 + l2 * np.cos(p2)))
    return np.array([yaw, p1, p2])


def sim_arm_joints(q: np.ndarray) -> np.ndarray:
    """14-number state -> the radar simulator's arm joints [SIM_ARM_ORDER] x [yaw, pitch1, pitch2]."""
    q = np.asarray(q, float)
    return np.stack([q[arm_slice(arm)][:3] for arm in SIM_ARM_ORDER])
