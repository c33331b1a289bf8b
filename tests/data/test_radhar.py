import gzip
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from mmhri.data.format import Dataset
from mmhri.data.radhar import RADHAR_CLASSES, read_frames

RADHAR = Path(__file__).resolve().parents[3] / "shared" / "data" / "radhar"

BLOCK = """header: 
  seq: {seq}
  stamp: 
    secs: 1561686184
    nsecs: 612307393
  frame_id: "ti_mmwave"
point_id: {pid}
x: {x}
y: {y}
z: {z}
range: 1.0
velocity: {v}
doppler_bin: 8
bearing: 10.0
intensity: {i}
---
"""


def _write(path, frames):
    text = ""
    seq = 0
    for pts in frames:
        for pid, (x, y, z, v, i) in enumerate(pts):
            text += BLOCK.format(seq=seq, pid=pid, x=x, y=y, z=z, v=v, i=i)
            seq += 1
    with gzip.open(path, "wt") as f:
        f.write(text)


def test_reader_splits_frames_and_converts_ros_axes(tmp_path):
    path = tmp_path / "a.txt.gz"
    _write(path, [[(2.0, 0.5, 0.1, -0.3, 30.0), (2.1, -0.4, 0.2, 0.0, 31.0)], [(1.5, 0.0, -0.2, 0.25, 28.5)]])
    frames = read_frames(path)
    assert [len(f) for f in frames] == [2, 1]
    # ROS x forward, y left -> mmHRI x right (= -y), y boresight (= x)
    np.testing.assert_allclose(frames[0][0], [-0.5, 2.0, 0.1, -0.3, 30.0], rtol=1e-6)
    np.testing.assert_allclose(frames[1][0], [0.0, 1.5, -0.2, 0.25, 28.5], rtol=1e-6)


@pytest.mark.skipif(not RADHAR.is_dir(), reason="the shared RadHAR data is not beside this checkout")
def test_real_radhar_files_parse_to_sparse_clouds():
    f = sorted((RADHAR / "Test" / "boxing").glob("*.txt.gz"))[0]
    frames = read_frames(f)
    counts = np.array([len(x) for x in frames])
    assert len(frames) > 100 and 5 < np.median(counts) < 64
    pts = np.concatenate(frames)
    assert np.percentile(pts[:, 1], 50) > 0.5  # people stand in front of the radar (+y)


def test_import_to_dataset_format(tmp_path):
    root = tmp_path / "radhar"
    for split in ("Train", "Test"):
        for c in RADHAR_CLASSES[:2]:
            (root / split / c).mkdir(parents=True)
            _write(root / split / c / f"{c}_1.txt.gz", [[(2.0, 0.1 * k, 0.0, 0.1, 30.0 + k) for k in range(3)]] * 6)
    res = subprocess.run(
        [
            sys.executable,
            "-m",
            "mmhri.cli",
            "data",
            "import-radhar",
            str(root),
            "-o",
            str(tmp_path / "ds"),
            "--stride",
            "2",
            "--max-points",
            "2",
        ],
        capture_output=True,
        text=True,
    )
    assert res.returncode == 0, res.stderr
    ds = Dataset(tmp_path / "ds")
    assert ds.classes == list(RADHAR_CLASSES) and set(ds.splits) == {"train", "test"}
    a = ds.load(ds.episodes("train")[0])
    assert a["points"].shape == (3, 2, 5) and a["points_valid"].all() and "rd" not in a
    assert a["points"][0, 0, 4] == pytest.approx(32.0)  # the strongest points are kept
