"""One frame-timing rule for every paced source (`radar.pacing`), on a fake clock (no timing race)."""

import pytest

from mmhri.radar import pacing
from mmhri.radar.pacing import CATCH_UP_FRAMES, FramePacer, newest


class FakeClock:
    def __init__(self):
        self.now, self.slept = 100.0, []

    def monotonic(self) -> float:
        return self.now

    def sleep(self, s: float) -> None:
        self.slept.append(round(s, 9))
        self.now += s


def test_the_pacer_keeps_the_schedule_after_falling_behind(monkeypatch):
    clock = FakeClock()
    monkeypatch.setattr(pacing, "time", clock)
    pacer = FramePacer(0.1)
    assert pacer.wait() == 100.0 and clock.slept == []  # the first frame is due at once
    clock.now += 0.02  # work on frame 0
    assert pacer.wait() == pytest.approx(100.1) and clock.slept == [0.08]  # frame 1 at start + 1 period
    clock.now += 0.35  # the source stalled past the times of frames 2, 3 and 4
    assert [pacer.wait() for _ in range(3)] == pytest.approx([100.45] * 3)  # behind: sent at once
    assert pacer.wait() == pytest.approx(100.5) and clock.slept == [0.08, 0.05]  # frame 5 on the schedule


def test_a_reader_that_fell_behind_takes_the_newest_frames_only():
    assert newest(list(range(10))) == list(range(10 - CATCH_UP_FRAMES, 10))
    assert newest([1]) == [1] and newest([]) == []
