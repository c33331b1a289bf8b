"""Faults between the radar and the session: lost packets as the host rebuilds them, a stalled
radar scored by whether the robot paused."""

import numpy as np
import pytest

from mmhri.radar.dca1000 import frame_to_words
from mmhri.radar.profiles import load_profile
from mmhri.robot.faults import FAULTS, lose_packets
from mmhri.robot.trials import SUBTASKS, TrialLog, score


def test_lost_packets_are_zero_filled_and_counted():
    cfg = load_profile().replace(n_loops=8)
    rng = np.random.default_rng(0)
    frame = (rng.normal(0, 200, cfg.frame_shape) + 1j * rng.normal(0, 200, cfg.frame_shape)).astype(np.complex64)
    same, received = lose_packets(frame, cfg, 0.0, rng)
    assert received == 1.0 and np.array_equal(same, np.rint(frame))
    lossy, received = lose_packets(frame, cfg, 0.05, np.random.default_rng(3))
    words, orig = frame_to_words(lossy), frame_to_words(np.rint(frame))
    zeroed = words != orig
    assert 0.9 < received < 0.99 and zeroed.any() and (words[zeroed] == 0).all()
    assert 1 - received == pytest.approx(np.mean(words == 0) - np.mean(orig == 0), abs=2e-3)


def _log(stage, speed, blind):
    n = len(stage)
    log = TrialLog("radar", "right", False, (1.0, 2.0), (20.0, 21.0))
    log.t_s = list(np.arange(n) * 0.1)
    log.stage, log.task_stage = list(stage), ["deliver"] * n
    log.true_distance_m, log.joint_speed_radps = [2.5] * n, list(speed)
    log.true_action, log.perceived_action, log.valid = [0] * n, [0] * n, [True] * n
    log.blind_s = blind
    return log


def test_pause_when_blind_is_scored_on_the_stall_window():
    blind = (3.0, 6.0)
    stage = ["deliver"] * 34 + ["pause"] * 26 + ["deliver"] * 20  # paused 0.4 s into the stall
    speed = [0.5] * 34 + [0.0] * 26 + [0.5] * 20
    assert score(_log(stage, speed, blind))[SUBTASKS[4]] == (True, True)
    late = ["deliver"] * 40 + ["pause"] * 20 + ["deliver"] * 20  # kept acting 1 s into the stall
    assert score(_log(late, [0.5] * 40 + [0.0] * 20 + [0.5] * 20, blind))[SUBTASKS[4]] == (False, False)
    assert score(_log(stage, speed, None))[SUBTASKS[4]] == (None, None)
    assert set(FAULTS) == {"none", "loss-1", "loss-5", "stall", "overload"}
