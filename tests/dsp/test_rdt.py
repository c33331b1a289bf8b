import numpy as np
import pytest

from mmhri.dsp.pointcloud import stack_frames
from mmhri.dsp.rdt import RdtBuffer, doppler_time_view, pooled_views, range_time_view, rdt_windows


@pytest.fixture
def rd_seq(rng):
    return rng.standard_normal((30, 7, 5)).astype(np.float32)


def test_batch_windows_end_at_each_frame(rd_seq):
    w = rdt_windows(rd_seq, 20)
    assert w.shape == (11, 20, 7, 5)
    np.testing.assert_array_equal(w[0], rd_seq[:20])
    np.testing.assert_array_equal(w[-1], rd_seq[10:])
    assert rdt_windows(rd_seq[:5], 20).shape == (0, 20, 7, 5)


def test_streaming_buffer_equals_batch_windows(rd_seq):
    buf = RdtBuffer(7, 5, 20)
    batch = rdt_windows(rd_seq, 20)
    for i, rd in enumerate(rd_seq):
        buf.push(rd)
        if i >= 19:
            np.testing.assert_array_equal(buf.window(), batch[i - 19])
            assert buf.frame_valid.all()


def test_streaming_buffer_pads_with_oldest_until_full(rd_seq):
    buf = RdtBuffer(7, 5, 20)
    for rd in rd_seq[:3]:
        buf.push(rd)
    w = buf.window()
    assert not buf.is_full
    np.testing.assert_array_equal(w[-3:], rd_seq[:3])
    np.testing.assert_array_equal(w[0], rd_seq[0])
    assert buf.frame_valid.sum() == 3 and buf.frame_valid[-1]
    buf.reset()
    with pytest.raises(ValueError):
        buf.window()


def test_views_put_the_other_axis_in_channels(rd_seq):
    rdt = rd_seq[:20]  # [time, range, doppler]
    rt = range_time_view(rdt)
    dt = doppler_time_view(rdt)
    assert rt.shape == (5, 7, 20) and dt.shape == (7, 5, 20)
    assert rt[3, 6, 11] == rdt[11, 6, 3]
    assert dt[6, 3, 11] == rdt[11, 6, 3]
    rt_img, dt_img = pooled_views(rdt)
    assert rt_img.shape == (7, 20) and dt_img.shape == (5, 20)
    assert rt_img[2, 4] == rdt[4, 2].max() and dt_img[1, 4] == rdt[4, :, 1].max()


def test_views_work_on_batches(rd_seq):
    w = rdt_windows(rd_seq, 20)
    assert range_time_view(w).shape == (11, 5, 7, 20)
    assert doppler_time_view(w).shape == (11, 7, 5, 20)


def test_stack_frames_adds_age_and_masks(rng):
    pts = rng.standard_normal((6, 4, 5)).astype(np.float32)
    valid = rng.random((6, 4)) > 0.3
    stacked, mask = stack_frames(pts, valid, 4)
    assert stacked.shape == (16, 6) and mask.shape == (16,)
    np.testing.assert_array_equal(mask, valid[2:].reshape(-1))
    ages = stacked[:, 5].reshape(4, 4)
    assert (ages[valid[2:]] == np.repeat([3, 2, 1, 0], 4).reshape(4, 4)[valid[2:]]).all()
    np.testing.assert_array_equal(stacked[mask, :5], pts[2:][valid[2:]])
    assert not stacked[~mask].any()
    few, few_mask = stack_frames(pts[:2], valid[:2], 4)
    assert not few_mask[:8].any()
    np.testing.assert_array_equal(few_mask[8:], valid[:2].reshape(-1))


def test_model_views_are_the_numpy_views_normalised():
    """The model's RT/DT tensors (`perception.inputs.rdt_views`) use the same axis orders as the
    numpy views here: one definition of the views."""
    import torch

    from mmhri.perception.inputs import rdt_views

    rng = np.random.default_rng(0)
    rdt = rng.uniform(0, 40, (2, 20, 6, 8)).astype(np.float32)
    floors = np.full((2, 20), 10.0, np.float32)
    rt, dt = rdt_views(torch.from_numpy(rdt), torch.from_numpy(floors), doppler_pool=1)
    norm = np.clip((rdt - 10.0) / 20.0, -1, 4)
    np.testing.assert_allclose(rt.numpy(), range_time_view(norm), rtol=1e-6)
    np.testing.assert_allclose(dt.numpy(), doppler_time_view(norm), rtol=1e-6)
    assert rt.shape == (2, 8, 6, 20) and dt.shape == (2, 6, 8, 20)


def test_pooled_streams_and_channels_last_views_are_the_same_numbers():
    """Streaming pools each map once as it arrives and asks for channels-last views: the same
    values, bit for bit, as pooling and normalising the whole window (max-pooling commutes with
    the monotone normalisation), and stored so a channels-last convolution needs no copy."""
    import torch

    from mmhri.perception.inputs import doppler_pooled, rdt_views

    rng = np.random.default_rng(1)
    rdt = torch.from_numpy(rng.uniform(-20, 120, (1, 20, 6, 8)).astype(np.float16))  # float16 dB, as stored
    floors = torch.from_numpy(rng.uniform(5, 15, (1, 20)).astype(np.float32))
    rt, dt = rdt_views(rdt, floors, doppler_pool=2)
    rt_s, dt_s = rdt_views(doppler_pooled(rdt, 2), floors, doppler_pool=1, channels_last=True)
    assert torch.equal(rt, rt_s) and torch.equal(dt, dt_s)
    assert (rt > 3.9).any() and (rt < -0.9).any()  # both clips reached
    for view in (rt_s, dt_s):
        assert view.is_contiguous(memory_format=torch.channels_last) and not view.is_contiguous()
