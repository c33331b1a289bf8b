"""One robot's loop state: radar -> DSP -> perception -> HTR -> policy.

The policy server keeps one `RobotSession` per connected robot, the trials one per episode, so
both run the same code. Radar frames feed `radar_adc` (raw ADC cube), `radar_processed` (RD map
+ point cloud) or `human_state` (a state from elsewhere: ground truth, a camera); each state
steps the stage tracker once (it counts frames). `act(obs)` builds the instruction from the
task text in the observation and the latest states, and asks the policy for a chunk.

One clock (DESIGN.md, "Failing safe"): the session judges the freshness of radar data by when
it *arrived*, on its own `clock` (the receiving host's monotonic clock; the trials pass their
simulated clock). A radar timestamp is kept in the human state for logs and never compared with
the session's time, so a radar or a client on another clock cannot hold off the stall pause.
"""

from __future__ import annotations

import dataclasses
import time
from collections import deque
from collections.abc import Callable

import numpy as np

from mmhri.dsp.pointcloud import POINT_COLUMNS
from mmhri.errors import MmhriError
from mmhri.perception.state import HumanState
from mmhri.perception.streaming import Perceiver
from mmhri.policy.protocol import ACTION_HORIZON, Policy, check_actions
from mmhri.policy.wire import Observation, Reply
from mmhri.policy.wrappers import ChunkCut, HoldUnlessActing, InstructionInjection
from mmhri.radar.config import RadarConfig
from mmhri.reasoning.htr import HumanAwareReasoner
from mmhri.reasoning.instruction import RobotInstruction
from mmhri.reasoning.proximity import ProximityCheck, ProximityConfig
from mmhri.reasoning.stage import StageTracker, TrackerConfig


def state_dict(s: HumanState | None) -> dict:
    if s is None:
        return {"valid": False, "reason": "no radar frames"}
    return {
        "timestamp_s": s.timestamp_s,
        "valid": s.valid,
        "reason": s.reason,
        "p_active": s.p_active,
        "p_action": np.asarray(s.p_action, np.float32),
        "action": s.action,
        "root_m": np.asarray(s.root_m, np.float32),
        "joints_m": np.asarray(s.joints_m, np.float32),
        "n_points": s.n_points,
        "root_sigma_m": s.root_sigma_m,
        "quality": s.quality,
    }


class RobotSession:
    def __init__(
        self,
        policy: Policy | None,
        perceiver: Perceiver | None = None,
        radar_cfg: RadarConfig | None = None,
        tracker: TrackerConfig | None = None,
        horizon: int = ACTION_HORIZON,
        clock: Callable[[], float] = time.monotonic,
        proximity: ProximityConfig | None = None,
        hold_unless_acting: bool = True,
        dsp_options: dict | None = None,
    ):
        self.reasoner = HumanAwareReasoner(tracker=StageTracker(tracker or TrackerConfig()))
        self.proximity = ProximityCheck(proximity or ProximityConfig(), self.reasoner.tracker.cfg.safety_distance_m)
        self.perceiver = perceiver
        self._dsp = None
        if radar_cfg is not None:
            from mmhri.dsp.pipeline import FrameProcessor

            self._dsp = FrameProcessor.from_options(radar_cfg, dsp_options)  # the model's (`RuntimeConfig.session`)
        if policy is not None and hold_unless_acting:
            policy = HoldUnlessActing(policy)  # a pause is the session's to enforce, not the policy's
        self.policy = (
            ChunkCut(InstructionInjection(policy, lambda: self.instruction), horizon) if policy is not None else None
        )
        self.state: HumanState | None = None
        self.instruction: RobotInstruction = self.reasoner.step(None, 0.0)
        self.timing_ms: dict[str, float] = {}
        self.clock = clock
        self.started_s = clock()
        self.last_frame = None  # the last DSP result (RD map + point cloud), for views and logs
        self._arrivals: deque[float] = deque(maxlen=11)  # when the last radar frames were perceived (session clock)

    def now_s(self) -> float:
        """Seconds since the session started, on the session's own clock."""
        return self.clock() - self.started_s

    def reset(self) -> None:
        if self.perceiver is not None:
            self.perceiver.reset()
        self.proximity.reset()
        self.reasoner.tracker.reset()
        self._arrivals.clear()
        self.state = None
        if self.policy is not None:
            self.policy.reset()

    @property
    def radar_cfg(self) -> RadarConfig | None:
        return None if self._dsp is None else self._dsp.cfg

    @property
    def dsp(self):
        """The session's `FrameProcessor` (None without a radar configuration)."""
        return self._dsp

    def warm_up(self) -> None:
        """One throw-away frame through DSP and the model, so the first real frame is not slow.
        Call it before a live source starts streaming."""
        if self.perceiver is None or self._dsp is None:
            return
        res = self._dsp(np.zeros(self._dsp.cfg.frame_shape, np.complex64))
        self.perceiver.step(res.rd_db, res.cloud.points, res.cloud.valid)
        self.perceiver.reset()

    # ------------------------------------------------------------------ radar in
    def radar_adc(self, frame: np.ndarray, t_s: float, received: float = 1.0) -> HumanState:
        """One raw ADC frame [loops, tx, rx, samples]; `received`: share of its bytes that arrived."""
        if self._dsp is None:
            raise ValueError("this session has no radar configuration: raw ADC frames cannot be processed")
        t0 = time.perf_counter()
        res = self.last_frame = self._dsp(frame, received)
        self.timing_ms["dsp_ms"] = 1e3 * (time.perf_counter() - t0)
        return self.radar_processed(
            res.rd_db, res.cloud.points, res.cloud.valid, t_s, received, noise_floor_db=res.cloud.noise_floor_db
        )

    def radar_processed(
        self,
        rd_db: np.ndarray | None,
        points: np.ndarray,
        valid: np.ndarray,
        t_s: float,
        received: float = 1.0,
        noise_floor_db: float | None = None,
    ) -> HumanState:
        """One processed frame (RD map, point cloud); `noise_floor_db`: the frame's, where this
        session's DSP made it (the proximity check then counts only returns >= 12 dB above it)."""
        if self.perceiver is None:
            raise ValueError("this session has no perception model")
        shape = self.perceiver.rd_shape
        if rd_db is not None and shape is not None and np.shape(rd_db) != shape:
            raise MmhriError(
                f"radar RD map must be [{shape[0]}, {shape[1]}] (range x Doppler bins of this model), got "
                f"{list(np.shape(rd_db))}"
            )
        if np.shape(points)[-1:] != (len(POINT_COLUMNS),) or np.shape(valid) != np.shape(points)[:1]:
            raise MmhriError(
                f"radar points must be [K, {len(POINT_COLUMNS)}] ({', '.join(POINT_COLUMNS)}) with valid [K], got "
                f"{list(np.shape(points))} and {list(np.shape(valid))}"
            )
        tracker, now = self.reasoner.tracker, self.now_s()
        if tracker.gap_s(now) > tracker.cfg.stale_after_s:
            self.perceiver.reset()  # its windows, memory and held root describe the time before the gap
            self._arrivals.clear()
        self._arrivals.append(now)
        share = self.frame_share()
        if share < tracker.cfg.min_frame_share:  # the model reads 10 frames/s windows: fewer is outside what it learnt
            tracker.hold_pause(
                f"perceiving {100 * share:.0f} % of the radar's frames: the host is falling behind", now + 0.5
            )
        t0 = time.perf_counter()
        state = self.perceiver.step(rd_db, points, valid, t_s, received)
        self.timing_ms["perception_ms"] = 1e3 * (time.perf_counter() - t0)
        reason = self.proximity.update(np.asarray(points), np.asarray(valid, bool), noise_floor_db)
        if reason is not None:  # the non-learned channel: pauses whatever the network says
            self.reasoner.tracker.hold_pause(reason, self.now_s() + self.proximity.cfg.hold_s)
        return self.human_state(state)

    def frame_share(self) -> float:
        """The share of the radar's frames perceived over the last 10 (1.0 until 5 have arrived)."""
        if len(self._arrivals) < 5:
            return 1.0
        span = self._arrivals[-1] - self._arrivals[0]
        period = self.perceiver.frame_period_s if self.perceiver is not None else 0.1
        if self._dsp is not None:
            period = self._dsp.cfg.frame_period_s
        return min(1.0, (len(self._arrivals) - 1) * period / span) if span > 0 else 1.0

    def human_state(self, state: HumanState) -> HumanState:
        """A state arrived now (its own timestamp is not used for freshness)."""
        self.state = state
        self.instruction = self.reasoner.step(state, self.now_s())
        return state

    def radar_stalled(self, reason: str) -> None:
        """The radar source noticed that frames stopped: pause now (see `StageTracker.radar_stalled`)."""
        self.reasoner.tracker.radar_stalled(reason)
        self.instruction = self.reasoner.step(None, self.now_s())

    # ------------------------------------------------------------------ act
    def set_task(self, text: str) -> None:
        """A new task text (the next `act` builds the instruction from it)."""
        self.reasoner.set_task(text)

    def robot_event(self, event: str) -> None:
        self.instruction = self.reasoner.step(None, self.now_s(), robot_event=event)

    def act(self, obs: Observation) -> Reply:
        """The next action chunk for this observation, with the instruction and the human state."""
        if self.policy is None:
            raise ValueError("this session has no policy (perception and reasoning only)")
        prompt, event = obs.get("prompt"), obs.get("robot_event")
        if isinstance(prompt, str) and prompt != self.reasoner.task:
            self.set_task(prompt)
        if isinstance(event, str):
            self.robot_event(event)
        else:
            self.instruction = self.reasoner.step(None, self.now_s())  # notices a stalled radar
        t0 = time.perf_counter()
        out = self.policy.infer({k: v for k, v in obs.items() if k != "prompt"})
        self.timing_ms["policy_ms"] = 1e3 * (time.perf_counter() - t0)
        reply: Reply = {
            "actions": check_actions(out),
            "instruction": dataclasses.asdict(self.instruction),
            "human_state": state_dict(self.state),
        }
        return {**out, **reply}  # pyright: ignore[reportReturnType] (a policy may add its own keys, as openpi's do)
