"""The non-learned proximity check: which returns trip it, and that it pauses whatever the network says."""

import numpy as np
import pytest

from mmhri.perception.state import HumanState
from mmhri.reasoning.proximity import ProximityCheck, ProximityConfig, near_returns


def cloud(*groups):
    """groups of (n, x, y, z, v) -> points [K, 5], valid [K]."""
    pts, valid = np.zeros((64, 5), np.float32), np.zeros(64, bool)
    k = 0
    for n, x, y, z, v in groups:
        pts[k : k + n] = [x, y, z, v, 30.0]
        valid[k : k + n] = True
        k += n
    return pts, valid


@pytest.mark.parametrize(
    "group,expected",
    [
        ((5, 0.3, 0.95, 0.0, -0.6), 5),  # a person walking in at 1 m: counts
        ((5, 0.3, 0.95, 0.0, -0.05), 0),  # too slow (curtain flutter, breathing residue)
        ((5, 0.4, 0.5, -0.3, 0.8), 0),  # the robot's own arm in its workspace
        ((5, 0.3, 1.6, 0.0, -0.6), 0),  # moving, but beyond the 1.2 m safety distance
        ((5, 1.0, 0.4, 0.0, 0.5), 5),  # beside the robot, outside its arm volume
    ],
)
def test_which_returns_count(group, expected):
    pts, valid = cloud(group)
    assert near_returns(pts, valid, 1.2, ProximityConfig()) == expected


def test_non_finite_returns_count_as_a_doubt():
    pts, valid = cloud((3, 0.3, 2.5, 0.0, 0.0))
    pts[0, 0] = np.nan
    assert near_returns(pts, valid, 1.2, ProximityConfig()) == 1


def test_check_trips_over_its_window_only():
    chk = ProximityCheck(ProximityConfig(min_points=4, window_frames=2), 1.2)
    assert chk.update(*cloud((2, 0.3, 0.9, 0.0, -0.5))) is None
    assert "proximity check" in chk.update(*cloud((2, 0.3, 0.9, 0.0, -0.5)))
    assert chk.update(*cloud()) is None and chk.update(*cloud()) is None  # the window has moved on
    off = ProximityCheck(ProximityConfig(enabled=False), 1.2)
    assert off.update(*cloud((20, 0.3, 0.9, 0.0, -0.5))) is None


def test_a_trip_pauses_the_session_even_when_the_network_says_far():
    from mmhri.perception.drp import DRPConfig, DRPModel
    from mmhri.perception.streaming import Perceiver
    from mmhri.runtime.session import RobotSession

    now = [0.0]
    cfg = DRPConfig(range_bins=8, doppler_bins=4, max_points=128, unet_width=4, feature_dim=8, point_dim=8, knn=4)
    session = RobotSession(None, Perceiver(DRPModel(cfg)), clock=lambda: now[0])
    tracker = session.reasoner.tracker
    rd = np.zeros((8, 8), np.float32)
    for _ in range(3):
        session.radar_processed(rd, *cloud((10, 0.2, 3.0, 0.0, 0.0)), t_s=0.0)
        now[0] += 0.1
    far_pause = tracker.paused  # whatever the untrained network says about the root
    session.radar_processed(rd, *cloud((10, 0.2, 3.0, 0.0, 0.0), (6, 0.2, 0.9, 0.1, -0.7)), t_s=0.0)
    assert tracker.paused and "proximity check" in tracker.pause_reason
    for _ in range(8):  # held for hold_s = 1 s after the trip, even with a clear radar
        now[0] += 0.1
        session.radar_processed(rd, *cloud((10, 0.2, 3.0, 0.0, 0.0)), t_s=0.0)
        assert tracker.paused
    assert isinstance(far_pause, bool)
    state = HumanState(
        0.0, 0.1, np.full(3, 1 / 3), np.array([0.0, 3.0, 0.0]), np.zeros((8, 3)), True, 10, root_sigma_m=0.05
    )
    now[0] += 0.3  # within the staleness bound (a longer gap would start a warm-up pause)
    session.human_state(state)
    session.human_state(state)
    assert not tracker.paused  # the hold has expired; a valid far state resumes


def test_returns_count_from_12_db_above_the_floor_whatever_the_clouds_threshold():
    """A cloud made at 8 dB holds returns 8-12 dB above the floor that a 12 dB cloud would not: with
    the frame's floor known they do not count (the check as measured); without it, every one does."""
    pts, valid = cloud((5, 0.3, 0.95, 0.0, -0.6), (3, 0.2, 1.0, 0.0, 0.7))
    pts[:5, 4], pts[5:8, 4] = 40.0, 29.0  # floor 20 dB: 20 dB and 9 dB above it
    assert near_returns(pts, valid, 1.2, ProximityConfig(), noise_floor_db=20.0) == 5
    assert near_returns(pts, valid, 1.2, ProximityConfig(min_snr_db=8.0), noise_floor_db=20.0) == 8
    assert near_returns(pts, valid, 1.2, ProximityConfig()) == 8  # points processed elsewhere: no floor
    chk = ProximityCheck(ProximityConfig(min_points=4, window_frames=1), 1.2)
    weak = cloud((6, 0.3, 0.95, 0.0, -0.6))
    weak[0][:6, 4] = 30.0
    assert chk.update(*weak, noise_floor_db=20.0) is None and chk.update(*weak) is not None
    with pytest.raises(ValueError, match="min_snr_db"):
        ProximityConfig(min_snr_db=-1.0)
    from mmhri.dsp.pointcloud import DEFAULT_THRESHOLD_DB

    assert ProximityConfig().min_snr_db == DEFAULT_THRESHOLD_DB  # the threshold it was measured at
