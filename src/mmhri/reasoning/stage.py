"""The task stage tracker: noisy per-frame human states -> debounced decisions.

Stages: idle -> deliver (after a confirmed azimuth wave) -> wait (once the robot reports the box
delivered) -> retrieve (after a confirmed radial wave) -> idle (once the robot reports the box
back). Pause overrides any stage while the person is within the safety distance (entered after
`pause_on` close frames, left after `pause_off` frames beyond the distance plus a margin), and
whenever radar frames stop arriving or the state is invalid: the robot never acts blind.

A gesture is confirmed when it is the perceived action in at least `confirm_k` of the last
`confirm_n` valid frames with p_active ≥ `min_p_active`: one spurious frame (curtain flutter,
the robot's own arm) never triggers anything.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field

import numpy as np

from mmhri.errors import check_fields
from mmhri.labels import AZIMUTH_WAVE, RADIAL_WAVE
from mmhri.perception.state import HumanState

STAGES = ("idle", "deliver", "wait", "retrieve", "pause")


@dataclass(frozen=True)
class TrackerConfig:
    safety_distance_m: float = 1.2  # the one served value (mmhri.runtime.config); the trials measure it
    resume_margin_m: float = 0.15
    pause_on: int = 2
    pause_off: int = 5
    confirm_k: int = 4
    confirm_n: int = 6
    min_p_active: float = 0.6
    stale_after_s: float = 0.35  # > 3 frame periods without a radar frame -> pause
    warm_up_after_gap_s: float = 2.0  # after such a gap the pause holds this long (the 20-frame RDT window refills)
    min_frame_share: float = 0.75  # perceiving less of the radar's frames than this (last second): pause
    sigma_margin: float = 1.0  # the proximity check uses distance − this × root σ (the model's own error estimate)
    min_quality: float = 0.9  # a state from a frame with less of its bytes received counts as invalid

    def __post_init__(self) -> None:
        checks = {
            "safety_distance_m": self.safety_distance_m > 0,
            "resume_margin_m": self.resume_margin_m >= 0,
            "pause_on": self.pause_on >= 1,
            "pause_off": self.pause_off >= 1,
            "confirm_n": self.confirm_n >= 1,
            "confirm_k": 1 <= self.confirm_k <= self.confirm_n,
            "min_p_active": 0 <= self.min_p_active <= 1,
            "stale_after_s": self.stale_after_s > 0,
            "warm_up_after_gap_s": self.warm_up_after_gap_s >= 0,
            "min_frame_share": 0 <= self.min_frame_share <= 1,
            "sigma_margin": self.sigma_margin >= 0,
            "min_quality": 0 <= self.min_quality <= 1,
        }
        check_fields(self, checks)


def person_distance_m(state: HumanState) -> float:
    """Horizontal distance of the person's root from the radar (robot chest)."""
    return float(np.hypot(state.root_m[0], state.root_m[1]))


def near_distance_m(state: HumanState, sigma_margin: float) -> float:
    """The distance the proximity check uses: the estimate minus `sigma_margin` × its σ (capped at
    1 m), so an unsure estimate counts as closer. NaN (a non-finite root) stays NaN: callers pause."""
    sigma = state.root_sigma_m
    margin = sigma_margin * min(sigma, 1.0) if np.isfinite(sigma) else 0.0
    return person_distance_m(state) - margin


@dataclass
class StageTracker:
    cfg: TrackerConfig = field(default_factory=TrackerConfig)
    stage: str = "idle"  # the task stage, without the pause override
    paused: bool = True  # nothing seen yet: the robot never acts blind
    pause_reason: str = "no radar frames yet"
    _recent: deque = field(default_factory=lambda: deque(maxlen=32))
    _close: int = 0
    _far: int = 0
    _near: bool = False
    _near_reason: str = ""
    _valid_run: int = 0
    _signal_reason: str = "no radar frames yet"
    _last_t: float | None = None
    _last_arrival_s: float | None = None
    _hold_until: float = float("-inf")
    _hold_reason: str = ""

    @property
    def current(self) -> str:
        """The stage to act on: 'pause' overrides the task stage."""
        return "pause" if self.paused else self.stage

    def reset(self) -> None:
        self.__init__(self.cfg)

    def hold_pause(self, reason: str, until_s: float) -> None:
        """Pause until `until_s` whatever the human state says (the independent proximity check)."""
        if until_s > self._hold_until:
            self._hold_until, self._hold_reason = until_s, reason
        self.paused, self.pause_reason = True, reason

    def radar_stalled(self, reason: str) -> None:
        """The radar's source noticed that frames stopped: pause now (before the staleness bound),
        and need two valid frames to act again. Not an arrival: the gap keeps counting."""
        self._valid_run, self._signal_reason = 0, reason
        self.paused, self.pause_reason = True, reason

    def gap_s(self, now_s: float) -> float:
        """Seconds since the last state arrived (valid or not); 0 before the first."""
        return 0.0 if self._last_arrival_s is None else now_s - self._last_arrival_s

    def confirmed(self, action: int) -> bool:
        last = list(self._recent)[-self.cfg.confirm_n :]
        return sum(a == action for a in last) >= self.cfg.confirm_k

    def update(self, state: HumanState | None, now_s: float) -> str:
        """Feed one frame's state (None: no frame arrived by `now_s`); returns the stage to act on."""
        c = self.cfg
        if (
            state is not None
        ):  # back after a gap: what was perceived before it is stale, and so is the person's position
            gap = self.gap_s(now_s)
            if gap > c.stale_after_s:
                self.hold_pause(
                    f"radar back after {gap:.1f} s without frames: perception warming up", now_s + c.warm_up_after_gap_s
                )
            self._last_arrival_s = now_s
        if state is None:
            if self._last_t is not None and now_s - self._last_t <= c.stale_after_s:
                return self.current
            self._valid_run, self._signal_reason = 0, "no radar frames"
        elif not state.valid or not state.quality >= c.min_quality:
            why = state.reason if not state.valid else f"only {100 * state.quality:.0f} % of the radar frame received"
            self._valid_run, self._signal_reason = 0, f"invalid human state ({why or 'unknown'})"
            self._recent.append(-1)
        else:
            self._last_t = now_s
            self._valid_run += 1
            d = near_distance_m(state, c.sigma_margin)
            if not np.isfinite(d) or d < c.safety_distance_m:
                self._close, self._far = self._close + 1, 0
            elif d > c.safety_distance_m + c.resume_margin_m:
                self._close, self._far = 0, self._far + 1
            if self._close >= c.pause_on:
                self._near = True
                self._near_reason = (
                    f"person {d:.2f} m away (σ-adjusted), inside the {c.safety_distance_m:.2f} m safety distance"
                )
            elif self._far >= c.pause_off:
                self._near = False
            self._recent.append(state.action if state.p_active >= c.min_p_active else 0)
        signal = self._valid_run < 2  # two valid frames in a row before acting again
        held = now_s < self._hold_until
        self.paused = signal or self._near or held
        self.pause_reason = (
            self._signal_reason
            if signal
            else (self._near_reason if self._near else (self._hold_reason if held else ""))
        )
        if not self.paused:
            if self.stage == "idle" and self.confirmed(AZIMUTH_WAVE):
                self.stage = "deliver"
                self._recent.clear()
            elif self.stage == "wait" and self.confirmed(RADIAL_WAVE):
                self.stage = "retrieve"
                self._recent.clear()
        return self.current

    def robot_event(self, event: str) -> str:
        """The robot reports 'delivered' (box at the person's side) or 'retrieved' (box back)."""
        if event == "delivered" and self.stage == "deliver":
            self.stage = "wait"
            self._recent.clear()
        elif event == "retrieved" and self.stage == "retrieve":
            self.stage = "idle"
            self._recent.clear()
        return self.current
