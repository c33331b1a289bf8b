"""The LeRobot v3.0 writer on its own: both codecs, frames as RGB or RGB + an unused byte, lists or
arrays, and a refused episode that leaves the dataset as it was."""

import json

import numpy as np
import pytest

pytest.importorskip("av")
pytest.importorskip("pyarrow")

from mmhri.data.lerobot import VIDEO_CODECS, LeRobotReader, LeRobotWriter  # noqa: E402
from mmhri.errors import MmhriError  # noqa: E402

FEATURES = {
    "observation.state": {"dtype": "float32", "shape": [2], "names": ["a", "b"]},
    "observation.images.cam": {"dtype": "video", "shape": [32, 48, 3], "names": ["height", "width", "channels"]},
}


def _frames(n: int, seed: int) -> np.ndarray:
    """Flat-coloured blocks that move (what the rendered cameras look like), uint8 [n, 32, 48, 3]."""
    rng = np.random.default_rng(seed)
    out = np.zeros((n, 32, 48, 3), np.uint8)
    for k in range(n):
        out[k, :, :] = (40, 40, 40)
        r, c = 4 + k % 8, 6 + (2 * k) % 20
        out[k, r : r + 12, c : c + 16] = rng.integers(60, 250, 3)
    return out


@pytest.mark.parametrize("codec", sorted(VIDEO_CODECS))
def test_writer_round_trip_with_rgb_and_rgbx_frames(tmp_path, codec):
    w = LeRobotWriter(tmp_path / "ds", 10, FEATURES, robot_type="test", video_codec=codec)
    rgb = _frames(12, 0)
    rgbx = np.concatenate([_frames(8, 1), np.full((8, 32, 48, 1), 255, np.uint8)], axis=-1)  # the 4th byte is junk
    w.add_episode({"observation.state": np.ones((12, 2))}, {"observation.images.cam": rgb}, ["one"] * 12)
    w.add_episode({"observation.state": np.zeros((8, 2))}, {"observation.images.cam": list(rgbx)}, ["two"] * 8)
    w.close()
    r = LeRobotReader(tmp_path / "ds")
    info = json.loads((tmp_path / "ds/meta/info.json").read_text())
    assert info["features"]["observation.images.cam"]["info"]["video.codec"] == codec
    for ep, want in ((0, rgb), (1, rgbx[..., :3])):
        got = r.video_frames(ep, "observation.images.cam").astype(int)
        assert got.shape == want.shape
        assert np.abs(got - want).mean() < 3.0  # lossy 4:2:0 video of flat blocks: a few levels at the edges
    assert [r.task(i) for i in sorted(set(r.data["task_index"]))] == ["one", "two"]
    stats = json.loads((tmp_path / "ds/meta/stats.json").read_text())
    mean = np.asarray(stats["observation.images.cam"]["mean"]).ravel()
    want_mean = np.concatenate([rgb, rgbx[..., :3]]).reshape(-1, 3).mean(0) / 255
    assert np.abs(mean - want_mean).max() < 0.05  # per channel, from the sampled frames, the 4th byte ignored


def test_a_refused_episode_changes_nothing(tmp_path):
    w = LeRobotWriter(tmp_path / "ds", 10, FEATURES, robot_type="test")
    w.add_episode({"observation.state": np.ones((4, 2))}, {"observation.images.cam": _frames(4, 0)}, ["one"] * 4)
    bad_frames = _frames(4, 1)[:, :, :40]
    with pytest.raises(MmhriError, match="frames must be uint8"):
        w.add_episode({"observation.state": np.ones((4, 2))}, {"observation.images.cam": bad_frames}, ["new"] * 4)
    with pytest.raises(MmhriError, match="values a frame"):
        w.add_episode({"observation.state": np.ones((4, 3))}, {"observation.images.cam": _frames(4, 1)}, ["new"] * 4)
    w.add_episode({"observation.state": np.zeros((3, 2))}, {"observation.images.cam": _frames(3, 2)}, ["two"] * 3)
    w.close()
    r = LeRobotReader(tmp_path / "ds")
    assert r.info["total_episodes"] == 2 and r.info["total_frames"] == 7 and len(r.data) == 7
    assert r.tasks["task_index"].tolist() == [0, 1] and r.task(1) == "two"  # "new" never became a task
    assert len(r.video_frames(1, "observation.images.cam")) == 3


def test_unknown_codec_is_one_clear_error(tmp_path):
    with pytest.raises(MmhriError, match="video codec must be one of"):
        LeRobotWriter(tmp_path / "ds", 10, FEATURES, robot_type="test", video_codec="mjpeg")
    assert not (tmp_path / "ds").exists()
