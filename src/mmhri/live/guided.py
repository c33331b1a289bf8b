"""Guided labelled recording: a protocol of actions, each frame labelled by the step it falls in.

A protocol is a list of steps — an action of `labels.ACTIONS`, a duration, the prompt shown to
the person — from a TOML file::

    [[step]]
    action = "azimuth_wave"
    seconds = 6
    prompt = "Wave sideways, left and right"

Time is the radar's: frame k (counted from the first frame received) is at k · frame period and
takes the label of the step that holds that time, and the prompt on screen is advanced by the
same frames, so what the person was asked and what the frame is labelled never disagree. A frame
index that never arrived (a whole frame lost) is filled with the previous RD map and no points
(counted in `lost_frames`), so windows keep the radar's rate. Each frame is processed with the
DSP the dataset generator uses (`GenerationOptions`), so a recording can join a generated
dataset and fine-tune the shipped model (`mmhri train --init shipped`).
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from mmhri.errors import MmhriError
from mmhri.labels import ACTIONS


@dataclass(frozen=True)
class ProtocolStep:
    action: str
    seconds: float
    prompt: str

    @property
    def label(self) -> int:
        return ACTIONS.index(self.action)


DEFAULT_PROTOCOL = (
    ProtocolStep("static", 4.0, "Stand still, facing the robot"),
    ProtocolStep("azimuth_wave", 6.0, "Wave sideways: your hand left and right"),
    ProtocolStep("static", 4.0, "Stand still"),
    ProtocolStep("radial_wave", 6.0, "Wave toward and away: your hand to the robot and back"),
    ProtocolStep("static", 4.0, "Stand still"),
    ProtocolStep("body_move", 6.0, "Move: step, turn, walk a little"),
    ProtocolStep("static", 4.0, "Stand still"),
)


def load_protocol(path: Path) -> tuple[ProtocolStep, ...]:
    """A protocol TOML ([[step]] tables with action, seconds, prompt) -> its steps; one clear error
    (`MmhriError`) for a missing file, bad TOML, an unknown action or a non-positive duration."""
    try:
        doc = tomllib.loads(Path(path).read_text())
    except FileNotFoundError:
        raise MmhriError(f"--protocol {path}: no such file") from None
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as e:
        raise MmhriError(f"--protocol {path}: not valid TOML ({e})") from None
    raw = doc.get("step")
    if not isinstance(raw, list) or not raw:
        raise MmhriError(f"--protocol {path}: no [[step]] tables")
    steps = []
    for i, s in enumerate(raw, 1):
        action, seconds = s.get("action"), s.get("seconds")
        if action not in ACTIONS:
            raise MmhriError(f"--protocol {path}: step {i}: action must be one of {', '.join(ACTIONS)}, got {action!r}")
        if isinstance(seconds, bool) or not isinstance(seconds, int | float) or not 0 < seconds < 3600:
            raise MmhriError(f"--protocol {path}: step {i}: seconds must be a number in (0, 3600), got {seconds!r}")
        steps.append(ProtocolStep(action, float(seconds), str(s.get("prompt", action.replace("_", " ")))))
    return tuple(steps)


class GuidedRecording:
    """Frames in (`add`), a labelled episode out (`arrays`); `current` says what to show now."""

    def __init__(self, steps: tuple[ProtocolStep, ...], frame_period_s: float, processor):
        self.steps, self.period_s, self.proc = steps, frame_period_s, processor
        ends = np.cumsum([s.seconds for s in steps])
        self.n_frames = int(math.ceil(ends[-1] / frame_period_s - 1e-9))
        t = np.arange(self.n_frames) * frame_period_s
        self.step_of_frame = np.searchsorted(ends, t + 1e-9, side="right")  # frame k -> its step
        self.labels = np.array([steps[i].label for i in self.step_of_frame], np.int8)
        self._first: int | None = None
        self._rd: list[np.ndarray] = []
        self._points: list[np.ndarray] = []
        self._valid: list[np.ndarray] = []
        self.lost_frames = 0
        self.incomplete_frames = 0

    @property
    def done(self) -> bool:
        return len(self._rd) >= self.n_frames

    @property
    def recorded(self) -> int:
        return len(self._rd)

    def current(self) -> tuple[ProtocolStep, float, ProtocolStep | None]:
        """(the step the next frame falls in, its seconds left, the step after it)."""
        k = min(self.recorded, self.n_frames - 1)
        i = int(self.step_of_frame[k])
        left = float(sum(s.seconds for s in self.steps[: i + 1]) - k * self.period_s)
        return self.steps[i], left, self.steps[i + 1] if i + 1 < len(self.steps) else None

    def add(self, index: int, frame: np.ndarray, received: float = 1.0) -> None:
        """One radar frame (complex ADC cube, as `words_to_frame` gives it) with its board index."""
        if self.done:
            return
        if self._first is None:
            self._first = index
        k = index - self._first
        if k < self.recorded:  # a repeated or late index
            return
        while self.recorded < min(k, self.n_frames):  # frames that never arrived (there is a previous one: k > 0)
            self._rd.append(self._rd[-1])
            self._points.append(np.zeros_like(self._points[-1]))
            self._valid.append(np.zeros_like(self._valid[-1]))
            self.lost_frames += 1
        if self.done:
            return
        res = self.proc(frame, received)
        self.incomplete_frames += received < 1.0
        self._rd.append(res.rd_db)
        self._points.append(res.cloud.points)
        self._valid.append(res.cloud.valid)

    def arrays(self) -> dict[str, np.ndarray]:
        """The episode's arrays (`data.format`): rd, points, points_valid and the per-frame action."""
        if not self._rd:
            raise MmhriError("no radar frame was recorded")
        n = self.recorded
        return {
            "rd": np.stack(self._rd).astype(np.float32),
            "points": np.stack(self._points).astype(np.float32),
            "points_valid": np.stack(self._valid),
            "action": self.labels[:n],
        }
