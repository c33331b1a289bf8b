"""The live loop: frames from a source -> DSP -> perception -> HTR, at the radar's frame rate.

Per frame it measures the latency of each stage from the frame's last packet: reassembly (until
the receiver hands the frame over), DSP, perception, HTR, and the total. A source that stops
is noticed after 1.5 frame periods (reported, and an invalid state puts HTR into pause: the
robot never acts blind). Newest first: a loop that fell behind (a loaded CPU) takes the newest
frame waiting and drops the older ones (recorded, counted as `stale_dropped`, never perceived),
so it is never more than one frame behind the radar. `stop()` (Ctrl-C, SIGTERM) ends the loop;
the frames still in flight are processed and recorded before the recording is closed.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from mmhri.dsp.pointcloud import POINT_STACK_FRAMES
from mmhri.dsp.rdt import RDT_FRAMES
from mmhri.perception.state import HumanState
from mmhri.radar.config import RadarConfig
from mmhri.radar.dca1000 import words_to_frame
from mmhri.radar.udp_capture import ReceivedFrame
from mmhri.reasoning.instruction import RobotInstruction
from mmhri.runtime.session import RobotSession

STALL_PERIODS = 1.5


@dataclass
class FrameReport:
    index: int
    complete: bool
    state: HumanState
    instruction: RobotInstruction
    latency_ms: dict[str, float]


@dataclass
class LiveSummary:
    frames: int = 0
    incomplete: int = 0
    stalls: int = 0
    stale_dropped: int = 0  # frames older than a newer waiting one: recorded, not perceived
    latency_ms: list = field(default_factory=list)  # last packet -> HumanState, per frame
    stage_ms: dict = field(default_factory=lambda: {"reassembly": [], "dsp": [], "perception": [], "htr": []})
    stall_report_ms: list = field(
        default_factory=list
    )  # how long after the missed frame's due time a stall was reported
    indices: list = field(default_factory=list)

    def percentiles(self) -> dict:
        out = {}
        for name, v in [("total", self.latency_ms), *self.stage_ms.items()]:
            if v:
                out[name] = {
                    "p50": float(np.percentile(v, 50)),
                    "p99": float(np.percentile(v, 99)),
                    "max": float(np.max(v)),
                }
        return out


class LivePipeline:
    def __init__(
        self,
        cfg: RadarConfig,
        source,
        session: RobotSession,
        task: str | None = "Bring me water",
        recorder=None,
        view=None,
        on_frame: Callable[[FrameReport], None] | None = None,
        on_stall: Callable[[float], None] | None = None,
    ):
        self.cfg, self.source, self.session = cfg, source, session
        self.recorder, self.view = recorder, view
        self.on_frame, self.on_stall = on_frame, on_stall
        self.summary = LiveSummary()
        self._stop = threading.Event()
        self._rd: list[np.ndarray] = []
        self._points: list[tuple[np.ndarray, np.ndarray]] = []
        if task:
            session.reasoner.set_task(task)

    def stop(self) -> None:
        self._stop.set()

    def run(self, max_frames: int | None = None, max_seconds: float | None = None) -> LiveSummary:
        period = self.cfg.frame_period_s
        t_start = time.monotonic()
        last_seen: float | None = None  # when the newest data arrived (a frame's last packet, or any packet)
        stalled = False
        try:
            while not self._stop.is_set():
                if max_frames is not None and self.summary.frames >= max_frames:
                    break
                if max_seconds is not None and time.monotonic() - t_start >= max_seconds:
                    break
                fresh = getattr(self.source, "last_packet_s", None)
                if fresh is not None and (last_seen is None or fresh > last_seen):
                    last_seen = fresh
                if last_seen is None or stalled:
                    deadline = time.monotonic() + (period if stalled else 0.5)
                else:
                    deadline = last_seen + STALL_PERIODS * period
                f = self.source.get(timeout_s=max(0.0, deadline - time.monotonic()))
                if f is None:
                    fresh = getattr(self.source, "last_packet_s", None)
                    if last_seen is not None and not stalled and (fresh is None or fresh <= last_seen):
                        stalled = True
                        self.summary.stalls += 1
                        silent_s = time.monotonic() - last_seen
                        self.summary.stall_report_ms.append(1e3 * (silent_s - period))
                        self.session.radar_stalled(f"radar stalled: no frame for {1e3 * silent_s:.0f} ms")
                        if self.on_stall:
                            self.on_stall(silent_s)
                    continue
                stalled = False
                while (newer := self.source.get(timeout_s=0)) is not None:  # newest first
                    self._drop_stale(f)
                    f = newer
                last_seen = max(last_seen or 0.0, f.t_last_packet_s)
                self._process(f)
        finally:
            for f in self.source.close():  # the stream has ended: the last frames are all perceived
                self._process(f)
            if self.recorder is not None:
                self.recorder.close(self.source.stats)
            if self.view is not None:
                self.view.close()
        return self.summary

    def _drop_stale(self, f: ReceivedFrame) -> None:
        if self.recorder is not None:
            self.recorder.frame(f)
        self.summary.stale_dropped += 1

    def _process(self, f: ReceivedFrame) -> None:
        if self.recorder is not None:
            self.recorder.frame(f)
        t0 = time.monotonic()
        frame = words_to_frame(f.words, self.cfg)
        t_s = f.index * self.cfg.frame_period_s
        s = self.session
        state = s.radar_adc(frame, t_s, f.received)
        t1 = time.monotonic()
        lat = {
            "reassembly": 1e3 * (f.t_emit_s - f.t_last_packet_s),
            "dsp": s.timing_ms.get("dsp_ms", 0.0),
            "perception": s.timing_ms.get("perception_ms", 0.0),
        }
        lat["htr"] = max(0.0, 1e3 * (t1 - t0) - lat["dsp"] - lat["perception"])
        lat["total"] = 1e3 * (t1 - f.t_last_packet_s)
        sm = self.summary
        sm.frames += 1
        sm.incomplete += not f.complete
        sm.indices.append(f.index)
        sm.latency_ms.append(lat["total"])
        for k in sm.stage_ms:
            sm.stage_ms[k].append(lat[k])
        report = FrameReport(f.index, f.complete, state, s.instruction, lat)
        if self.view is not None and s.last_frame is not None:
            res = s.last_frame
            self._rd = (self._rd + [res.rd_db])[-RDT_FRAMES:]
            self._points = (self._points + [(res.cloud.points, res.cloud.valid)])[-POINT_STACK_FRAMES:]
            self.view.frame(
                f.index,
                np.stack(self._rd),
                np.concatenate([p for p, _ in self._points]),
                np.concatenate([v for _, v in self._points]),
                state,
                s.instruction,
                lat["total"],
            )
        if self.on_frame:
            self.on_frame(report)
