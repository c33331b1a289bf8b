"""RadHAR (Singh et al., mmNets 2019): real TI mmWave point clouds of five activities.

The files are the ti_mmwave_rospkg text dumps (`*.txt` or `*.txt.gz`): blocks separated by
`---`, one point per block with `point_id` (0 starts a new frame), `x`, `y`, `z` (x forward from
the antenna, y left, z up), `velocity`, `intensity`. `read_frames` returns the frames in mmHRI's
radar frame (x right, y boresight, z up): x_mmhri = −y_ros, y_mmhri = x_ros.
"""

from __future__ import annotations

import gzip
import re
from pathlib import Path

import numpy as np

from mmhri.dsp.pointcloud import POINT_COLUMNS
from mmhri.errors import MmhriError

RADHAR_CLASSES = ("boxing", "jack", "jump", "squats", "walk")
RADHAR_FRAME_RATE_HZ = 30.0  # the ti_mmwave_rospkg recordings (~30 frames/s)
_NUM = r"(-?[0-9.eE+-]+)"
_POINT = re.compile(
    r"point_id:\s*(\d+)\s*\n\s*x:\s*"
    + _NUM
    + r"\s*\n\s*y:\s*"
    + _NUM
    + r"\s*\n\s*z:\s*"
    + _NUM
    + r"[\s\S]*?velocity:\s*"
    + _NUM
    + r"[\s\S]*?intensity:\s*"
    + _NUM
)


def read_frames(path: str | Path) -> list[np.ndarray]:
    """Frames of one RadHAR file, each float32 [n_points, 5]: x, y, z (m), velocity (m/s), intensity (dB)."""
    path = Path(path)
    try:
        raw = gzip.open(path, "rt").read() if path.suffix == ".gz" else path.read_text()
    except FileNotFoundError:
        raise MmhriError(f"{path}: no such file") from None
    except (OSError, EOFError) as e:
        raise MmhriError(f"{path}: cannot read ({e})") from None
    rows = np.array(_POINT.findall(raw), dtype=np.float64)
    if rows.size == 0:
        return []
    pid = rows[:, 0].astype(int)
    pts = np.stack([-rows[:, 2], rows[:, 1], rows[:, 3], rows[:, 4], rows[:, 5]], axis=1).astype(np.float32)
    starts = np.flatnonzero(pid == 0)
    if starts.size == 0 or starts[0] != 0:
        starts = np.concatenate([[0], starts])
    return np.split(pts, starts[1:])


def list_files(root: str | Path, split: str = "Train") -> list[tuple[Path, int]]:
    """(file, class index) of a RadHAR split directory (`Train` or `Test`)."""
    base = Path(root) / split
    if not base.is_dir():
        raise MmhriError(f"{base}: not a RadHAR split directory")
    out = []
    for ci, name in enumerate(RADHAR_CLASSES):
        for f in sorted((base / name).glob("*.txt*")):
            out.append((f, ci))
    return out


def import_radhar(
    root: str | Path, out_dir: str | Path, max_points: int = 64, stride: int = 1, on_file=None, shard_episodes: int = 0
) -> Path:
    """Convert RadHAR (Train and Test) into the mmHRI dataset format: one episode per file,
    point clouds only (no RD maps, no pose), splits `train` and `test`, classes RADHAR_CLASSES.

    `stride` keeps every n-th frame (3: ~10 frames/s like mmHRI's radar). Frames with more than
    `max_points` points keep the strongest ones.
    """
    from mmhri.data.format import DatasetWriter

    w = DatasetWriter(
        out_dir,
        classes=RADHAR_CLASSES,
        info={"source": "RadHAR (nesl/RadHAR, Data/)", "stride": stride, "max_points": max_points},
        frame_rate_hz=RADHAR_FRAME_RATE_HZ / stride,
        shard_episodes=shard_episodes,
    )
    for split in ("Train", "Test"):
        for k, (path, cls) in enumerate(list_files(root, split)):
            frames = read_frames(path)[::stride]
            if not frames:
                continue
            pts = np.zeros((len(frames), max_points, len(POINT_COLUMNS)), np.float32)
            valid = np.zeros((len(frames), max_points), bool)
            for i, f in enumerate(frames):
                if len(f) > max_points:
                    f = f[np.argsort(f[:, 4])[::-1][:max_points]]
                pts[i, : len(f)], valid[i, : len(f)] = f, True
            name = path.name.split(".")[0].strip("_")
            w.add_episode(
                f"{split.lower()}_{RADHAR_CLASSES[cls]}_{k:03d}",
                {"points": pts, "points_valid": valid, "action": np.full(len(frames), cls, np.int8)},
                split=split.lower(),
                subject=name,
                scene="radhar",
            )
            if on_file:
                on_file()
    w.close()
    return Path(out_dir)
