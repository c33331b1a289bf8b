"""One live DCA1000 stream shared by every robot the policy server serves (`--radar udp`).

A background thread receives frames; each server session reads the frames that arrived since
its last request through its own cursor (the same interface as `FrameClock.due`).
"""

from __future__ import annotations

import threading
from collections import deque
from collections.abc import Callable

import numpy as np

from mmhri.live.sources import FrameSource
from mmhri.radar.config import RadarConfig
from mmhri.radar.dca1000 import words_to_frame
from mmhri.radar.pacing import newest


class LiveFeed:
    def __init__(self, cfg: RadarConfig, source: FrameSource, keep: int = 8):
        self.cfg, self.source = cfg, source
        self._frames: deque = deque(maxlen=keep)
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._th = threading.Thread(target=self._run, name="live-feed", daemon=True)
        self._th.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            f = self.source.get(0.2)
            if f is not None:
                with self._lock:
                    self._frames.append(
                        (f.index, words_to_frame(f.words, self.cfg), f.index * self.cfg.frame_period_s, f.received)
                    )

    def since(self, cursor: int) -> list[tuple[int, np.ndarray, float, bool]]:
        with self._lock:
            return [x for x in self._frames if x[0] > cursor]

    def close(self) -> None:
        self._stop.set()
        self._th.join(2)
        self.source.close()


class FeedCursor:
    def __init__(self, feed: LiveFeed):
        self.feed, self.cursor = feed, -1

    def due(self, now: float | None = None) -> list[tuple[np.ndarray, float, bool]]:
        new = newest(self.feed.since(self.cursor))
        if new:
            self.cursor = new[-1][0]
        return [(frame, t_s, received) for _, frame, t_s, received in new]


def live_clock_factory(feed: LiveFeed) -> Callable[[], FeedCursor]:
    """Each robot session its own cursor into the one live feed."""
    return lambda: FeedCursor(feed)
