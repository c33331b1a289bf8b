"""The sharded store: many short episodes in a few files read back exactly as one file each."""

import json

import numpy as np
import pytest

from mmhri.data.format import Dataset, DatasetWriter
from mmhri.errors import MmhriError
from mmhri.perception.data import SplitTensors


def _episode(rng: np.random.Generator, n: int, k: int, rd: bool) -> dict[str, np.ndarray]:
    valid = rng.random((n, k)) < 0.6
    out = {
        "points": (rng.normal(size=(n, k, 5)) * valid[..., None]).astype(np.float32),
        "points_valid": valid,
        "action": rng.integers(0, 3, n).astype(np.int8),
        "root_m": rng.normal(size=(n, 3)).astype(np.float32),
    }
    if rd:
        out["rd"] = rng.normal(60, 5, (n, 6, 4)).astype(np.float16).astype(np.float32)
    return out


def _write(root, episodes, shard_episodes):
    w = DatasetWriter(root, classes=["a", "b", "c"], frame_rate_hz=10.0, shard_episodes=shard_episodes)
    for i, arrays in enumerate(episodes):
        w.add_episode(f"ep{i:03d}", arrays, split="train" if i % 3 else "test", subject=f"S{i % 4}")
    w.close()
    return Dataset(root)


@pytest.mark.parametrize("rd", [False, True])
def test_sharded_store_equals_the_per_episode_store(tmp_path, rd):
    rng = np.random.default_rng(0)
    # short takes of different lengths and point counts (K differs: padded inside a shard, cut on load)
    episodes = [_episode(rng, int(rng.integers(1, 9)), int(rng.choice([5, 8])), rd) for _ in range(23)]
    one = _write(tmp_path / "files", episodes, 0)
    many = _write(tmp_path / "shards", episodes, 10)
    assert sorted(p.name for p in (tmp_path / "shards/shards").iterdir()) == [
        "shard-00000.h5",
        "shard-00001.h5",
        "shard-00002.h5",
    ]
    assert not (tmp_path / "shards/episodes").exists() and one.splits == many.splits
    for ep in one.episodes():
        a, b = one.load(ep), many.load(ep)
        assert sorted(a) == sorted(b)
        for key in a:
            assert a[key].dtype == b[key].dtype and np.array_equal(a[key], b[key]), (ep, key)
        assert many.meta(ep)["n_frames"] == len(a["action"])
        assert sorted(many.load(ep, keys=("action",))) == ["action"]
    if rd:
        assert isinstance(many._shard("shards/shard-00001.h5")["rd"], np.memmap)  # RD maps memory-mapped
    # the training tensors see the same data
    ta, tb = SplitTensors(one, "train", 8, need_rd=rd), SplitTensors(many, "train", 8, need_rd=rd)
    assert ta.n_frames == tb.n_frames and np.array_equal(ta.points.numpy(), tb.points.numpy())


def test_a_shard_holds_one_set_of_arrays_and_extending_adds_shards(tmp_path):
    rng = np.random.default_rng(1)
    with_root = [_episode(rng, 3, 4, False) for _ in range(3)]
    without = [{k: v for k, v in _episode(rng, 2, 4, False).items() if k != "root_m"} for _ in range(2)]
    ds = _write(tmp_path / "ds", [*with_root, *without], 100)
    assert [ds.meta(f"ep{i:03d}")["file"] for i in range(5)] == ["shards/shard-00000.h5"] * 3 + [
        "shards/shard-00001.h5"
    ] * 2
    assert "root_m" not in ds.load("ep004") and "root_m" in ds.load("ep000")
    w = DatasetWriter(tmp_path / "ds", classes=["a", "b", "c"], frame_rate_hz=10.0, shard_episodes=100)
    w.extend(["new000"])
    w.add_episode("new000", _episode(rng, 4, 4, False), split="train")
    w.close()
    ds = Dataset(tmp_path / "ds")
    assert ds.meta("new000")["file"] == "shards/shard-00002.h5" and len(ds.load("new000")["action"]) == 4
    assert np.array_equal(ds.load("ep001")["points"], with_root[1]["points"])  # the old shards untouched


def test_a_shard_that_disagrees_with_the_manifest_is_one_clear_error(tmp_path):
    rng = np.random.default_rng(2)
    _write(tmp_path / "ds", [_episode(rng, 3, 4, False) for _ in range(4)], 10)
    manifest = json.loads((tmp_path / "ds/manifest.json").read_text())
    manifest["episodes"][1]["n_frames"] = 7
    (tmp_path / "ds/manifest.json").write_text(json.dumps(manifest))
    with pytest.raises(MmhriError, match="not where the manifest says"):
        Dataset(tmp_path / "ds").load("ep001")
    (tmp_path / "ds/shards/shard-00000.h5").write_bytes(b"not hdf5")
    with pytest.raises(MmhriError, match="corrupt shard"):
        Dataset(tmp_path / "ds").load("ep000")
    with pytest.raises(MmhriError, match="shard_episodes"):
        DatasetWriter(tmp_path / "x", classes=["a"], shard_episodes=-1)


@pytest.mark.parametrize("n_frames", [1, 256, 700])
def test_threaded_gzip_chunks_are_what_h5pys_own_filters_write(tmp_path, monkeypatch, n_frames):
    import h5py

    from mmhri.data import format as fmt

    rng = np.random.default_rng(1)
    valid = rng.random((n_frames, 7)) < 0.5
    points = (rng.normal(size=(n_frames, 7, 5)) * valid[..., None]).astype(np.float32)
    arrays = {"points": points, "points_valid": valid}
    monkeypatch.setattr(fmt, "GZIP_THREADS", 3)
    with h5py.File(tmp_path / "threaded.h5", "w") as f:
        for k, v in arrays.items():
            fmt.write_gzip_frames(f, k, v)
    with h5py.File(tmp_path / "h5py.h5", "w") as f:
        for k, v in arrays.items():
            f.create_dataset(k, data=v, chunks=(min(n_frames, fmt.POINT_CHUNK_FRAMES), *v.shape[1:]), **fmt.GZIP)
    with h5py.File(tmp_path / "threaded.h5") as a, h5py.File(tmp_path / "h5py.h5") as b:
        for k, v in arrays.items():
            assert (a[k].compression, a[k].compression_opts, a[k].shuffle) == ("gzip", 1, True)
            np.testing.assert_array_equal(a[k][:], v)
            n_chunks = -(-n_frames // a[k].chunks[0])
            assert a[k].id.get_num_chunks() == n_chunks
            for i in range(n_chunks):  # the edge chunk too
                offset = (i * a[k].chunks[0],) + (0,) * (v.ndim - 1)
                assert a[k].id.read_direct_chunk(offset) == b[k].id.read_direct_chunk(offset)
