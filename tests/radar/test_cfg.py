import dataclasses

import numpy as np
import pytest

from mmhri.errors import ConfigError
from mmhri.radar.cfg import parse_cfg_text, to_cfg_text
from mmhri.radar.profiles import load_profile, profile_text

C = 299_792_458.0


def test_oob_3d_profile_derived_numbers():
    cfg = load_profile("xwr18xx_oob_3d")
    # profileCfg 0 77 267 7 57.14 0 0 70 1 256 5209 0 0 30 ; frameCfg 0 2 16 0 100 1 0
    bw = 70e12 * 256 / 5.209e6
    assert cfg.sampled_bandwidth_hz == pytest.approx(bw)
    assert cfg.range_resolution_m == pytest.approx(C / (2 * bw))
    assert cfg.range_resolution_m == pytest.approx(0.04357, abs=1e-5)
    assert cfg.max_range_m == pytest.approx(5.209e6 * C / (2 * 70e12))
    fc = 77e9 + 70e12 * (7e-6 + 128 / 5.209e6)
    lam = C / fc
    assert cfg.wavelength_m == pytest.approx(lam)
    t_loop = 3 * (267e-6 + 57.14e-6)
    assert cfg.max_velocity_mps == pytest.approx(lam / (4 * t_loop))
    assert cfg.velocity_resolution_mps == pytest.approx(lam / (2 * 16 * t_loop))
    assert cfg.max_velocity_mps == pytest.approx(0.973, abs=1e-3)
    assert cfg.bytes_per_frame == 16 * 3 * 4 * 256 * 4
    assert cfg.data_rate_bps == pytest.approx(cfg.bytes_per_frame * 8 / 0.1)
    assert cfg.ramp_bandwidth_hz == pytest.approx(70e12 * 57.14e-6)


def test_reference_profile_derived_numbers(reference_cfg):
    cfg = reference_cfg
    assert cfg.frame_shape == (128, 3, 4, 256)
    assert cfg.bytes_per_frame == 1_572_864
    assert cfg.data_rate_bps == pytest.approx(125.83e6, rel=1e-4)
    assert cfg.range_resolution_m == pytest.approx(C / (2 * 60e12 * 256 / 5e6))
    assert cfg.chirp_period_s == pytest.approx(72e-6)
    assert cfg.max_velocity_mps == pytest.approx(cfg.wavelength_m / (4 * 216e-6))
    assert cfg.active_frame_time_s == pytest.approx(128 * 216e-6)


def test_boost_virtual_array_matches_design(reference_cfg):
    va = reference_cfg.virtual_array
    assert va.tx_slots == (0, 2, 1)
    assert va.a_x.tolist() == [0, 1, 2, 3, 4, 5, 6, 7, 2, 3, 4, 5]
    assert va.a_z.tolist() == [0] * 8 + [1] * 4


def test_aop_virtual_array_is_a_3x4_grid():
    cfg = load_profile("hri_reference", board="IWR1843AOP")
    va = cfg.virtual_array
    grid = sorted(zip(va.a_x.tolist(), va.a_z.tolist(), strict=False))
    assert grid == sorted((x, z) for x in range(3) for z in range(4))


def test_two_tx_profile_is_one_row():
    cfg = load_profile("xwr18xx_2tx_azimuth")
    assert cfg.n_tx == 2 and cfg.tx_per_slot == (0, 2)
    assert cfg.virtual_array.a_x.tolist() == list(range(8))
    assert set(cfg.virtual_array.a_z.tolist()) == {0}


def test_cfg_text_round_trip():
    for name in ("hri_reference", "xwr18xx_oob_3d", "xwr18xx_2tx_azimuth"):
        cfg = load_profile(name)
        again = parse_cfg_text(to_cfg_text(cfg))
        assert again == cfg


def test_phase_calibration_is_parsed():
    coeffs = " ".join(f"{np.cos(0.1 * i):.6f} {np.sin(0.1 * i):.6f}" for i in range(12))
    text = profile_text().replace(
        "compRangeBiasAndRxChanPhase 0.0 " + "1 0 " * 11 + "1 0", f"compRangeBiasAndRxChanPhase 0.05 {coeffs}"
    )
    cfg = parse_cfg_text(text)
    assert cfg.range_bias_m == pytest.approx(0.05)
    assert np.angle(cfg.rx_phase_calibration[7]) == pytest.approx(0.7, abs=1e-5)


def _break(text: str, old: str, new: str) -> str:
    assert old in text
    return text.replace(old, new)


@pytest.mark.parametrize(
    "old,new,message",
    [
        ("lowPower 0 0", "lowPowr 0 0", r"hri_reference.cfg:\d+: unknown command 'lowPowr'"),
        ("profileCfg 0 77 10 6 62", "profileCfg 0 77 1O 6 62", r":\d+: malformed number '1O' in profileCfg"),
        ("frameCfg 0 2 128 0 100 1 0", "frameCfg 0 2 128 0 100 1", r"frameCfg takes 7 arguments, got 6"),
        # 256 samples at 5 Msps = 51.2 us + 6 us start > 40 us ramp
        (
            "profileCfg 0 77 10 6 62",
            "profileCfg 0 77 10 6 40",
            r"ADC sampling ends at 57.20 us .* after the ramp ends at 40 us",
        ),
        ("frameCfg 0 2 128", "frameCfg 0 2 0", r"n_loops: 0 loops; must be 1..255"),
        ("chirpCfg 2 2 0 0 0 0 0 2", "chirpCfg 2 2 0 0 0 0 0 2\nchirpCfg 3 3 0 0 0 0 0 8", None),
        ("chirpCfg 1 1 0 0 0 0 0 4", "chirpCfg 1 1 0 0 0 0 0 5", r"enables 2 TX; only TDM-MIMO"),
        ("frameCfg 0 2 128 0 100", "frameCfg 0 2 128 0 20", r"frame_period_s: 20 ms is shorter than the chirps"),
        ("profileCfg 0 77 10", "profileCfg 0 82 10", r"outside the 76-81 GHz band"),
        ("frameCfg 0 2", "frameCfg 0 3", r"frameCfg uses chirp 3, which no chirpCfg defines"),
    ],
)
def test_bad_cfg_is_one_clear_error(old, new, message):
    text = _break(profile_text(), old, new)
    if message is None:  # a 4th TX: also needs the frame to use it
        text = _break(text, "frameCfg 0 2", "frameCfg 0 3")
        message = r"the frame uses 4 chirps on TX \[0, 2, 1, 3\]; the IWR1843 has 3 TX"
    with pytest.raises(ConfigError, match=message) as exc:
        parse_cfg_text(text, source="hri_reference.cfg")
    assert "\n" not in str(exc.value)


def test_replace_breaks_one_field_at_a_time(reference_cfg):
    p = reference_cfg.profile
    with pytest.raises(ConfigError, match="profile.sample_rate_hz"):
        reference_cfg.replace(profile=dataclasses.replace(p, sample_rate_hz=30e6))
    with pytest.raises(ConfigError, match="profile.slope_hz_per_s"):
        reference_cfg.replace(profile=dataclasses.replace(p, slope_hz_per_s=-1e12))
    with pytest.raises(ConfigError, match="tx_per_slot"):
        reference_cfg.replace(tx_per_slot=(0, 0, 1))
    with pytest.raises(ConfigError, match="board"):
        reference_cfg.replace(board="AWR9999")
    assert reference_cfg.replace(n_loops=64).velocity_resolution_mps == pytest.approx(
        2 * reference_cfg.velocity_resolution_mps
    )


def test_ignored_commands_do_not_change_the_config():
    base = load_profile("hri_reference")
    text = profile_text() + "\ncfarCfg -1 0 2 8 4 3 0 15 1\nguiMonitor -1 1 1 0 0 0 1\n% a comment\n"
    assert parse_cfg_text(text) == base
