"""Demonstrations: the closed loop in simulation with the scripted expert, written as a LeRobot
v3.0 dataset (`mmhri.data.lerobot`) that robot-learning code — LeRobot, openpi's fine-tuning — reads.

Every control step (50 Hz) is one frame:

| feature | what |
|---|---|
| observation.images.cam_high, cam_left_wrist, cam_right_wrist | the three cameras, video (224 x 224) |
| observation.state | the 14 joint positions (ALOHA layout, `mmhri.policy.protocol`) |
| action | the 14 joint targets the expert sent |
| task (task_index) | the structured instruction the policy was given, as text (the VLA prompt) |
| instruction.stage / side / may_act / distance_m | the instruction's fields (stage and side as indices) |
| human.valid / action / root_m / distance_m | the human state the instruction was made from |

The human state and the instruction change at the radar's 10 frames/s and are held between.
`human_source`: "truth" (the simulator's person: what a teleoperator recording with a perfect
perception system would get), "radar" (the shipped perception on rendered radar frames, as the
robot serves), or "camera" (the RGB reference). The expert never sees the human state except
through the instruction, as a learned policy would.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from mmhri.data.lerobot import DEFAULT_VIDEO_CODEC
from mmhri.labels import ACTIONS
from mmhri.policy.protocol import ACTION_DIM, IMAGE_KEYS, IMAGE_SHAPE
from mmhri.reasoning.stage import STAGES
from mmhri.robot.env import CONTROL_HZ, DeliveryEnv
from mmhri.robot.table2 import trial_specs
from mmhri.robot.trials import run_trial_spec
from mmhri.runtime.config import RuntimeConfig
from mmhri.runtime.session import RobotSession, state_dict

SIDES = ("left", "right")
HUMAN_SOURCES = {"truth": "gt", "radar": "radar", "camera": "rgb"}
STATE_NAMES = [
    f"{arm}_{j}"
    for arm in ("left", "right")
    for j in ("waist", "shoulder", "elbow", "forearm_roll", "wrist_angle", "wrist_rotate", "gripper")
]


def features(image_hw: tuple[int, ...]) -> dict:
    """The LeRobot features of a demonstration frame (`image_hw`: height, width)."""
    h, w = image_hw
    video = {"dtype": "video", "shape": [h, w, 3], "names": ["height", "width", "channels"]}
    return {
        **{f"observation.images.{k}": dict(video) for k in IMAGE_KEYS},
        "observation.state": {"dtype": "float32", "shape": [ACTION_DIM], "names": STATE_NAMES},
        "action": {"dtype": "float32", "shape": [ACTION_DIM], "names": STATE_NAMES},
        "instruction.stage": {"dtype": "int64", "shape": [1], "names": list(STAGES)},
        "instruction.side": {"dtype": "int64", "shape": [1], "names": list(SIDES)},
        "instruction.may_act": {"dtype": "int64", "shape": [1], "names": None},
        "instruction.distance_m": {"dtype": "float32", "shape": [1], "names": None},
        "human.valid": {"dtype": "int64", "shape": [1], "names": None},
        "human.action": {"dtype": "int64", "shape": [1], "names": ["none", *ACTIONS]},  # 0: no valid state
        "human.root_m": {"dtype": "float32", "shape": [3], "names": ["x", "y", "z"]},
        "human.distance_m": {"dtype": "float32", "shape": [1], "names": None},
    }


@dataclass
class EpisodeRecord:
    """The frames of one episode, as the LeRobot writer takes them."""

    data: dict[str, list]
    videos: dict[str, list]
    tasks: list[str]

    @classmethod
    def empty(cls) -> EpisodeRecord:
        keys = [k for k, f in features((1, 1)).items() if f["dtype"] != "video"]
        return cls({k: [] for k in keys}, {f"observation.images.{k}": [] for k in IMAGE_KEYS}, [])

    def add(self, env: DeliveryEnv, obs: dict, action: np.ndarray, session: RobotSession) -> None:
        """One control step of a simulated episode (`run_trial`'s `on_step`)."""
        self.add_frame(
            env.images(video=True),
            obs["state"],
            action,
            dataclasses.asdict(session.instruction),
            state_dict(session.state),
        )

    def add_frame(self, images_hwc: dict, state, action, instruction: dict, human: dict) -> None:
        """One frame: camera name -> uint8 [H, W, 3] (or [H, W, 4], the 4th byte unused), joint
        state and action [14], the instruction as a dict (`RobotInstruction` fields) and the
        human state as the session reports it (`runtime.session.state_dict`)."""
        d = self.data
        for k in IMAGE_KEYS:
            self.videos[f"observation.images.{k}"].append(images_hwc[k])
        d["observation.state"].append(np.asarray(state, np.float32))
        d["action"].append(np.asarray(action, np.float32))
        stage = instruction.get("stage")
        d["instruction.stage"].append(STAGES.index(stage) if stage in STAGES else STAGES.index("pause"))
        d["instruction.side"].append(SIDES.index(instruction["side"]) if instruction.get("side") in SIDES else 0)
        d["instruction.may_act"].append(int(bool(instruction.get("may_act"))))
        d["instruction.distance_m"].append(float(instruction.get("distance_m", np.nan)))
        valid = bool(human.get("valid"))
        root = np.asarray(human["root_m"], np.float32) if valid else np.full(3, np.nan, np.float32)
        d["human.valid"].append(int(valid))
        d["human.action"].append(1 + int(human["action"]) if valid else 0)
        d["human.root_m"].append(root)
        d["human.distance_m"].append(float(np.hypot(root[0], root[1])) if valid else np.nan)
        self.tasks.append(str(instruction.get("text", "")))

    def __len__(self) -> int:
        return len(self.tasks)

    def arrays(self) -> tuple[dict[str, np.ndarray], dict[str, list[np.ndarray]]]:
        """The data columns as arrays [T, ...]; the videos as lists of frames (the writer encodes
        them one by one: stacking an episode's frames would copy ~0.5 GB)."""
        return {k: np.asarray(v) for k, v in self.data.items()}, dict(self.videos)


def record_demos(
    out_dir: str | Path,
    scenes: list[str],
    episodes: int,
    seed: int = 0,
    human_source: str = "truth",
    video_codec: str = DEFAULT_VIDEO_CODEC,
    on_episode: Callable[[int, dict], None] | None = None,
) -> dict:
    """Record `episodes` demonstrations per scene into a new LeRobot dataset; returns a summary."""
    from mmhri.data.lerobot import LeRobotWriter

    mode = HUMAN_SOURCES[human_source]
    runtime = RuntimeConfig()  # the served configuration: the instructions are those the robot gets
    perceiver = None
    if mode == "radar":
        from mmhri.radar.profiles import load_profile

        perceiver = runtime.perceiver(runtime.load_model(load_profile()))
    writer = LeRobotWriter(
        out_dir, CONTROL_HZ, features(IMAGE_SHAPE[1:]), robot_type="mmhri_sim_bimanual", video_codec=video_codec
    )
    summary = {"episodes": 0, "frames": 0, "delivered": 0, "retrieved": 0, "sim_seconds": 0.0, "wall_s": 0.0}
    t0 = time.perf_counter()
    for scene in scenes:
        for spec in trial_specs(scene, episodes, seed):
            rec = EpisodeRecord.empty()
            log = run_trial_spec(spec, mode, perceiver=perceiver, runtime=runtime, on_step=rec.add)
            data, videos = rec.arrays()
            ep = writer.add_episode(data, videos, rec.tasks)
            summary["episodes"] += 1
            summary["frames"] += len(rec.tasks)
            summary["delivered"] += int(log.delivered_side is not None)
            summary["retrieved"] += int(bool(log.retrieved))
            summary["sim_seconds"] += len(rec.tasks) / CONTROL_HZ
            if on_episode:
                on_episode(ep, {"scene": scene, "seed": spec["seed"], "frames": len(rec.tasks)})
    writer.close()
    summary["wall_s"] = round(time.perf_counter() - t0, 1)
    return summary
