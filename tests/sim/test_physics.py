"""The simulator's physics, measured through the project's own DSP."""

import dataclasses

import numpy as np
import pytest

from mmhri.dsp.pipeline import FrameProcessor
from mmhri.sim.engine import NonUniformDFT, SynthesisEngine, quadratic_fit
from mmhri.sim.fmcw import synthesize_frame
from mmhri.sim.frontend import FrontEnd
from mmhri.sim.propagation import trace_paths
from mmhri.sim.scene import Curtain, scene_from_dict
from mmhri.sim.simulator import SceneSimulator

from .conftest import rd_peak


def _moving_point(cfg, pos0, vel, active_s):
    p0 = np.asarray(pos0, float)[None]
    v = np.asarray(vel, float)[None]
    return quadratic_fit(p0, p0 + v * active_s / 2, p0 + v * active_s, active_s)


def test_fast_engine_matches_the_reference_synthesis(reference_cfg, rng):
    eng = SynthesisEngine(reference_cfg, fast_time_blocks=8)
    p0 = rng.uniform([-1, 1, -0.5], [1, 4, 0.5], (12, 3))
    v = rng.uniform(-2, 2, (12, 3))
    q = np.stack([p0, v, rng.uniform(-5, 5, (12, 3))], axis=1)
    amp = rng.standard_normal(12) + 1j * rng.standard_normal(12)
    t = (
        np.arange(reference_cfg.n_loops)[:, None] * reference_cfg.loop_period_s
        + np.arange(3)[None] * reference_cfg.chirp_period_s
    )
    pos = q[:, None, None, 0] + q[:, None, None, 1] * t[None, ..., None] + q[:, None, None, 2] * t[None, ..., None] ** 2
    ref = synthesize_frame(reference_cfg, pos, amp)
    err8 = np.linalg.norm(eng.synthesize(q, amp) - ref) / np.linalg.norm(ref)
    err_fine = np.linalg.norm(
        SynthesisEngine(reference_cfg, fast_time_blocks=128).synthesize(q, amp) - ref
    ) / np.linalg.norm(ref)
    assert err8 < 0.05
    assert err_fine < 0.005


def test_nufft_sums_tones_as_the_direct_sum_does(reference_cfg, rng):
    n = reference_cfg.n_samples
    theta = rng.uniform(-12, 12, (3, 40))  # radians per sample, beyond ±π too (aliased, as sampling does)
    values = (rng.standard_normal((3, 40, 5)) + 1j * rng.standard_normal((3, 40, 5))).astype(np.complex64)
    got = NonUniformDFT(n)(theta, values, (n - 1) / 2)
    ref = np.einsum(
        "bpk,bpi->bki", values.astype(complex), np.exp(1j * theta[..., None] * (np.arange(n) - (n - 1) / 2))
    )
    assert np.linalg.norm(got - ref) / np.linalg.norm(ref) < 5e-6
    # a single tone on a bin centre: every sample exact to float32
    one = NonUniformDFT(n)(np.array([[2 * np.pi * 17 / n]]), np.ones((1, 1, 1), np.complex64), 0.0)
    np.testing.assert_allclose(one[0, 0], np.exp(2j * np.pi * 17 * np.arange(n) / n), atol=2e-5)


def test_nufft_with_separable_values_equals_the_formed_product(reference_cfg, rng):
    n = reference_cfg.n_samples
    nudft = NonUniformDFT(n)
    theta = rng.uniform(0, 2 * np.pi, (2, 30))
    outer = (rng.standard_normal((2, 30, 4)) + 1j * rng.standard_normal((2, 30, 4))).astype(np.complex64)
    values = (rng.standard_normal((2, 30, 6)) + 1j * rng.standard_normal((2, 30, 6))).astype(np.complex64)
    formed = (outer[..., None] * values[:, :, None, :]).reshape(2, 30, 24)  # (r, c) order
    want = np.zeros((2, n, 24), np.complex64)
    nudft.accumulate(theta, formed, (n - 1) / 2, want)
    got = np.full((2, n, 24), np.nan, np.complex64)  # written, not added
    nudft.accumulate(theta, values, (n - 1) / 2, got, outer=outer, add=False)
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-5 * np.abs(want).max())
    nudft.accumulate(theta, values, (n - 1) / 2, got, outer=outer)  # and added
    np.testing.assert_allclose(got, 2 * want, rtol=0, atol=2e-5 * np.abs(want).max())


def test_nufft_engine_equals_the_direct_product(reference_cfg, rng):
    p0 = rng.uniform([-2, 0.5, -1], [2, 6, 1], (300, 3))
    q = np.stack([p0, rng.uniform(-3, 3, (300, 3)), rng.uniform(-5, 5, (300, 3))], axis=1)
    amp = rng.standard_normal(300) + 1j * rng.standard_normal(300)
    gain = (rng.normal(1, 0.1, (reference_cfg.n_tx, reference_cfg.n_rx)) * np.exp(1j * rng.uniform(-0.3, 0.3))).astype(
        np.complex64
    )
    direct = SynthesisEngine(reference_cfg, method="direct").synthesize(q, amp, channel_gain=gain)
    fast = SynthesisEngine(reference_cfg).synthesize(q, amp, channel_gain=gain)  # one pass, grid to frame
    assert np.linalg.norm(fast - direct) / np.linalg.norm(direct) < 2e-5
    chunked = SynthesisEngine(reference_cfg, chunk=64).synthesize(q, amp, channel_gain=gain)  # sums over 5 chunks
    assert np.linalg.norm(chunked - fast) / np.linalg.norm(fast) < 1e-6
    plain = SynthesisEngine(reference_cfg).synthesize(q, amp)
    np.testing.assert_allclose(fast, plain * gain[None, :, :, None], rtol=0, atol=1e-5 * np.abs(plain).max())


def test_single_scatterer_lands_at_its_range_velocity_and_angle(reference_cfg, anechoic):
    sim = SceneSimulator(reference_cfg, anechoic, seed=0)
    az, el, r0, v_r = np.radians(20.0), np.radians(8.0), 2.5, 1.2
    d = np.array([np.cos(el) * np.sin(az), np.cos(el) * np.cos(az), np.sin(el)])
    p0 = d * r0
    q = _moving_point(reference_cfg, p0, d * v_r, sim.engine.active_s)
    amp = FrontEnd().amplitude_counts(reference_cfg, np.array([1.0]), np.array([r0]), np.array([r0]), d[None])
    frame = sim.engine.synthesize(q, amp)
    proc = FrameProcessor(reference_cfg)
    res = proc(frame)
    p = res.cloud.points[0]
    assert res.cloud.valid[0]
    rng_m = np.linalg.norm(p[:3])
    assert abs(rng_m - r0) <= reference_cfg.range_resolution_m
    assert abs(p[3] - v_r) <= reference_cfg.velocity_resolution_mps
    assert abs(p[0] / rng_m - d[0]) < 0.05 and abs(p[2] / rng_m - d[2]) < 0.05


def test_received_power_follows_r_to_the_minus_4(reference_cfg, anechoic):
    fe = FrontEnd(hpf1_corner_hz=0, hpf2_corner_hz=0)
    eng = SynthesisEngine(reference_cfg)
    proc = FrameProcessor(
        reference_cfg,
    )
    res_m = reference_cfg.range_resolution_m
    v = 4 * reference_cfg.velocity_resolution_mps  # on a Doppler bin centre
    peaks = {}
    for r_target in (1.0, 2.0, 3.0, 4.0):
        r0 = round(r_target / res_m) * res_m - v * eng.active_s / 2  # on a range bin centre mid-frame
        d = np.array([0.0, 1.0, 0.0])
        q = _moving_point(reference_cfg, d * r0, d * v, eng.active_s)
        amp = fe.amplitude_counts(reference_cfg, np.array([1.0]), np.array([r0]), np.array([r0]), d[None])
        peaks[r_target] = rd_peak(proc, eng.synthesize(q, amp))[0]
    for r in (2.0, 3.0, 4.0):
        expected = -40 * np.log10(r)  # amplitude ∝ R⁻², power ∝ R⁻⁴
        assert peaks[r] - peaks[1.0] == pytest.approx(expected, abs=1.0), peaks


def test_if_high_pass_attenuates_near_range(reference_cfg):
    fe = FrontEnd()
    gain_db = lambda r: (
        20
        * np.log10(
            fe.amplitude_counts(reference_cfg, np.ones(1), np.full(1, r), np.full(1, r), np.array([[0, 1.0, 0]]))[0]
        )
    )
    free = FrontEnd(hpf1_corner_hz=0, hpf2_corner_hz=0)
    free_db = lambda r: (
        20
        * np.log10(
            free.amplitude_counts(reference_cfg, np.ones(1), np.full(1, r), np.full(1, r), np.array([[0, 1.0, 0]]))[0]
        )
    )
    assert free_db(0.3) - gain_db(0.3) > 6.0
    assert free_db(4.0) - gain_db(4.0) < 0.5


def _scene_with_curtain(anechoic, loss_db):
    return dataclasses.replace(
        anechoic,
        curtains=(
            Curtain(
                y_m=1.2,
                x_m=(-3.0, 3.0),
                bottom_m=0.0,
                top_m=3.5,
                one_pass_loss_db=loss_db,
                reflectivity_rcs_m2_per_m2=0.0,
                flutter_amplitude_m=0.0,
            ),
        ),
    )


@pytest.mark.parametrize("loss_db", [3.0, 6.0])
def test_curtain_lowers_the_echo_by_twice_its_one_pass_loss(reference_cfg, anechoic, loss_db):
    proc = FrameProcessor(reference_cfg)
    peaks = []
    for scene in (anechoic, _scene_with_curtain(anechoic, loss_db)):
        sim = SceneSimulator(reference_cfg, scene, seed=0)
        d = np.array([0.1, 1.0, 0.05]) / np.linalg.norm([0.1, 1.0, 0.05])
        p0 = sim.origin + d * 2.4
        pts = np.stack([p0, p0 + d * 0.02, p0 + d * 0.04])[None]  # 0.7 m/s radially over the frame
        frame = sim._synthesize(pts, np.array([0.5]), np.array([False]), np.ones(1, np.complex64))
        peaks.append(rd_peak(proc, frame)[0])
    assert peaks[0] - peaks[1] == pytest.approx(2 * loss_db, abs=1.0)


def test_wall_makes_mirror_ghosts(reference_cfg):
    scene = scene_from_dict(
        {
            "name": "wall",
            "arms": {"enabled": False},
            "room": {
                "x_m": [-1.5, 6.0],
                "y_m": [-1.0, 9.0],
                "height_m": 6.0,
                "reflection": {"side": 0.5, "back": 0.0, "front": 0.0, "floor": 0.0, "ceiling": 0.0},
            },
        }
    )
    origin = np.array([0.0, 0.0, 1.1])
    p = np.array([[-0.5, 2.5, 1.1]])
    paths = trace_paths(scene, origin, np.repeat(p[:, None], 3, axis=1))
    assert (paths.order == 2).sum() == 2 and (paths.order == 1).sum() == 2  # the two side walls
    second = (paths.order == 2) & (paths.positions_m[:, 1, 0] < -1.5)  # the left wall's image
    np.testing.assert_allclose(paths.positions_m[second][0, 1], [-2.5, 2.5, 1.1])
    assert paths.coefficient[second][0] == pytest.approx(0.25)
    first = np.flatnonzero(paths.order == 1)[0]  # ghosts are traced wall by wall: left wall first
    assert paths.coefficient[first] == pytest.approx(1.0)
    r_ghost = np.linalg.norm(paths.positions_m[first, 1] - origin)
    assert r_ghost == pytest.approx((np.linalg.norm(p[0] - origin) + np.hypot(2.5, 2.5)) / 2)


def test_phase_calibration_from_the_config_corrects_channel_mismatch(reference_cfg, anechoic):
    fe = FrontEnd(channel_phase_std_deg=40.0, channel_gain_std_db=1.0)
    sim = SceneSimulator(reference_cfg, anechoic, frontend=fe, seed=3)
    d = np.array([np.sin(np.radians(30.0)), np.cos(np.radians(30.0)), 0.0])
    pts = np.stack([sim.origin + d * (2.0 + k * 0.015) for k in range(3)])[None]
    frame = sim._synthesize(pts, np.array([0.5]), np.array([False]), np.ones(1, np.complex64)) * sim.mismatch
    mismatch = sim.mismatch.ravel()
    calibrated = reference_cfg.replace(rx_phase_calibration=tuple(1 / mismatch))
    errs = {}
    for name, cfg in (("raw", reference_cfg), ("calibrated", calibrated)):
        res = FrameProcessor(cfg)(frame)
        p = res.cloud.points[0]
        errs[name] = abs(p[0] / np.linalg.norm(p[:3]) - 0.5)
    assert errs["calibrated"] < 0.03
    assert errs["raw"] > errs["calibrated"]


def test_thermal_noise_is_circular_gaussian_of_its_std(reference_cfg):
    from scipy import stats

    from mmhri.sim.fmcw import add_noise

    z = add_noise(np.zeros(reference_cfg.frame_shape, np.complex64), 5.0, np.random.default_rng(4))
    x = np.concatenate([z.real.ravel(), z.imag.ravel()]) / 5.0
    assert abs(x.std() - 1) < 0.01 and abs(x.mean()) < 0.01
    assert abs(stats.kurtosis(x)) < 0.05 and abs(stats.skew(x)) < 0.02  # a normal's shape, not a uniform's
    assert stats.kstest(x, "norm").statistic < 0.004
    assert abs(np.corrcoef(z.real.ravel(), z.imag.ravel())[0, 1]) < 0.01
    again = add_noise(np.zeros(reference_cfg.frame_shape, np.complex64), 5.0, np.random.default_rng(5))
    assert abs(np.corrcoef(z.real.ravel(), again.real.ravel())[0, 1]) < 0.01  # seeds give independent draws


def test_the_blockwise_receiver_equals_noise_then_quantisation(reference_cfg, rng):
    from mmhri.sim.fmcw import add_noise, noisy_adc_frame, quantize_adc

    shape = reference_cfg.frame_shape
    signal = (rng.normal(0, 300, shape) + 1j * rng.normal(0, 300, shape)).astype(np.complex64)
    signal.flat[:50] = 40000  # saturates
    static = (rng.normal(0, 50, shape) + 1j * rng.normal(0, 50, shape)).astype(np.complex64)
    want = quantize_adc(add_noise(signal + static, 4.0, np.random.default_rng(9)))
    got = noisy_adc_frame(signal.copy(), 4.0, np.random.default_rng(9), offset=static)
    np.testing.assert_array_equal(got, want)
    assert got.real.max() == np.iinfo(np.int16).max
