"""The built-in policy of the simulated delivery task: carries out each instruction.

It reads the structured instruction (stage, side) and the simulator's privileged table state
(observation["task"], the `TableOracle`: object, box, what each gripper holds), plans the next
motion primitive of the stage and returns a chunk of `horizon` absolute joint targets, like a VLA would:

- deliver: the side's arm grasps the object, places it in the box, takes the box by its near
  rim, pushes it to the side's delivery zone and lets go;
- retrieve: the side's arm takes the box and pulls it back to the centre, lets go;
- idle, wait, pause (and any instruction that may not act): hold still where the arms are.

Tool paths are straight lines at `TOOL_SPEED_MPS`, turned into joints by `solve_ik`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from mmhri.embodiment import (
    GRIPPER,
    GRIPPER_CLOSED,
    GRIPPER_OPEN,
    RobotArms,
    arm_slice,
    solve_ik,
    tool_m,
)
from mmhri.policy.protocol import ACTION_HORIZON
from mmhri.robot.task import OBJECT_HEIGHT_M, TableLayout, TableOracle

if TYPE_CHECKING:
    from mmhri.robot.env import DeliveryEnv

TOOL_SPEED_MPS = 0.2  # a cautious speed beside people
CONTROL_DT_S = 0.02
AT_M = 0.012  # a waypoint is reached within this
HOVER_M = 0.12


@dataclass
class ScriptedDeliveryPolicy:
    layout: TableLayout
    arms: RobotArms
    radar_world_m: np.ndarray
    horizon: int = ACTION_HORIZON

    @classmethod
    def for_env(cls, env: DeliveryEnv) -> ScriptedDeliveryPolicy:
        """The expert of the table of `env`'s current episode."""
        return cls(env.task.layout, env.scene.arms, env.sim.origin)

    def reset(self) -> None:
        pass

    def infer(self, obs: dict) -> dict:
        q = np.asarray(obs["state"], np.float64)
        ins = obs.get("instruction") or {}
        stage, side = ins.get("stage", "pause"), ins.get("side", "right")
        chunk = np.repeat(q[None], self.horizon, axis=0)
        if ins.get("may_act") and stage in ("deliver", "retrieve") and "task" in obs:
            target, grip = self._next_primitive(q, side, stage, TableOracle.from_vector(obs["task"]))
            chunk[:, arm_slice(side)] = self._move(q[arm_slice(side)], side, target, grip)
        return {"actions": chunk.astype(np.float32), "primitive": stage}

    # ------------------------------------------------------------------ planning
    def _next_primitive(
        self, q: np.ndarray, arm: str, stage: str, table: TableOracle
    ) -> tuple[np.ndarray | None, float]:
        """(tool target or None to stay, gripper command) for the arm's next primitive."""
        obj, box, in_box, holds = table.object_m, table.box_xy_m, table.in_box, table.holds(arm)
        tool = tool_m(self.arms, self.radar_world_m, arm, q[arm_slice(arm)])
        gripper = q[arm_slice(arm)][GRIPPER]
        top = self.layout.top_z_m
        if stage == "deliver" and not in_box:
            if holds == "object":  # carry above the box, then drop
                above_box = np.array([box[0], box[1], top + OBJECT_HEIGHT_M + HOVER_M])
                return (above_box, GRIPPER_OPEN) if self._at(tool, above_box) else (above_box, GRIPPER_CLOSED)
            return self._take(tool, gripper, np.array([obj[0], obj[1], top + OBJECT_HEIGHT_M / 2]))
        goal_xy = self.layout.zone_xy_m(arm) if stage == "deliver" else self.layout.box_start_xy_m
        grasp_goal = self.layout.box_grasp_m(goal_xy)
        if holds == "box":
            return (grasp_goal, GRIPPER_OPEN) if self._at(tool, grasp_goal) else (grasp_goal, GRIPPER_CLOSED)
        if np.linalg.norm(box - goal_xy) < 0.02:  # box where it belongs: back off above it
            return np.array([tool[0], tool[1], top + HOVER_M + 0.1]), GRIPPER_OPEN
        return self._take(tool, gripper, self.layout.box_grasp_m(box))

    def _take(self, tool: np.ndarray, gripper: float, at: np.ndarray) -> tuple[np.ndarray, float]:
        """Approach from above, descend, close."""
        above = at + np.array([0.0, 0.0, HOVER_M])
        if np.linalg.norm(tool[:2] - at[:2]) > AT_M:
            if tool[2] < above[2] - 0.03 and np.linalg.norm(tool[:2] - at[:2]) > 0.05:
                return np.array([tool[0], tool[1], above[2]]), GRIPPER_OPEN  # lift first
            return above, GRIPPER_OPEN
        if gripper < GRIPPER_OPEN - 0.05 and not self._at(tool, at):
            return above, GRIPPER_OPEN  # a missed grasp: open and try again
        return (at, GRIPPER_CLOSED) if self._at(tool, at) else (at, GRIPPER_OPEN)

    @staticmethod
    def _at(tool: np.ndarray, p: np.ndarray) -> bool:
        return bool(np.linalg.norm(tool - p) < AT_M)

    def _move(self, q_arm: np.ndarray, arm: str, target: np.ndarray | None, grip: float) -> np.ndarray:
        """`horizon` joint targets of one arm moving its tool on a straight line to `target`."""
        out = np.repeat(q_arm[None], self.horizon, axis=0)
        out[:, GRIPPER] = grip
        if target is None:
            return out
        tool = tool_m(self.arms, self.radar_world_m, arm, q_arm)
        step = TOOL_SPEED_MPS * CONTROL_DT_S
        d = target - tool
        dist = float(np.linalg.norm(d))
        for k in range(self.horizon):
            p = target if dist <= step * (k + 1) else tool + d * (step * (k + 1) / dist)
            out[k, :3] = solve_ik(self.arms, self.radar_world_m, arm, p)
        return out
