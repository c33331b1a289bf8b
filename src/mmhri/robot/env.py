"""The delivery task as a gymnasium environment, with the radar rendering the scene every 100 ms.

One `step` is one control step of the dual-arm robot (50 Hz): the action is the 14-number
absolute joint target of ALOHA (`mmhri.embodiment`), clamped to the joints' range and
reached at a limited joint speed.
Every fifth step (10 Hz, the radar's frame period) the radar simulator renders the person and the
robot arms as they actually moved (`info["radar_frame"]`, complex ADC cube), and
`info["truth"]` carries the person's true `HumanState` (for ground-truth runs and scoring).
Camera images for the policy come from `images()` (rendered on demand: they are the costly
part of an observation).
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np

from mmhri.embodiment import (
    ACTION_DIM,
    ARMS,
    GRIPPER,
    HOME,
    JOINT_HIGH,
    JOINT_LOW,
    arm_slice,
    sim_arm_joints,
    tool_m,
)
from mmhri.perception.state import HumanState
from mmhri.radar.config import RadarConfig
from mmhri.radar.profiles import load_profile
from mmhri.robot.cameras import render_cameras
from mmhri.robot.person import TrialPerson, trial_person
from mmhri.robot.task import TaskState, table_layout
from mmhri.sim.body import LABEL_INDEX
from mmhri.sim.scene import Scene, load_scene
from mmhri.sim.simulator import SceneSimulator

CONTROL_HZ = 50
STEPS_PER_RADAR_FRAME = 5
JOINT_SPEED_RADPS = 1.6
GRIPPER_SPEED_PER_S = 5.0


def truth_state(person: TrialPerson, sim: SceneSimulator, t_s: float) -> HumanState:
    joints_world, _ = person.episode.pose(t_s)
    j = sim.to_radar(joints_world)
    action = int(person.episode.label_at(np.array([t_s]))[0])
    p_action = np.zeros(3, np.float32)
    if action:
        p_action[action - 1] = 1.0
    return HumanState(
        timestamp_s=t_s,
        p_active=float(action > 0),
        p_action=p_action,
        root_m=j[0].astype(np.float32),
        joints_m=j[LABEL_INDEX].astype(np.float32),
        valid=True,
        n_points=0,
    )


class DeliveryEnv(gym.Env):
    metadata = {"render_modes": ["rgb_array"], "render_fps": CONTROL_HZ}

    def __init__(
        self,
        scene: str | Scene = "office-curtain",
        radar: RadarConfig | None = None,
        render_radar: bool = True,
        approach: bool | None = None,
        subject: tuple[str, int] = ("S01", 1),
        render_mode: str | None = None,
    ):
        self.scene = load_scene(scene) if isinstance(scene, str) else scene
        self.radar_cfg = radar or load_profile()
        self.render_radar, self.approach_opt, self.subject = render_radar, approach, subject
        self.render_mode = render_mode
        self.action_space = gym.spaces.Box(-np.pi, np.pi, (ACTION_DIM,), np.float32)
        self.observation_space = gym.spaces.Dict(
            {
                "state": gym.spaces.Box(-np.pi, np.pi, (ACTION_DIM,), np.float32),
                "task": gym.spaces.Box(-10.0, 10.0, (8,), np.float32),
            }
        )
        tables = [b for b in self.scene.boxes if b.kind == "table"]
        self.table_xy = np.array(tables[0].centre_m[:2]) if tables else np.array([0.0, 0.75])
        self.table_size: tuple[float, float] = (tables[0].size_m[0], tables[0].size_m[1]) if tables else (1.4, 0.7)
        self.dt = 1.0 / CONTROL_HZ
        self._images: dict[bool, dict[str, np.ndarray]] = {}  # this control step's camera images

    # ------------------------------------------------------------------ gymnasium
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        rng = self.np_random
        approach = bool(rng.random() < 0.5) if self.approach_opt is None else self.approach_opt
        self.person = trial_person(self.scene, rng, self.subject[0], self.subject[1], approach)
        self.task = TaskState.start(table_layout(self.scene, rng))
        self.q = HOME.astype(np.float64).copy()
        self.t_s, self.steps, self.frame_index = 0.0, 0, 0
        self._images = {}
        self._arm_t, self._arm_q = [0.0], [sim_arm_joints(self.q)]
        self.sim = SceneSimulator(
            self.radar_cfg, self.scene, seed=int(rng.integers(1 << 30)), arm_joints=self._arm_joints
        )
        return self._obs(), {
            "truth": truth_state(self.person, self.sim, 0.0),
            "side": self.person.side,
            "approach": approach,
        }

    def step(self, action):
        a = np.asarray(action, np.float64).reshape(ACTION_DIM)
        if not np.isfinite(a).all():
            raise ValueError("action contains NaN or inf")
        lim = np.full(ACTION_DIM, JOINT_SPEED_RADPS * self.dt)
        for arm in ARMS:
            lim[arm_slice(arm).start + GRIPPER] = GRIPPER_SPEED_PER_S * self.dt
        target = np.clip(a, JOINT_LOW, JOINT_HIGH)  # the arms' mechanical range
        self.q += np.clip(target - self.q, -lim, lim)
        self.t_s += self.dt
        self.steps += 1
        self._images = {}  # the arms and the table moved
        self._arm_t.append(self.t_s)
        self._arm_q.append(sim_arm_joints(self.q))
        events = self.task.update(self.tools(), {arm: float(self.q[arm_slice(arm)][GRIPPER]) for arm in ARMS})
        info: dict = {"events": events}
        if self.steps % STEPS_PER_RADAR_FRAME == 0:
            f = self.frame_index
            t_mid = float(self.sim.frame_times(f)[1])
            info["truth"] = truth_state(self.person, self.sim, t_mid)
            info["frame_t_s"] = f * self.radar_cfg.frame_period_s
            if self.render_radar:
                info["radar_frame"], _ = self.sim.frame(self.person.episode, self.person.surface, f)
            self.frame_index += 1
        terminated = bool(self.task.retrieved)
        truncated = self.t_s >= self.person.duration_s
        return self._obs(), 0.0, terminated, truncated, info

    def render(self):
        return self.images()["cam_high"].transpose(1, 2, 0)

    # ------------------------------------------------------------------ helpers
    def tools(self) -> dict[str, np.ndarray]:
        origin = self.sim.origin
        return {arm: tool_m(self.scene.arms, origin, arm, self.q[arm_slice(arm)]) for arm in ARMS}

    def images(self, video: bool = False) -> dict[str, np.ndarray]:
        """The cameras, uint8 [3, H, W] (`video`: [H, W, 4] as the video writer takes them), drawn
        once a control step: the policy's request and a recorder or DAgger labeller of the same
        step share them (do not modify)."""
        if video not in self._images:
            self._images[video] = render_cameras(self.task, self.tools(), self.table_xy, self.table_size, video)
        return self._images[video]

    def _obs(self) -> dict:
        return {"state": self.q.astype(np.float32), "task": self.task.as_vector()}

    def _arm_joints(self, t: float) -> np.ndarray:
        """The arms' actual joint angles at time t (for the radar simulator)."""
        ts = np.asarray(self._arm_t)
        i = int(np.clip(np.searchsorted(ts, t), 1, len(ts) - 1))
        t0, t1 = ts[i - 1], ts[i]
        w = float(np.clip((t - t0) / max(t1 - t0, 1e-9), 0, 1))
        return (1 - w) * self._arm_q[i - 1] + w * self._arm_q[i]
