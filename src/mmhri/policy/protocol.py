"""The policy protocol and the observation it takes (ALOHA layout, as openpi's pi0.5 expects).

A policy is anything with `infer(obs: dict) -> dict` (the result has "actions", float
[horizon, 14]) and `reset()`: the same shape as `openpi_client.base_policy.BasePolicy`, so an
openpi policy object can be used here unchanged and ours can be served to openpi clients.

Observation keys (typed in `mmhri.policy.wire`: `Observation`, `RadarPayload`, `Reply`):
- "state": float [14] joint positions (the layout below);
- "images": {"cam_high", "cam_left_wrist", "cam_right_wrist"} -> uint8 [3, 224, 224];
- "prompt": str, the instruction text;
- optional "instruction": the structured RobotInstruction as a dict (built-in policies use it);
- optional "task": float [8], the simulator's privileged table state (scripted policy only);
- optional "radar": one radar frame (`wire.parse_radar` checks it).
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np

from mmhri.embodiment import (  # noqa: F401 - the action layout (ALOHA / openpi), re-exported for policies
    ACTION_DIM,
    ARMS,
    GRIPPER,
    GRIPPER_CLOSED,
    GRIPPER_OPEN,
    JOINTS_PER_ARM,
    arm_slice,
)
from mmhri.errors import MmhriError
from mmhri.policy.wire import Observation, ObservationError, RadarPayload

ACTION_HORIZON = 20
IMAGE_KEYS = ("cam_high", "cam_left_wrist", "cam_right_wrist")
IMAGE_SHAPE = (3, 224, 224)
MAX_STATE_ABS = 100.0  # joint positions (rad) and gripper openings: anything larger is not a robot
WIRE_SCHEMA_VERSION = 1  # the observation / reply layout above; sent in the server's connect metadata


def fake_observation(prompt: str = "Bring me water", radar: RadarPayload | None = None) -> Observation:
    """A well-formed observation — zero joint state, black camera images, `prompt` — for tests,
    benchmarks and examples; `radar` becomes obs["radar"] when given."""
    obs: Observation = {
        "state": np.zeros(ACTION_DIM, np.float32),
        "images": {k: np.zeros(IMAGE_SHAPE, np.uint8) for k in IMAGE_KEYS},
        "prompt": prompt,
    }
    if radar is not None:
        obs["radar"] = radar
    return obs


@runtime_checkable
class Policy(Protocol):
    def infer(self, obs: dict) -> dict: ...

    def reset(self) -> None: ...


def check_observation(obs: object, need_images: bool = True) -> Observation:
    """Validate an ALOHA observation; raises `ObservationError` naming the bad key. (Its radar
    payload, if any, is checked by `wire.parse_radar` where it is read.)"""
    if not isinstance(obs, dict):
        raise ObservationError(f"observation must be a map, got {type(obs).__name__}")
    state = obs.get("state")
    if not isinstance(state, np.ndarray) or state.shape != (ACTION_DIM,) or state.dtype.kind not in "fiu":
        got = f"{state.dtype}{list(state.shape)}" if isinstance(state, np.ndarray) else type(state).__name__
        raise ObservationError(f"observation['state'] must be a numeric array of shape [{ACTION_DIM}], got {got}")
    if not np.isfinite(state).all() or np.abs(state).max(initial=0) > MAX_STATE_ABS:
        raise ObservationError(
            f"observation['state'] must be finite joint positions within ±{MAX_STATE_ABS:g} (no NaN or inf)"
        )
    if "task" in obs:
        task = obs["task"]
        if (
            not isinstance(task, np.ndarray)
            or task.shape != (8,)
            or task.dtype.kind not in "fiu"
            or not np.isfinite(task).all()
        ):
            got = f"{task.dtype}{list(task.shape)}" if isinstance(task, np.ndarray) else type(task).__name__
            raise ObservationError(
                "observation['task'] must be a finite numeric array of shape [8] (the simulated table state), got "
                f"{got}"
            )
        if task[6] not in (0, 1, 2) or task[7] not in (0, 1, 2):
            raise ObservationError("observation['task'][6:8] (what each gripper holds) must be 0, 1 or 2")
    if "prompt" in obs and not isinstance(obs["prompt"], str):
        raise ObservationError(f"observation['prompt'] must be text, got {type(obs['prompt']).__name__}")
    if need_images:
        images = obs.get("images")
        if not isinstance(images, dict):
            raise ObservationError("observation['images'] must be a map of camera name -> uint8 [3, 224, 224]")
        for k in IMAGE_KEYS:
            im = images.get(k)
            if not isinstance(im, np.ndarray) or im.dtype != np.uint8 or im.shape != IMAGE_SHAPE:
                got = f"{im.dtype}{list(im.shape)}" if isinstance(im, np.ndarray) else type(im).__name__
                raise ObservationError(f"observation['images'][{k!r}] must be uint8 {list(IMAGE_SHAPE)}, got {got}")
    return obs  # pyright: ignore[reportReturnType] (checked above: the keys an Observation has)


def check_actions(result: dict, horizon: int | None = None) -> np.ndarray:
    actions = np.asarray(result.get("actions")) if isinstance(result, dict) else None
    if actions is None or actions.ndim != 2 or actions.shape[1] != ACTION_DIM:
        raise MmhriError(
            f"policy returned no [horizon, {ACTION_DIM}] 'actions' (got "
            f"{None if actions is None else list(actions.shape)})"
        )
    if horizon is not None and actions.shape[0] < horizon:
        raise MmhriError(f"policy returned {actions.shape[0]} action steps, fewer than the horizon {horizon}")
    return actions
