"""Robot instructions: five structured fields and the imperative text built from them.

Fields: object, stage (idle, deliver, wait, retrieve, pause), receiving side (the robot's left or
right: +x of the radar frame is the robot's right), pose summary, safety (distance against the
safety distance). The text names the arm, the object, the delivery box, and whether the robot may
act. Templates are a plain dict, replaceable by the caller.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mmhri.labels import ACTIONS
from mmhri.perception.state import HumanState

SIDE_DEADBAND_M = 0.15
SITTING_ROOT_Z_M = -0.45  # pelvis this far below a chest-height radar: seated

TEMPLATES = {
    "idle": "Keep both arms still in the home pose; the {object} stays on the table until the person greets.",
    "deliver": "Pick up the {object} with the {arm} arm, put it in the delivery box and push the box to the {side} "
    "side of the table.",
    "wait": "Keep the delivery box with the {object} on the {side} side of the table and hold both arms still.",
    "retrieve": "Pull the delivery box back from the {side} side to the centre of the table with the {arm} arm.",
    "pause": "Stop all motion now and hold both arms still: {reason}.",
}


@dataclass(frozen=True)
class RobotInstruction:
    object: str
    stage: str
    side: str  # "left" | "right" (the robot's)
    pose: str
    distance_m: float
    safe: bool
    may_act: bool
    text: str


def receiving_side(state: HumanState) -> str:
    """The robot's side the person stands on; near the centre, the side of their raised hand."""
    x = float(state.root_m[0])
    if abs(x) < SIDE_DEADBAND_M:
        wrists = state.joints_m[[4, 7]]
        x = float(wrists[np.argmax(wrists[:, 2]), 0])
    return "right" if x >= 0 else "left"


def pose_summary(state: HumanState) -> str:
    if not state.valid:
        return f"unknown ({state.reason})"
    posture = "sitting" if state.root_m[2] < SITTING_ROOT_Z_M else "standing"
    d = float(np.hypot(state.root_m[0], state.root_m[1]))
    side = "right" if state.root_m[0] >= 0 else "left"
    action = ACTIONS[state.action].replace("_", " ")
    return f"{posture}, {d:.1f} m away, {abs(state.root_m[0]):.1f} m to the robot's {side}, {action}"


def build_instruction(
    obj: str,
    stage: str,
    side: str,
    state: HumanState | None,
    safety_distance_m: float,
    pause_reason: str = "",
    templates: dict = TEMPLATES,
) -> RobotInstruction:
    distance = float(np.hypot(state.root_m[0], state.root_m[1])) if state is not None and state.valid else float("nan")
    safe = bool(state is not None and state.valid and distance >= safety_distance_m)
    may_act = stage in ("deliver", "retrieve") and safe
    text = templates[stage].format(
        object=obj, arm=side, side=side, reason=pause_reason or "the person's state is unknown"
    )
    return RobotInstruction(
        object=obj,
        stage=stage,
        side=side,
        pose=pose_summary(state) if state is not None else "unknown (no radar frames)",
        distance_m=distance,
        safe=safe,
        may_act=may_act,
        text=text,
    )
