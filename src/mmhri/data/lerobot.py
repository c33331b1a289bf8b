"""Writing LeRobot v3.0 datasets (the format LeRobot and openpi's LeRobot data loaders read).

    DIR/meta/info.json                                     codebase_version "v3.0", fps, features, paths
    DIR/meta/tasks.parquet                                 task text (index) -> task_index
    DIR/meta/episodes/chunk-000/file-000.parquet           one row per episode: length, tasks, where its
                                                           rows and video segments are, per-episode stats
    DIR/meta/stats.json                                    per-feature min, max, mean, std, count
    DIR/data/chunk-000/file-000.parquet                    one row per frame: state, action, extras,
                                                           timestamp, frame_index, episode_index, index,
                                                           task_index
    DIR/videos/<camera key>/chunk-000/file-000.mp4         every episode's frames back to back (AV1,
                                                           yuv420p, a key frame every 2 frames, as
                                                           LeRobot encodes); an episode's segment is
                                                           [from_timestamp, to_timestamp) in its row

Written with pyarrow and PyAV, the libraries LeRobot itself uses (the `lerobot` package pins
torch < 2.11 and cannot be installed beside this project; `docs/demos.md` says how the result is
read back and checked). One file per chunk is enough for the datasets this project records (the
data file stays far under LeRobot's 100 MB per file); a larger recording starts a new file index.
"""

from __future__ import annotations

import json
import os
import shutil
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from mmhri.errors import MmhriError

if TYPE_CHECKING:
    import pandas as pd

CODEBASE_VERSION = "v3.0"
DATA_PATH = "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
VIDEO_PATH = "videos/{video_key}/chunk-{chunk_index:03d}/file-{file_index:03d}.mp4"
EPISODES_PATH = "meta/episodes/chunk-000/file-000.parquet"
INDEX_FEATURES = {  # what every LeRobot frame carries
    "timestamp": {"dtype": "float32", "shape": [1], "names": None},
    "frame_index": {"dtype": "int64", "shape": [1], "names": None},
    "episode_index": {"dtype": "int64", "shape": [1], "names": None},
    "index": {"dtype": "int64", "shape": [1], "names": None},
    "task_index": {"dtype": "int64", "shape": [1], "names": None},
}
VIDEO_PIX_FMT, VIDEO_GOP = "yuv420p", 2  # as LeRobot encodes: 4:2:0, a key frame every 2 frames
# The codecs LeRobot writes and reads (its `vcodec`): name in info.json -> (FFmpeg encoder, options).
# h264 (libx264, ultrafast) costs ~0.5 ms of one core per 224 x 224 frame, AV1 (SVT-AV1 at its
# fastest preset, LeRobot's default) ~2.6 ms; on the rendered tables both reach ~44 dB PSNR.
VIDEO_CODECS = {
    "h264": ("libx264", {"preset": "ultrafast", "crf": "23", "threads": "1"}),
    "av1": ("libsvtav1", {"preset": "12", "crf": "30"}),
}
DEFAULT_VIDEO_CODEC = "h264"


@dataclass
class _Episode:
    index: int
    length: int
    tasks: list[str]
    from_index: int
    video_from_s: float
    stats: dict = field(default_factory=dict)


def _stats(x: np.ndarray) -> dict[str, list]:
    """LeRobot's per-feature statistics over frames (axis 0); images per channel, in [0, 1]."""
    x = np.asarray(x, np.float64)
    count = int(x.shape[0])
    shape, axis = (x.shape[1:], 0) if x.ndim != 4 else ((-1, 1, 1), 1)
    if x.ndim == 4:  # video frames [T, H, W, C] -> per channel: [C, T*H*W], each row contiguous
        x = np.ascontiguousarray(np.moveaxis(x, -1, 0).reshape(x.shape[-1], -1))
    return {
        "min": np.min(x, axis=axis).reshape(shape).tolist(),
        "max": np.max(x, axis=axis).reshape(shape).tolist(),
        "mean": np.mean(x, axis=axis).reshape(shape).tolist(),
        "std": np.std(x, axis=axis).reshape(shape).tolist(),
        "count": [count],
    }


def _merge(a: dict, b: dict) -> dict:
    """Statistics of two disjoint sets of frames from theirs (counts weight the moments)."""
    na, nb = a["count"][0], b["count"][0]
    ma, mb = np.asarray(a["mean"]), np.asarray(b["mean"])
    mean = (na * ma + nb * mb) / (na + nb)
    var = (
        na * (np.asarray(a["std"]) ** 2 + (ma - mean) ** 2) + nb * (np.asarray(b["std"]) ** 2 + (mb - mean) ** 2)
    ) / (na + nb)
    return {
        "min": np.minimum(a["min"], b["min"]).tolist(),
        "max": np.maximum(a["max"], b["max"]).tolist(),
        "mean": mean.tolist(),
        "std": np.sqrt(var).tolist(),
        "count": [na + nb],
    }


class LeRobotWriter:
    """Builds a LeRobot v3.0 dataset episode by episode; `close()` writes the metadata.

    `features`: the non-index features, LeRobot style — {"observation.state": {"dtype": "float32",
    "shape": [14], "names": [...]}, "observation.images.cam_high": {"dtype": "video", "shape":
    [224, 224, 3], "names": ["height", "width", "channels"]}, ...}. A frame's task is its text;
    the task table is built from the texts seen.
    """

    def __init__(
        self, root: str | Path, fps: int, features: dict, robot_type: str, video_codec: str = DEFAULT_VIDEO_CODEC
    ):
        import av  # noqa: F401  (fail here, before any work, when the extra is missing)
        import pyarrow  # noqa: F401

        if video_codec not in VIDEO_CODECS:
            raise MmhriError(f"video codec must be one of {', '.join(VIDEO_CODECS)}, got {video_codec!r}")
        self.video_codec = video_codec
        self.root = Path(root)
        if self.root.exists() and any(self.root.iterdir()):
            raise MmhriError(f"{self.root}: exists and is not empty (nothing was overwritten)")
        self.fps, self.robot_type = int(fps), robot_type
        self.features = {**features, **INDEX_FEATURES}
        self.video_keys = [k for k, f in features.items() if f["dtype"] == "video"]
        self.columns = [k for k, f in self.features.items() if f["dtype"] != "video"]
        self.tasks: dict[str, int] = {}
        self.episodes: list[_Episode] = []
        self.stats: dict[str, dict] = {}
        self._rows: dict[str, list[np.ndarray]] = {k: [] for k in self.columns}
        self._frames = 0
        self._video_s = 0.0
        self._videos = {}
        self._tmp = self.root.parent / f".{self.root.name}.partial"
        if self._tmp.exists():
            shutil.rmtree(self._tmp)
        self._tmp.mkdir(parents=True)

    def _video(self, key: str):
        import av

        if key not in self._videos:
            path = self._tmp / VIDEO_PATH.format(video_key=key, chunk_index=0, file_index=0)
            path.parent.mkdir(parents=True, exist_ok=True)
            h, w = self.features[key]["shape"][:2]
            container = av.open(str(path), "w")
            os.environ.setdefault("SVT_LOG", "1")  # SVT-AV1 prints its configuration at info level
            encoder, options = VIDEO_CODECS[self.video_codec]
            stream = container.add_stream(encoder, rate=self.fps, options={"g": str(VIDEO_GOP), **options})
            assert isinstance(stream, av.VideoStream)  # a video encoder gives a video stream
            stream.width, stream.height, stream.pix_fmt = w, h, VIDEO_PIX_FMT
            self._videos[key] = (container, stream)
        return self._videos[key]

    def add_episode(
        self, data: dict[str, np.ndarray], videos: Mapping[str, Sequence[np.ndarray] | np.ndarray], tasks: list[str]
    ) -> int:
        """One episode: `data` [T, ...] per non-index feature, `videos` uint8 [T, H, W, 3] per camera
        key (or [T, H, W, 4]: RGB and an unused byte), `tasks` the task text of every frame.
        Returns the episode index."""
        import av

        n = len(tasks)
        missing = sorted(set(self.columns) - set(INDEX_FEATURES) - set(data)) + sorted(
            set(self.video_keys) - set(videos)
        )
        if missing:
            raise MmhriError(f"episode without {', '.join(missing)}")
        for k, v in [*data.items(), *videos.items()]:
            if len(v) != n:
                raise MmhriError(f"{k}: {len(v)} frames, the tasks have {n}")
        ep = len(self.episodes)
        task_ids = dict(self.tasks)  # new texts get the next indices (kept once the episode is accepted)
        for t in tasks:
            task_ids.setdefault(t, len(task_ids))
        index = {
            "timestamp": (np.arange(n) / self.fps).astype(np.float32),
            "frame_index": np.arange(n, dtype=np.int64),
            "episode_index": np.full(n, ep, np.int64),
            "index": self._frames + np.arange(n, dtype=np.int64),
            "task_index": np.array([task_ids[t] for t in tasks], np.int64),
        }
        columns = {}  # every check before anything is kept: a refused episode leaves the dataset as it was
        for k in self.columns:
            v = np.asarray(index[k] if k in index else data[k], dtype=self.features[k]["dtype"]).reshape(n, -1)
            if v.shape[1] != int(np.prod(self.features[k]["shape"])):
                raise MmhriError(f"{k}: {v.shape[1]} values a frame, the feature has shape {self.features[k]['shape']}")
            columns[k] = v
        for key in self.video_keys:  # an array or a list of frames: encoded one by one, never stacked
            want = tuple(self.features[key]["shape"])
            for img in videos[key]:
                if img.dtype != np.uint8 or img.shape not in (want, (*want[:2], 4)):
                    raise MmhriError(f"{key}: frames must be uint8 {list(want)}, got {img.dtype} {list(img.shape)}")
        self.tasks = task_ids
        stats = {}
        for k, v in columns.items():
            self._rows[k].append(v)
            stats[k] = _stats(v)
        for key in self.video_keys:
            frames = videos[key]
            container, stream = self._video(key)
            for img in frames:
                pixel_format = "rgb24" if img.shape[-1] == 3 else "rgba"  # rgba: the 4th byte is not encoded
                for packet in stream.encode(av.VideoFrame.from_ndarray(img, format=pixel_format)):
                    container.mux(packet)
            # LeRobot's image statistics: ~100 frames, downsampled, per channel in [0, 1]
            sample = np.stack([img[::2, ::2, :3] for img in frames[:: max(1, n // 100)]])
            stats[key] = _stats(sample / np.float32(255.0))
        self.episodes.append(_Episode(ep, n, sorted(set(tasks), key=tasks.index), self._frames, self._video_s, stats))
        for k, s in stats.items():
            self.stats[k] = _merge(self.stats[k], s) if k in self.stats else s
        self._frames += n
        self._video_s += n / self.fps
        return ep

    def close(self) -> Path:
        """Flush the videos, write data, episodes, tasks, stats and info; the dataset appears in one rename."""
        import pandas as pd
        import pyarrow as pa
        import pyarrow.parquet as pq

        for container, stream in self._videos.values():
            for packet in stream.encode():
                container.mux(packet)
            container.close()
        columns = {}
        for k in self.columns:
            v = np.concatenate(self._rows[k]) if self._rows[k] else np.zeros((0, 1))
            flat = pa.array(v.ravel(), type=pa.from_numpy_dtype(np.dtype(self.features[k]["dtype"])))
            columns[k] = (
                flat
                if v.shape[1] == 1 and self.features[k]["shape"] == [1]
                else (pa.FixedSizeListArray.from_arrays(flat, v.shape[1]))
            )
        data = pa.table(columns)
        path = self._tmp / DATA_PATH.format(chunk_index=0, file_index=0)
        path.parent.mkdir(parents=True, exist_ok=True)
        pq.write_table(data, path)
        rows = []
        for e in self.episodes:
            row = {
                "episode_index": e.index,
                "tasks": e.tasks,
                "length": e.length,
                "data/chunk_index": 0,
                "data/file_index": 0,
                "dataset_from_index": e.from_index,
                "dataset_to_index": e.from_index + e.length,
            }
            for key in self.video_keys:
                row[f"videos/{key}/chunk_index"] = 0
                row[f"videos/{key}/file_index"] = 0
                row[f"videos/{key}/from_timestamp"] = e.video_from_s
                row[f"videos/{key}/to_timestamp"] = e.video_from_s + e.length / self.fps
            row["meta/episodes/chunk_index"], row["meta/episodes/file_index"] = 0, 0
            for k, s in e.stats.items():
                for name, v in s.items():
                    row[f"stats/{k}/{name}"] = np.asarray(v).ravel().tolist()
            rows.append(row)
        (self._tmp / "meta/episodes/chunk-000").mkdir(parents=True, exist_ok=True)
        pd.DataFrame(rows).to_parquet(self._tmp / EPISODES_PATH)
        tasks = pd.DataFrame({"task_index": list(self.tasks.values())}, index=pd.Index(list(self.tasks), name="task"))
        tasks.to_parquet(self._tmp / "meta/tasks.parquet")
        (self._tmp / "meta/stats.json").write_text(json.dumps(self.stats, indent=1))
        features = json.loads(json.dumps(self.features))
        for key in self.video_keys:
            h, w, c = features[key]["shape"]
            features[key]["info"] = {
                "video.height": h,
                "video.width": w,
                "video.codec": self.video_codec,
                "video.pix_fmt": VIDEO_PIX_FMT,
                "video.is_depth_map": False,
                "video.fps": self.fps,
                "video.channels": c,
                "has_audio": False,
            }
        info = {
            "codebase_version": CODEBASE_VERSION,
            "robot_type": self.robot_type,
            "total_episodes": len(self.episodes),
            "total_frames": self._frames,
            "total_tasks": len(self.tasks),
            "chunks_size": 1000,
            "data_files_size_in_mb": 100,
            "video_files_size_in_mb": 200,
            "fps": self.fps,
            "splits": {"train": f"0:{len(self.episodes)}"},
            "data_path": DATA_PATH,
            "video_path": VIDEO_PATH if self.video_keys else None,
            "features": features,
        }
        (self._tmp / "meta/info.json").write_text(json.dumps(info, indent=4))
        if self.root.exists():
            self.root.rmdir()  # checked empty at the start
        os.replace(self._tmp, self.root)
        return self.root


class LeRobotReader:
    """Reads a LeRobot v3.0 dataset as LeRobot does (info, tasks, episodes from parquet; an
    episode's rows by its index range; its video frames from its timestamp segment)."""

    def __init__(self, root: str | Path):
        import pandas as pd

        self.root = Path(root)
        self.info = json.loads((self.root / "meta/info.json").read_text())
        if self.info.get("codebase_version") != CODEBASE_VERSION:
            raise MmhriError(f"{root}: LeRobot codebase_version {self.info.get('codebase_version')}, not v3.0")
        self.tasks = pd.read_parquet(self.root / "meta/tasks.parquet")
        self.episodes = pd.concat(
            [pd.read_parquet(p) for p in sorted((self.root / "meta/episodes").rglob("*.parquet"))], ignore_index=True
        )
        self.data = pd.concat(
            [pd.read_parquet(p) for p in sorted((self.root / "data").rglob("*.parquet"))], ignore_index=True
        )
        self.stats = json.loads((self.root / "meta/stats.json").read_text())

    def episode(self, i: int) -> pd.DataFrame:
        row = self.episodes.iloc[i]
        return self.data.iloc[int(row["dataset_from_index"]) : int(row["dataset_to_index"])]

    def task(self, task_index: int) -> str:
        return str(self.tasks.index[(self.tasks["task_index"] == task_index).to_numpy()][0])

    def video_files(self, key: str) -> list[Path]:
        """The camera's video files in the order of the episodes they hold."""
        files: list[Path] = []
        chunks = self.episodes[f"videos/{key}/chunk_index"].to_numpy()
        indices = self.episodes[f"videos/{key}/file_index"].to_numpy()
        for chunk, index in zip(chunks, indices, strict=True):
            path = self.root / self.info["video_path"].format(
                video_key=key, chunk_index=int(chunk), file_index=int(index)
            )
            if path not in files:
                files.append(path)
        return files

    def iter_video(self, key: str) -> Iterator[np.ndarray]:
        """Every frame of the camera, uint8 [H, W, 3], in dataset index order, each video file
        decoded once (an episode's `video_frames` decodes its whole file to find its segment)."""
        import av

        for path in self.video_files(key):
            with av.open(str(path)) as container:
                stream = container.streams.video[0]
                stream.thread_type = "AUTO"
                for frame in container.decode(stream):
                    yield frame.to_ndarray(format="rgb24")

    def video_frames(self, i: int, key: str) -> np.ndarray:
        """uint8 [T, H, W, 3]: the frames of episode i's segment of the camera's video."""
        import av

        row = self.episodes.iloc[i]
        path = self.root / self.info["video_path"].format(
            video_key=key,
            chunk_index=int(row[f"videos/{key}/chunk_index"]),
            file_index=int(row[f"videos/{key}/file_index"]),
        )
        t0, t1 = float(row[f"videos/{key}/from_timestamp"]), float(row[f"videos/{key}/to_timestamp"])
        out = []
        with av.open(str(path)) as container:
            stream = container.streams.video[0]
            for frame in container.decode(stream):
                base = stream.time_base
                t = float(frame.pts * base) if frame.pts is not None and base is not None else 0.0
                if t0 - 0.5 / self.info["fps"] <= t < t1 - 0.5 / self.info["fps"]:
                    out.append(frame.to_ndarray(format="rgb24"))
        return np.stack(out)
