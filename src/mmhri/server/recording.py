"""`mmhri serve --record DIR`: what served robots send and get, as a LeRobot v3.0 dataset.

Every robot connection becomes one episode, every request one frame (the robot asks once a radar
frame, 10 frames/s): the three cameras and the joint state it sent, the structured instruction
and the human state the server answered with (the prompt a VLA is trained on), and the action —
the robot's own command when it sends one (`observation["action"]`, float [14]: a teleoperated
robot sends what its operator commanded, and that is the demonstration), else the first step of
the chunk the server returned. The layout is that of `mmhri demos record` (`mmhri.robot.demos`),
so `mmhri policy train` and openpi's fine-tuning read both alike. The dataset appears when the
server stops (`LeRobotWriter`: nothing half-written is left behind).
"""

from __future__ import annotations

import threading
from pathlib import Path

import numpy as np

from mmhri.data.lerobot import DEFAULT_VIDEO_CODEC
from mmhri.errors import MmhriError
from mmhri.policy.protocol import ACTION_DIM, IMAGE_KEYS, IMAGE_SHAPE
from mmhri.policy.wire import Observation, Reply
from mmhri.robot.demos import EpisodeRecord, features

SERVED_FPS = 10  # one request a radar frame


def robot_action(obs: Observation, reply: Reply) -> np.ndarray:
    """The frame's action: the robot's own command if it sent one, else the chunk's first step."""
    sent = obs.get("action")
    if sent is None:
        return np.asarray(reply["actions"][0], np.float32)
    a = np.asarray(sent, np.float32)
    if a.shape != (ACTION_DIM,) or not np.isfinite(a).all():
        raise MmhriError(f"observation['action'] must be {ACTION_DIM} finite numbers (the robot's command)")
    return a


class ServeRecorder:
    def __init__(self, root: str | Path, fps: int = SERVED_FPS, video_codec: str = DEFAULT_VIDEO_CODEC):
        from mmhri.data.lerobot import LeRobotWriter

        self.writer = LeRobotWriter(
            root, fps, features(IMAGE_SHAPE[1:]), robot_type="mmhri_served", video_codec=video_codec
        )
        self._lock = threading.Lock()
        self.episodes = 0

    def episode(self) -> EpisodeRecord:
        """The buffer of one connection."""
        return EpisodeRecord.empty()

    @staticmethod
    def add(record: EpisodeRecord, obs: Observation, reply: Reply) -> None:
        """One request (a checked observation with images) and the server's reply."""
        sent = obs.get("images")
        if sent is None:
            raise MmhriError("a recording server needs the camera images in every observation")
        images = {k: np.ascontiguousarray(np.asarray(sent[k]).transpose(1, 2, 0)) for k in IMAGE_KEYS}
        record.add_frame(images, obs["state"], robot_action(obs, reply), reply["instruction"], reply["human_state"])

    def finish(self, record: EpisodeRecord) -> None:
        """The connection closed: its frames become an episode (none: nothing is written)."""
        if not len(record):
            return
        data, videos = record.arrays()
        with self._lock:  # connections end on their own threads
            self.writer.add_episode(data, videos, record.tasks)
            self.episodes += 1

    def close(self) -> Path:
        with self._lock:
            return self.writer.close()
