"""The robot's body, defined once: two arms, their joint layout, range and kinematics.

Used by the radar simulator (the arms are metal links the radar sees), by the simulated robot
(it moves them) and by the policy seam (its actions are their joint targets).

The joint layout is ALOHA's, as openpi's pi0.5 expects: 14 numbers per step, the state and every
action alike — `[left waist, left shoulder, left elbow, left forearm roll, left wrist pitch, left
wrist roll, left gripper, right ... (same 7)]`, joints in radians, grippers 0 (closed) .. 1 (open).

Kinematics: each arm's base (shoulder) sits at the chest beside the radar, the right arm at +x,
the left mirrored; the waist / shoulder / elbow joints are yaw, shoulder pitch and elbow pitch,
links upper arm -> forearm -> gripper (the gripper link continues the forearm, so the wrist
joints do not move the tool point in this model). Positions are in the scene's world frame
(x to the radar's right, y along its boresight, z up; `mmhri.sim.scene`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from jaxtyping import Float

# ---- the joint layout (ALOHA / openpi) ----
ARMS = ("left", "right")
JOINTS_PER_ARM = 7
ACTION_DIM = len(ARMS) * JOINTS_PER_ARM
GRIPPER = 6  # index of the gripper inside an arm's 7
GRIPPER_OPEN, GRIPPER_CLOSED = 1.0, 0.0
SIM_ARM_ORDER = ("right", "left")  # the order of the radar simulator's arm rows ([2, 3] yaw, pitch1, pitch2)


def arm_slice(arm: str) -> slice:
    """The 7 entries of `arm` ('left' or 'right') in a 14-number state or action."""
    i = ARMS.index(arm)
    return slice(i * JOINTS_PER_ARM, (i + 1) * JOINTS_PER_ARM)


# ---- the joints' range and the home pose ----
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


# ---- the arms' geometry and forward / inverse kinematics ----
@dataclass(frozen=True)
class RobotArms:
    """The robot's two arms as metal links (base at the chest beside the radar); a scene's `[arms]`."""

    enabled: bool = True
    motion: str = "reach"  # reach | still | external (joint trajectory given to the simulator)
    base_offset_m: tuple[float, float, float] = (0.22, 0.05, -0.12)  # right arm; the left is mirrored
    link_lengths_m: tuple[float, float, float] = (0.28, 0.25, 0.12)
    link_radius_m: float = 0.035
    reach_period_s: float = 8.0


def arm_base_m(arms: RobotArms, radar_world_m: Float[np.ndarray, 3], arm: str) -> Float[np.ndarray, 3]:
    """Shoulder (base) of an arm (world): the right arm at +x of the radar, the left mirrored."""
    sx = 1.0 if arm == "right" else -1.0
    ox, oy, oz = arms.base_offset_m
    return np.asarray(radar_world_m, float) + np.array([sx * ox, oy, oz])


def arm_chain_m(
    arms: RobotArms,
    radar_world_m: Float[np.ndarray, 3],
    arm: str,
    yaw: float | np.ndarray,
    pitch1: float | np.ndarray,
    pitch2: float | np.ndarray,
) -> tuple[list[np.ndarray], np.ndarray, np.ndarray]:
    """Forward kinematics of one arm: the joints [base, elbow, wrist, tool tip] (world) and the
    unit directions of the upper arm and of the forearm (the gripper link continues the forearm).
    Angles may be arrays (several instants at once): the joints but the base and the directions
    then have their shape plus a last axis of 3."""
    d1 = np.stack([np.sin(yaw) * np.cos(pitch1), np.cos(yaw) * np.cos(pitch1), np.sin(pitch1)], axis=-1)
    p2 = np.add(pitch1, pitch2)
    d2 = np.stack([np.sin(yaw) * np.cos(p2), np.cos(yaw) * np.cos(p2), np.sin(p2)], axis=-1)
    l1, l2, l3 = arms.link_lengths_m
    base = arm_base_m(arms, radar_world_m, arm)
    elbow = base + l1 * d1
    wrist = elbow + l2 * d2
    return [base, elbow, wrist, wrist + l3 * d2], d1, d2


def tool_m(
    arms: RobotArms, radar_world_m: Float[np.ndarray, 3], arm: str, q_arm: Float[np.ndarray, 7]
) -> Float[np.ndarray, 3]:
    """Gripper tip position of one arm from its 7 joints."""
    return arm_chain_m(arms, radar_world_m, arm, float(q_arm[0]), float(q_arm[1]), float(q_arm[2]))[0][3]


def solve_ik(
    arms: RobotArms, radar_world_m: Float[np.ndarray, 3], arm: str, target_m: Float[np.ndarray, 3]
) -> Float[np.ndarray, 3]:
    """Waist, shoulder, elbow [3] placing the gripper tip at `target_m` (elbow up; clamped to reach)."""
    p = np.asarray(target_m, float) - arm_base_m(arms, radar_world_m, arm)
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


def sim_arm_joints(q: Float[np.ndarray, 14]) -> Float[np.ndarray, "2 3"]:
    """14-number state -> the radar simulator's arm joints [SIM_ARM_ORDER] x [yaw, pitch1, pitch2]."""
    q = np.asarray(q, float)
    return np.stack([q[arm_slice(arm)][:3] for arm in SIM_ARM_ORDER])
