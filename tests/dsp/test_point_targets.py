"""Point targets synthesised from DESIGN.md's radar data model come back where they were put."""

import numpy as np
import pytest

from mmhri.dsp.pipeline import FrameProcessor
from mmhri.dsp.pointcloud import PointCloudParams
from mmhri.sim.fmcw import add_noise, point_target_positions, quantize_adc, synthesize_frame

# range (m), azimuth (deg), elevation (deg), radial velocity (m/s), amplitude (ADC units)
TARGETS = np.array(
    [
        [1.2, -30.0, 15.0, 1.5, 200.0],
        [2.5, 12.0, -10.0, -2.0, 150.0],
        [3.7, 40.0, 5.0, 0.7, 120.0],
        [4.4, -8.0, -20.0, -0.4, 120.0],
    ]
)


def _frame(cfg, targets, noise_std=5.0, seed=0):
    r, az, el, v, a = targets.T
    pos = point_target_positions(cfg, r, np.radians(az), np.radians(el), v)
    return quantize_adc(add_noise(synthesize_frame(cfg, pos, a), noise_std, np.random.default_rng(seed)))


def _nearest_cell_point(proc, res, target):
    """The strongest valid point within one range bin and one velocity bin of the target."""
    r_true, _, _, v_true, _ = target
    pts = res.cloud.points[res.cloud.valid]
    rng_m = np.linalg.norm(pts[:, :3], axis=1)
    near = (np.abs(rng_m - r_true) <= proc.cfg.range_resolution_m) & (
        np.abs(pts[:, 3] - v_true) <= proc.cfg.velocity_resolution_mps
    )
    assert near.any(), f"no point within one range and one velocity bin of {target}"
    return pts[near][np.argmax(pts[near][:, 4])]


@pytest.fixture(scope="module")
def frame(reference_cfg):
    return _frame(reference_cfg, TARGETS)


def test_targets_come_back_in_range_velocity_and_angle(reference_cfg, frame):
    proc = FrameProcessor(reference_cfg)
    res = proc(frame)
    for t in TARGETS:
        p = _nearest_cell_point(proc, res, t)
        r = np.linalg.norm(p[:3])
        az, el = np.radians(t[1]), np.radians(t[2])
        assert abs(r - t[0]) <= reference_cfg.range_resolution_m
        assert abs(p[3] - t[3]) <= reference_cfg.velocity_resolution_mps
        assert np.sign(p[3]) == np.sign(t[3])
        assert abs(p[0] / r - np.sin(az) * np.cos(el)) < 0.05  # u = sin(az) cos(el)
        assert abs(p[2] / r - np.sin(el)) < 0.05  # w = sin(el)
        assert np.sign(p[0]) == np.sign(t[1]) and np.sign(p[2]) == np.sign(t[2])
        assert p[1] > 0  # in front of the radar


def test_without_doppler_compensation_fast_elevation_is_wrong(reference_cfg):
    fast = np.array([[2.0, 10.0, 10.0, 3.0, 200.0]])
    f = _frame(reference_cfg, fast)
    errors = {}
    for comp in (True, False):
        proc = FrameProcessor(reference_cfg, pc_params=PointCloudParams(doppler_compensation=comp))
        p = _nearest_cell_point(proc, proc(f), fast[0])
        errors[comp] = abs(p[2] / np.linalg.norm(p[:3]) - np.sin(np.radians(10.0)))
    assert errors[True] < 0.05
    assert errors[False] > 0.2  # (4π/λ)·v·T_chirp ≈ 0.7 rad per slot at 3 m/s


def test_static_target_is_removed_by_clutter_removal(reference_cfg):
    static = np.array([[2.0, 0.0, 0.0, 0.0, 500.0], [3.0, 20.0, 0.0, 1.0, 100.0]])
    f = _frame(reference_cfg, static)
    proc = FrameProcessor(reference_cfg)
    res = proc(f)
    pts = res.cloud.points[res.cloud.valid]
    rng_m = np.linalg.norm(pts[:, :3], axis=1)
    assert not np.any(np.abs(rng_m - 2.0) < 0.1), "a static reflector survived clutter removal"
    assert np.any(np.abs(rng_m - 3.0) < 0.1)


def test_noise_only_frame_has_few_points_and_never_nan(reference_cfg):
    f = quantize_adc(add_noise(np.zeros(reference_cfg.frame_shape, np.complex64), 8.0, np.random.default_rng(3)))
    res = FrameProcessor(reference_cfg)(f)
    assert np.isfinite(res.cloud.points).all()
    assert res.cloud.valid.sum() < 5  # 12 dB above the median of Rayleigh noise is rare
    assert res.cloud.points[~res.cloud.valid].sum() == 0


def test_threshold_leaves_fewer_than_k_points(reference_cfg, frame):
    res = FrameProcessor(reference_cfg, pc_params=PointCloudParams(threshold_db=40.0))(frame)
    assert 4 <= res.cloud.valid.sum() < 128
    assert np.isfinite(res.cloud.points).all()


def test_impossible_directions_are_dropped_not_nan(reference_cfg):
    # a target seen at u = 0.9 with elevation phase giving w = 0.6 (u² + w² > 1 after noise)
    proc = FrameProcessor(reference_cfg)
    va = reference_cfg.virtual_array
    snap = np.exp(1j * np.pi * (va.a_x * 0.9 - va.a_z * 0.6))[None, :].astype(np.complex64)
    u, w = proc.pc.directions(snap)
    assert u[0] ** 2 + w[0] ** 2 > 1
    spectrum = np.zeros((reference_cfg.n_loops, 12, proc.rd.shape[0]), np.complex64)
    spectrum[70, :, 40] = 1e4 * snap[0]
    rd = proc.rd.rd_map_db(spectrum)
    cloud = proc.pc.extract(spectrum, rd)
    assert np.isfinite(cloud.points).all()
    assert not cloud.valid[0]


def test_phase_calibration_corrects_channel_mismatch(reference_cfg):
    t = np.array([[2.2, 25.0, 8.0, 1.0, 200.0]])
    clean = _frame(reference_cfg, t, noise_std=1.0)
    mismatch = np.exp(1j * np.random.default_rng(5).uniform(-np.pi, np.pi, 12)).astype(np.complex64)
    bad = clean * mismatch.reshape(1, 3, 4, 1)
    cal = reference_cfg.replace(rx_phase_calibration=tuple(np.conj(mismatch)))
    p_cal = _nearest_cell_point(FrameProcessor(cal), FrameProcessor(cal)(bad), t[0])
    u_true = np.sin(np.radians(25.0)) * np.cos(np.radians(8.0))
    assert abs(p_cal[0] / np.linalg.norm(p_cal[:3]) - u_true) < 0.05


def test_lost_packets_are_filled_before_the_ffts():
    """Zero-filled packets, left as zeros, become broadband returns after clutter removal; filled
    with the loop mean they cost next to nothing."""
    from mmhri.dsp.pipeline import fill_lost_samples
    from mmhri.radar.profiles import load_profile

    rng = np.random.default_rng(5)
    cfg = load_profile().replace(n_loops=32)
    frame = (rng.normal(0, 3, cfg.frame_shape) + 1j * rng.normal(0, 3, cfg.frame_shape)).astype(np.complex64)
    frame += (400 * np.exp(2j * np.pi * 0.2 * np.arange(cfg.n_samples))).astype(np.complex64)  # a strong static target
    lossy = frame.copy()
    lossy[5, 1, :, 40:200] = 0  # one packet's worth of one chirp
    filled = fill_lost_samples(lossy)
    assert np.array_equal(filled[6], frame[6]) and np.count_nonzero(filled == 0) == 0
    proc = FrameProcessor(cfg)
    clean, zeros, fixed = proc(frame).rd_db, proc(lossy).rd_db, proc(lossy, received=0.99).rd_db
    assert np.abs(fixed - clean).mean() < 0.5 * np.abs(zeros - clean).mean()
    assert fill_lost_samples(frame) is frame  # nothing lost: untouched
