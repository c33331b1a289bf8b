"""Policies composed by wrapping: each wrapper is itself a policy.

- `ChunkCut`: keep the first `horizon` steps (openpi's pi0.5 returns 50, the robot runs 20);
- `InstructionInjection`: put the current instruction into the observation (text as "prompt",
  the structured fields as "instruction") before the wrapped policy sees it;
- `HoldUnlessActing`: when the instruction does not let the robot act (idle, wait, pause), the
  chunk is the current joint state held — whatever the wrapped policy answered. No learned or
  remote policy is trusted to stop on its own; the scripted expert holds there anyway;
- `Recording`: keep every (observation summary, actions) pair, for logs and replays.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable

import numpy as np

from mmhri.errors import MmhriError
from mmhri.policy.protocol import Policy, check_actions
from mmhri.reasoning.instruction import RobotInstruction


class ChunkCut:
    def __init__(self, policy: Policy, horizon: int):
        self.policy, self.horizon = policy, horizon

    def infer(self, obs: dict) -> dict:
        out = dict(self.policy.infer(obs))
        out["actions"] = check_actions(out, self.horizon)[: self.horizon]
        return out

    def reset(self) -> None:
        self.policy.reset()


class InstructionInjection:
    def __init__(self, policy: Policy, instruction: Callable[[], RobotInstruction]):
        self.policy, self.instruction = policy, instruction

    def infer(self, obs: dict) -> dict:
        ins = self.instruction()
        return self.policy.infer({**obs, "prompt": ins.text, "instruction": dataclasses.asdict(ins)})

    def reset(self) -> None:
        self.policy.reset()


class HoldUnlessActing:
    """Inside `InstructionInjection` (it reads obs["instruction"]["may_act"]). The reply says
    "held": True when it replaced the policy's chunk."""

    def __init__(self, policy: Policy):
        self.policy = policy

    def infer(self, obs: dict) -> dict:
        out = dict(self.policy.infer(obs))
        if not (obs.get("instruction") or {}).get("may_act", False):
            if "state" not in obs:
                raise MmhriError("the arms cannot be held without the observation's joint state ('state')")
            actions = check_actions(out)
            state = np.asarray(obs["state"], actions.dtype)
            out["actions"] = np.repeat(state[None], len(actions), axis=0)
            out["held"] = True
        return out

    def reset(self) -> None:
        self.policy.reset()


class Recording:
    def __init__(self, policy: Policy):
        self.policy = policy
        self.records: list[dict] = []

    def infer(self, obs: dict) -> dict:
        t0 = time.perf_counter()
        out = self.policy.infer(obs)
        self.records.append(
            {
                "prompt": obs.get("prompt", ""),
                "state": np.asarray(obs.get("state")).copy(),
                "actions": np.asarray(out["actions"]).copy(),
                "infer_ms": 1e3 * (time.perf_counter() - t0),
            }
        )
        return out

    def reset(self) -> None:
        self.policy.reset()
