"""Array shapes in the seams' type hints (jaxtyping), checked at run time here with beartype:
a call with consistent shapes passes, a wrong or inconsistent one is refused naming the argument."""

import inspect

import numpy as np
import pytest
import torch
from beartype import beartype
from jaxtyping import TypeCheckError, jaxtyped

from mmhri.dsp.pipeline import FrameProcessor
from mmhri.dsp.pointcloud import stack_frames
from mmhri.perception.drp import DRPConfig, DRPModel
from mmhri.perception.root_hold import hold_roots
from mmhri.perception.streaming import Perceiver
from mmhri.radar.profiles import load_profile


def checked(fn):
    return jaxtyped(typechecker=beartype)(fn)


def test_point_stack_shapes():
    stack = checked(stack_frames)
    pts, valid = stack(np.zeros((4, 7, 5), np.float32), np.ones((4, 7), bool))
    assert pts.shape == (28, 6) and valid.shape == (28,)
    with pytest.raises(TypeCheckError, match="points"):
        stack(np.zeros((4, 7, 4), np.float32), np.ones((4, 7), bool))  # 4 columns, not x y z v energy
    with pytest.raises(TypeCheckError, match="valid"):
        stack(np.zeros((4, 7, 5), np.float32), np.ones((4, 6), bool))  # k disagrees


def test_root_hold_shapes():
    hold = checked(hold_roots)
    roots, sigma = hold(np.zeros((5, 3)), np.full(5, 0.2), np.zeros(5, np.int64))
    assert roots.shape == (5, 3) and sigma.shape == (5,)
    with pytest.raises(TypeCheckError, match="sigma_m"):
        hold(np.zeros((5, 3)), np.full(4, 0.2), np.zeros(5, np.int64))
    with pytest.raises(TypeCheckError, match="episode"):
        hold(np.zeros((5, 3)), np.full(5, 0.2), np.zeros(5))  # episode ids are integers


def test_streaming_step_and_dsp_shapes():
    torch.manual_seed(0)
    cfg = DRPConfig(range_bins=8, doppler_bins=4, max_points=16, unet_width=4, feature_dim=8, point_dim=8, knn=4)
    p = Perceiver(DRPModel(cfg).eval())
    step = checked(inspect.unwrap(Perceiver.step))  # (under its torch.no_grad wrapper)
    with torch.no_grad():
        state = step(p, np.zeros((8, 8), np.float32), np.zeros((3, 5), np.float32), np.ones(3, bool))
        assert np.isfinite(state.root_m).all()
        with pytest.raises(TypeCheckError, match="valid"):
            step(p, np.zeros((8, 8), np.float32), np.zeros((3, 5), np.float32), np.ones(4, bool))
    radar = load_profile()
    proc = FrameProcessor(radar)
    with pytest.raises(TypeCheckError, match="frame"):
        checked(FrameProcessor.__call__)(proc, np.zeros((radar.n_loops, radar.n_tx, radar.n_rx, radar.n_samples)))


def test_dsp_chain_and_dca1000_layout_shapes_hold_on_a_real_frame():
    """Every annotated stage of the DSP chain and of the DCA1000 layout, checked on one simulated
    frame: the hints hold for what the code really passes, and a wrong layout is refused."""
    from mmhri.dsp.pointcloud import PointCloudExtractor
    from mmhri.dsp.range_doppler import RangeDopplerProcessor
    from mmhri.radar.dca1000 import decode_chirps, encode_chirps, frame_to_words, words_to_frame
    from mmhri.reasoning.proximity import ProximityConfig, near_returns

    radar = load_profile()
    rng = np.random.default_rng(0)
    shape = (radar.n_loops, radar.n_tx, radar.n_rx, radar.n_samples)
    frame = (rng.normal(0, 30, shape) + 1j * rng.normal(0, 30, shape)).astype(np.complex64)
    words = checked(frame_to_words)(frame)
    back = checked(words_to_frame)(words, radar)
    chirps = back.reshape(-1, radar.n_rx, radar.n_samples)
    assert np.array_equal(checked(decode_chirps)(checked(encode_chirps)(chirps), radar.n_rx, radar.n_samples), chirps)
    rd = RangeDopplerProcessor(radar)
    profile = checked(RangeDopplerProcessor.range_profile)(rd, back)
    spectrum = checked(RangeDopplerProcessor.doppler_spectrum)(rd, profile)
    rd_db = checked(RangeDopplerProcessor.rd_map_db)(rd, spectrum)
    pc = PointCloudExtractor(radar, rd.range_m, rd.velocity_mps)
    cloud = checked(PointCloudExtractor.extract)(pc, spectrum, rd_db)
    points, valid = cloud.points, cloud.valid
    assert points.shape == (len(valid), 5)
    assert checked(near_returns)(points, valid, 1.0, ProximityConfig()) >= 0
    with pytest.raises(TypeCheckError, match="spectrum"):
        checked(RangeDopplerProcessor.rd_map_db)(rd, np.abs(spectrum))  # magnitudes, not the complex spectrum
    with pytest.raises(TypeCheckError, match="valid"):
        checked(near_returns)(points, valid[:-1], 1.0, ProximityConfig())
