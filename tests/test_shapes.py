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
