"""One clock: a robot session judges radar freshness by arrival on its own clock, never by the
radar's (or a client's) timestamps; a stall pauses within the tracker's staleness bound."""

import numpy as np
import pytest

from mmhri.errors import MmhriError
from mmhri.perception.drp import DRPConfig, DRPModel
from mmhri.perception.state import HumanState
from mmhri.perception.streaming import Perceiver
from mmhri.runtime.session import RobotSession

OBS = {"state": np.zeros(14, np.float32)}  # what a robot sends at least: its joint state


class StillPolicy:
    def infer(self, obs: dict) -> dict:
        return {"actions": np.zeros((20, 14), np.float32)}

    def reset(self) -> None:
        pass


def greeting(t_s: float, action: int) -> HumanState:
    p_action = np.array([0.9, 0.05, 0.05]) if action else np.full(3, 1 / 3)
    return HumanState(t_s, 0.95 if action else 0.05, p_action, np.array([0.5, 2.0, -0.2]), np.zeros((8, 3)), True, 40)


def delivering_session(now: list[float]) -> RobotSession:
    """A session on the clock `now[0]` that has seen 1.2 s of frames: idle, then a confirmed azimuth wave."""
    session = RobotSession(StillPolicy(), clock=lambda: now[0])
    session.set_task("Bring me water")
    for k in range(12):
        session.human_state(greeting(0.1 * k, action=int(k >= 3)))
        now[0] += 0.1
    assert session.act(OBS)["instruction"]["stage"] == "deliver"
    return session


def radar_session(now: list[float]) -> tuple[RobotSession, np.ndarray]:
    """A session with a tiny untrained model on the clock `now[0]`, and 8 points of a person 2 m away."""
    cfg = DRPConfig(range_bins=8, doppler_bins=4, max_points=16, unet_width=4, feature_dim=8, point_dim=8, knn=4)
    session = RobotSession(StillPolicy(), Perceiver(DRPModel(cfg)), clock=lambda: now[0])
    pts = np.zeros((8, 5), np.float32)
    pts[:, :3] = [0.3, 2.0, 0.0]
    return session, pts


@pytest.mark.parametrize(
    "radar_t0", [0.0, 1.7e9, 60.0, -5.0]
)  # the radar's clock: session-aligned, epoch, 60 s ahead, behind
def test_a_dead_radar_on_another_clock_pauses_within_the_staleness_bound(radar_t0):
    now = [1000.0]  # the host's monotonic clock, far from every radar clock above
    session = RobotSession(StillPolicy(), clock=lambda: now[0])
    session.set_task("Bring me water")
    for k in range(12):  # 1.2 s of frames: idle, then a confirmed azimuth wave
        session.human_state(greeting(radar_t0 + 0.1 * k, action=int(k >= 3)))
        now[0] += 0.1
    assert session.act(OBS)["instruction"]["stage"] == "deliver"
    # the radar dies: nothing arrives; the robot keeps asking for chunks every 50 ms
    stages = []
    for _ in range(10):
        now[0] += 0.05
        stages.append((round(now[0] - 1001.1, 2), session.act(OBS)["instruction"]))
    acting = [t for t, ins in stages if ins["may_act"]]
    assert acting and max(acting) <= 0.35 + 1e-9  # acts at most 0.35 s after the last frame ...
    assert all(
        ins["stage"] == "pause" and "no radar frames" in ins["text"] for t, ins in stages if t > 0.35
    )  # ... then pauses


def test_processed_frames_keep_the_radar_timestamp_only_for_logs():
    now = [50.0]
    session, pts = radar_session(now)
    s = session.radar_processed(np.zeros((8, 8), np.float32), pts, np.ones(8, bool), t_s=1.7e9, received=0.97)
    assert s.timestamp_s == 1.7e9 and s.quality == pytest.approx(0.97) and s.valid
    assert session.reasoner.tracker._last_t == pytest.approx(0.0)  # arrival on the session's clock
    now[0] += 0.5
    assert session.act(OBS)["instruction"]["stage"] == "pause"


def test_after_a_radar_gap_the_pause_holds_while_perception_warms_up():
    now = [10.0]
    session = delivering_session(now)
    now[0] += 1.0  # the radar is silent for a second, then comes back with good states
    warm = session.reasoner.tracker.cfg.warm_up_after_gap_s
    stages = []
    for k in range(40):
        session.human_state(greeting(5.0 + 0.1 * k, action=0))
        stages.append((0.1 * k, session.act(OBS)["instruction"]))
        now[0] += 0.1
    held = [ins for t, ins in stages if t < warm - 1e-6]
    assert held and all(ins["stage"] == "pause" and "warming up" in ins["text"] for ins in held)
    assert all(ins["stage"] == "deliver" for t, ins in stages if t > warm + 0.05)  # then the task goes on


def test_a_radar_gap_resets_the_perceiver_windows_and_memory():
    now = [50.0]
    session, pts = radar_session(now)
    rd = np.zeros((8, 8), np.float32)
    first = session.radar_processed(rd, pts, np.ones(8, bool), t_s=0.0)
    for _ in range(5):
        now[0] += 0.1
        later = session.radar_processed(rd, pts * 1.5, np.ones(8, bool), t_s=0.0)
    now[0] += 0.1
    cont = session.radar_processed(rd, pts, np.ones(8, bool), t_s=0.0)  # no gap: memory carries on
    now[0] += 1.0
    after_gap = session.radar_processed(rd, pts, np.ones(8, bool), t_s=0.0)  # same frame after a gap: as at the start
    np.testing.assert_allclose(after_gap.root_m, first.root_m, atol=1e-6)
    assert not np.allclose(cont.p_action, first.p_action, atol=1e-7) or not np.allclose(later.root_m, first.root_m)


def test_a_stall_reported_by_the_source_pauses_at_once_and_still_counts_as_a_gap():
    now = [10.0]
    session = delivering_session(now)
    now[0] += 0.05
    session.radar_stalled("radar stalled: no frame for 150 ms")  # before the 0.35 s staleness bound
    assert session.instruction.stage == "pause" and "radar stalled" in session.instruction.text
    now[0] += 0.6
    for k in range(2):  # back after 0.75 s: two valid frames, and the warm-up hold applies
        session.human_state(greeting(9.0 + 0.1 * k, action=0))
        now[0] += 0.1
    assert session.instruction.stage == "pause" and "warming up" in session.instruction.text


@pytest.mark.parametrize("every", [1, 3])
def test_perceiving_too_few_of_the_radars_frames_pauses(every):
    """An overloaded host that perceives one frame in three feeds the model windows it never saw
    (2 s of RD maps become 6 s): the session pauses instead of acting on them."""
    now = [0.0]
    session, pts = radar_session(now)
    for _ in range(12):
        session.radar_processed(np.zeros((8, 8), np.float32), pts, np.ones(8, bool), t_s=0.0)
        now[0] += 0.1 * every
    assert session.frame_share() == pytest.approx(1.0 / every)
    tracker = session.reasoner.tracker
    held = tracker._hold_until > session.now_s() and "falling behind" in tracker._hold_reason
    assert held == (every == 3) and (tracker.paused or every == 1)


class ReachingPolicy:
    """A policy that always moves joint 0 (a policy that does not obey a pause)."""

    def infer(self, obs: dict) -> dict:
        actions = np.repeat(np.asarray(obs["state"], np.float32)[None], 20, 0)
        actions[:, 0] += np.linspace(0.01, 0.2, 20)
        return {"actions": actions}

    def reset(self) -> None:
        pass


@pytest.mark.parametrize("hold", [True, False])
def test_the_session_holds_the_arms_whenever_the_instruction_does_not_let_the_robot_act(hold):
    now = [0.0]
    session = RobotSession(ReachingPolicy(), clock=lambda: now[0], hold_unless_acting=hold)
    session.set_task("Bring me water")
    obs = {"state": np.linspace(-1, 1, 14).astype(np.float32)}
    idle = session.act(obs)  # no radar yet: pause
    assert not idle["instruction"]["may_act"]
    if hold:
        np.testing.assert_array_equal(idle["actions"], np.repeat(obs["state"][None], 20, 0))
        assert idle["held"] is True
    else:
        assert np.abs(idle["actions"] - obs["state"]).max() > 0.1 and "held" not in idle
    for k in range(12):  # a confirmed greeting: deliver, the policy's chunk goes through
        session.human_state(greeting(0.1 * k, action=int(k >= 3)))
        now[0] += 0.1
    acting = session.act(obs)
    assert acting["instruction"]["may_act"] and np.abs(acting["actions"] - obs["state"]).max() > 0.1
    if hold:
        with pytest.raises(MmhriError, match="joint state"):
            RobotSession(StillPolicy(), clock=lambda: now[0]).act({})  # no state: nothing to hold
