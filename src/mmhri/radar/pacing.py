"""Frame timing shared by every source that hands frames over at the radar's rate: the DCA1000
emulator, the live loop's file and simulator sources, and the server's replayed captures.

- `FramePacer`: sleeps until each frame is due (frame k at start + k · period). A source that
  fell behind does not sleep: it sends at once and keeps the original schedule, so its frames
  never drift later than the radar's clock.
- `CATCH_UP_FRAMES` / `newest`: a reader that fell behind takes only the newest few frames due,
  never a backlog (a model fed old frames acts on where the person was).
"""

from __future__ import annotations

import time
from typing import TypeVar

CATCH_UP_FRAMES = 3

T = TypeVar("T")


def newest(frames: list[T]) -> list[T]:
    """The frames a reader that fell behind still takes: the last `CATCH_UP_FRAMES`."""
    return frames[-CATCH_UP_FRAMES:]


class FramePacer:
    def __init__(self, period_s: float):
        self.period_s = period_s
        self._t_next: float | None = None

    def wait(self) -> float:
        """Sleep until the next frame is due (the first is due now); returns monotonic seconds then."""
        now = time.monotonic()
        if self._t_next is None:
            self._t_next = now
        elif self._t_next > now:
            time.sleep(self._t_next - now)
        self._t_next += self.period_s
        return time.monotonic()
