"""Where a server session's radar frames come from (the frames themselves:
`mmhri.radar.dca1000.capture_frames`, `mmhri.sim.capture.scripted_frames`).

- "obs": inside each observation, as obs["radar"] = {"adc": int16 words of one frame in the
  DCA1000 layout} or {"rd_db", "points", "valid"} (already processed), with optional "t_s";
- a capture file (`.bin` + its `.cfg`), replayed at the frame rate from the session's start;
- "sim": the simulator (a scripted person behind the curtain), rendered at the frame rate;
- "udp" (the live DCA1000): `mmhri.live.sources.UdpSource` through `mmhri.live.feed.LiveFeed`.

An attached source is a clock-driven stream: each request takes the frames due since the
session began (none due: the tracker notices the stall after 3 frame periods and pauses).
"""

from __future__ import annotations

import time
from collections.abc import Iterator
from pathlib import Path
from typing import Protocol

import numpy as np

from mmhri.errors import MmhriError
from mmhri.radar.pacing import newest


class FrameSchedule(Protocol):
    """What a session pulls its attached radar frames from: a replayed file or a live feed."""

    def due(self, now: float | None = None) -> list[tuple[np.ndarray, float, bool]]:
        """The frames due since the last call: (ADC frame, radar time s, frame complete)."""
        ...


class FrameClock:
    """Frames of an iterator released at the frame rate from the first `due()` call."""

    def __init__(self, frames: Iterator[tuple[np.ndarray, float]], period_s: float):
        self.frames, self.period_s = frames, period_s
        self.t0: float | None = None
        self.released = 0
        self.exhausted = False

    def due(self, now: float | None = None) -> list[tuple[np.ndarray, float, bool]]:
        now = time.monotonic() if now is None else now
        if self.t0 is None:
            self.t0 = now
        n_due = int((now - self.t0) / self.period_s) + 1
        out = []
        while self.released < n_due and not self.exhausted:
            try:
                frame, received = next(self.frames)
            except StopIteration:
                self.exhausted = True
                break
            out.append((frame, self.released * self.period_s, received))
            self.released += 1
        return newest(out)  # a session that fell behind catches up on the newest frames only


def parse_radar_spec(spec: str) -> tuple[str, Path | None]:
    """'obs' | 'sim' | 'udp' | a capture .bin path -> (kind, path)."""
    if spec in ("obs", "sim", "udp", "none"):
        return spec, None
    p = Path(spec)
    if not p.is_file():
        raise MmhriError(f"--radar: {spec!r} is neither obs, sim, udp, none nor an existing capture file")
    return "file", p
