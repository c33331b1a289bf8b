"""The mmHRI dataset format: a directory with `manifest.json` and the episodes in HDF5 files —
one file per episode, or many short episodes per shard file.

    DIR/manifest.json
    DIR/episodes/<episode_id>.h5          one episode a file (generated and recorded episodes)
    DIR/shards/shard-<NNNNN>.h5           many episodes a file (imports of many short takes)

Episode file (HDF5; RD maps chunked per frame, points in chunks of 256 frames, gzip level 1 with
the shuffle filter but for RD):

    rd            float16 [frames, range, doppler]  RD map in dB (optional: point-cloud-only data)
    points        float32 [frames, K, 5]            x, y, z (m), velocity (m/s), energy (dB)
    points_valid  bool    [frames, K]
    action        int8    [frames]                  index into manifest "classes"
    root_m        float32 [frames, 3]               pelvis, radar frame (optional)
    joints_m      float32 [frames, 8, 3]            manifest "joints" order, radar frame (optional)
    frame_complete bool   [frames]
    timestamp_s   float64 [frames]
    attrs: subject, scene, seed

Shard file (`DatasetWriter(..., shard_episodes=N)`): the same arrays, the episodes of the shard
concatenated along frames (points padded to the shard's widest K with invalid rows), plus
`episode_start` int64 [episodes + 1] (episode j is frames episode_start[j]:episode_start[j+1])
and `episode_points` int32 [episodes] (each episode's own K); attrs: `episode_ids` (JSON). RD
maps are stored contiguous and uncompressed, so a reader memory-maps them; the rest is read
once per shard. A manifest entry of a sharded episode names its `file` and its `shard_row` j.
Readers see no difference: `Dataset.load` returns the same arrays either way.

The manifest holds what is common: the format version, the radar configuration (.cfg text), the
class and joint names, the range and velocity axes of the RD maps, the DSP options, the splits
(name -> episode ids), the frame rate (`frame_rate_hz`) and per-episode metadata. Windows (RDT,
point stacks) are cut at load time, never stored. `float16` keeps RD maps to ±0.06 dB at 100 dB,
half the size of float32.
"""

from __future__ import annotations

import json
import os
import zlib
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path

import h5py
import numpy as np

from mmhri.cluster import cpu_count
from mmhri.errors import MmhriError

FORMAT_NAME = "mmhri-dataset"
FORMAT_VERSION = 1
REQUIRED = ("points", "points_valid", "action")
POINT_CHUNK_FRAMES = 256
# Every array but the RD maps: gzip (an HDF5 standard filter any reader has) at level 1 with the
# byte shuffle: the size of level 4 (the padding of unused point rows is what compresses) at 2/3
# of its write time.
GZIP = {"compression": "gzip", "compression_opts": 1, "shuffle": True}
GZIP_THREADS = min(4, cpu_count())  # chunks compressed at once by `write_gzip_frames`
OPTIONAL = ("rd", "root_m", "joints_m", "frame_complete", "timestamp_s")
_DTYPES = {
    "rd": np.float16,
    "points": np.float32,
    "points_valid": bool,
    "action": np.int8,
    "root_m": np.float32,
    "joints_m": np.float32,
    "frame_complete": bool,
    "timestamp_s": np.float64,
}


def manifest_frame_rate_hz(manifest: dict) -> float | None:
    """Frames per second of a dataset's episodes: the manifest's, else its radar configuration's
    (datasets written before the field existed); None when neither says."""
    if manifest.get("frame_rate_hz"):
        return float(manifest["frame_rate_hz"])
    if manifest.get("radar_cfg"):
        from mmhri.radar.cfg import parse_cfg_text

        return 1.0 / parse_cfg_text(manifest["radar_cfg"]).frame_period_s
    return None


@dataclass
class EpisodeMeta:
    id: str
    n_frames: int
    subject: str = ""
    scene: str = ""
    seed: int = 0
    extra: dict = field(default_factory=dict)

    def as_dict(self) -> dict:
        d = {"id": self.id, "n_frames": self.n_frames, "subject": self.subject, "scene": self.scene, "seed": self.seed}
        d.update(self.extra)
        return d


def h5_array(f: h5py.File | h5py.Group, key: str) -> h5py.Dataset:
    """`f[key]` as an HDF5 dataset (not a group): one clear error for a malformed file."""
    node = f[key]
    if not isinstance(node, h5py.Dataset):
        raise MmhriError(f"{f.file.filename}: {key} is not an array")
    return node


def _checked_arrays(where: str, arrays: dict[str, np.ndarray]) -> int:
    """The frame count of an episode's arrays after checking their names and lengths."""
    missing = [k for k in REQUIRED if k not in arrays]
    if missing:
        raise MmhriError(f"episode {where}: missing arrays {missing}")
    unknown = set(arrays) - set(REQUIRED) - set(OPTIONAL)
    if unknown:
        raise MmhriError(f"episode {where}: unknown arrays {sorted(unknown)}")
    n = len(arrays["action"])
    for k, v in arrays.items():
        if len(v) != n:
            raise MmhriError(f"episode {where}: {k} has {len(v)} frames, action has {n}")
    return n


def _shuffled_deflate(chunk: np.ndarray) -> bytes:
    """One chunk as HDF5's shuffle + deflate filters store it: byte k of every element together
    (k = 0 .. itemsize − 1), then zlib at `GZIP`'s level."""
    planes = chunk.reshape(-1).view(np.uint8).reshape(-1, chunk.itemsize).T
    return zlib.compress(np.ascontiguousarray(planes).tobytes(), GZIP["compression_opts"])


def write_gzip_frames(f: h5py.File, key: str, v: np.ndarray) -> None:
    """`v` [frames, ...] as a gzip + shuffle dataset in chunks of `POINT_CHUNK_FRAMES` frames.

    The chunks are compressed on `GZIP_THREADS` threads (zlib releases the GIL) and stored as they
    are (`write_direct_chunk`): the file is byte for byte what h5py's own single-threaded filter
    pipeline writes, any HDF5 reader opens it, and a long import spends less time compressing.
    """
    frames = min(max(len(v), 1), POINT_CHUNK_FRAMES)
    chunk_shape = (frames, *v.shape[1:])
    n_chunks = -(-len(v) // frames)
    if n_chunks < 2 or GZIP_THREADS < 2:
        f.create_dataset(key, data=v, chunks=chunk_shape, **GZIP)
        return
    dset = f.create_dataset(key, shape=v.shape, dtype=v.dtype, chunks=chunk_shape, **GZIP)

    def chunk(i: int) -> np.ndarray:
        c = np.ascontiguousarray(v[i * frames : (i + 1) * frames])
        if len(c) < frames:  # HDF5 stores the edge chunk whole, the rows past the end as zeros
            c = np.concatenate([c, np.zeros((frames - len(c), *c.shape[1:]), c.dtype)])
        return c

    with ThreadPoolExecutor(GZIP_THREADS) as pool:
        blobs = pool.map(lambda i: _shuffled_deflate(chunk(i)), range(n_chunks))
        for i, blob in enumerate(blobs):
            dset.id.write_direct_chunk((i * frames,) + (0,) * (v.ndim - 1), blob)


def write_episode(
    path: str | Path, arrays: dict[str, np.ndarray], subject: str = "", scene: str = "", seed: int = 0
) -> int:
    """Write one episode file; returns its frame count. Arrays: REQUIRED plus any of OPTIONAL."""
    n = _checked_arrays(str(path), arrays)
    path = Path(path)
    tmp = path.with_suffix(".h5.tmp")
    with h5py.File(tmp, "w") as f:
        for k, v in arrays.items():
            v = np.asarray(v, dtype=_DTYPES[k])
            # RD maps: a frame per chunk (23 KB, uncompressed); points: blocks of frames (gzip works on
            # blocks, and per-frame chunks made writing a long recording 10x slower)
            if k == "rd":
                f.create_dataset(k, data=v, chunks=(1, *v.shape[1:]) if v.ndim > 1 else True)
            elif k in ("points", "points_valid"):
                write_gzip_frames(f, k, v)
            else:
                f.create_dataset(k, data=v, chunks=True, **GZIP)
        f.attrs["subject"], f.attrs["scene"], f.attrs["seed"] = subject, scene, int(seed)
    os.replace(tmp, path)
    return n


def write_shard(path: str | Path, episodes: list[tuple[str, dict[str, np.ndarray]]]) -> list[int]:
    """Write many episodes (id, arrays) into one shard file; returns their frame counts. Every
    episode of a shard has the same arrays and, but for the points' K, the same shapes."""
    path = Path(path)
    keys = set(episodes[0][1])
    counts = [_checked_arrays(f"{ep_id} ({path.name})", a) for ep_id, a in episodes]
    for ep_id, a in episodes:
        if set(a) != keys:
            raise MmhriError(f"shard {path.name}: episode {ep_id} has arrays {sorted(a)}, the first {sorted(keys)}")
    widest = max(np.shape(a["points"])[1] for _, a in episodes)
    columns: dict[str, list[np.ndarray]] = {k: [] for k in sorted(keys)}
    for _, a in episodes:
        for k in columns:
            v = np.asarray(a[k], dtype=_DTYPES[k])
            if k in ("points", "points_valid") and v.shape[1] < widest:
                pad = [(0, 0), (0, widest - v.shape[1])] + [(0, 0)] * (v.ndim - 2)
                v = np.pad(v, pad)  # zeros: invalid rows
            columns[k].append(v)
    tmp = path.with_suffix(".h5.tmp")
    path.parent.mkdir(parents=True, exist_ok=True)
    with h5py.File(tmp, "w") as f:
        for k, parts in columns.items():
            try:
                v = np.concatenate(parts)
            except ValueError:
                raise MmhriError(f"shard {path.name}: the episodes' {k} arrays differ in shape") from None
            if k == "rd":  # contiguous, uncompressed: memory-mapped by readers
                f.create_dataset(k, data=v)
            elif v.ndim > 1:
                write_gzip_frames(f, k, v)
            else:
                f.create_dataset(k, data=v, chunks=True, **GZIP)
        f.create_dataset("episode_start", data=np.concatenate([[0], np.cumsum(counts)]).astype(np.int64))
        f.create_dataset("episode_points", data=np.array([np.shape(a["points"])[1] for _, a in episodes], np.int32))
        f.attrs["episode_ids"] = json.dumps([ep_id for ep_id, _ in episodes])
    os.replace(tmp, path)
    return counts


class DatasetWriter:
    """Builds a dataset directory: episode files plus the manifest, written last (atomically).

    Any labelled recording can become a dataset::

        w = DatasetWriter(out_dir, classes=["static", "wave"], radar_cfg_text=cfg_text,
                          range_m=range_m, velocity_mps=velocity_mps)
        w.add_episode("rec01", arrays, split="train", subject="P1", scene="lab")
        w.close()

    `shard_episodes=N`: N episodes to a shard file instead of one file each (tens of thousands of
    short takes load in seconds, not minutes); episodes wait in memory until their shard is full.
    """

    def __init__(
        self,
        root: str | Path,
        classes,
        joints=(),
        radar_cfg_text: str = "",
        range_m=None,
        velocity_mps=None,
        dsp: dict | None = None,
        info: dict | None = None,
        frame_rate_hz: float | None = None,
        shard_episodes: int = 0,
    ):
        if shard_episodes < 0:
            raise MmhriError(f"shard_episodes must be >= 0 (0: a file per episode), got {shard_episodes}")
        self.root = Path(root)
        self.shard_episodes = shard_episodes
        self._pending: list[tuple[EpisodeMeta, str, dict[str, np.ndarray]]] = []
        (self.root / ("shards" if shard_episodes else "episodes")).mkdir(parents=True, exist_ok=True)
        self.manifest = {
            "format": FORMAT_NAME,
            "version": FORMAT_VERSION,
            "classes": list(classes),
            "joints": list(joints),
            "radar_cfg": radar_cfg_text,
            "range_m": None if range_m is None else np.asarray(range_m, float).tolist(),
            "velocity_mps": None if velocity_mps is None else np.asarray(velocity_mps, float).tolist(),
            "dsp": dsp or {},
            "frame_rate_hz": None if frame_rate_hz is None else float(frame_rate_hz),
            "info": info or {},
            "splits": {},
            "episodes": [],
        }

    def episode_path(self, episode_id: str) -> Path:
        return self.root / "episodes" / f"{episode_id}.h5"

    def extend(self, new_ids: list[str]) -> None:
        """Add to the dataset already in `root` instead of starting one: its manifest is kept (and
        rewritten at `close`); refused when it was made with another radar profile, DSP options or
        classes, or already holds one of `new_ids`."""
        old = Dataset(self.root).manifest
        for key, what in (("radar_cfg", "radar profile"), ("dsp", "DSP options"), ("classes", "classes")):
            if old.get(key) != self.manifest[key]:
                raise MmhriError(
                    f"{self.root}: the dataset was made with another radar profile, DSP options or classes "
                    f"(its {what} differ); cannot extend it"
                )
        clash = sorted(set(new_ids) & {e["id"] for e in old["episodes"]})
        if clash:
            raise MmhriError(
                f"{self.root}: already has episodes {', '.join(clash[:3])}{' ...' if len(clash) > 3 else ''}"
            )
        self.manifest = old

    def add_episode(
        self,
        episode_id: str,
        arrays: dict[str, np.ndarray],
        split: str,
        subject: str = "",
        scene: str = "",
        seed: int = 0,
        **extra,
    ) -> None:
        if not self.shard_episodes:
            n = write_episode(self.episode_path(episode_id), arrays, subject, scene, seed)
            self.register(EpisodeMeta(episode_id, n, subject, scene, seed, extra), split)
            return
        n = _checked_arrays(episode_id, arrays)
        if self._pending and set(arrays) != set(self._pending[0][2]):
            self._flush_shard()  # a shard holds one set of arrays
        self._pending.append((EpisodeMeta(episode_id, n, subject, scene, seed, extra), split, arrays))
        if len(self._pending) >= self.shard_episodes:
            self._flush_shard()

    def _flush_shard(self) -> None:
        if not self._pending:
            return
        taken = {e["file"] for e in self.manifest["episodes"] if e["file"].startswith("shards/")}
        index = len(taken)
        while f"shards/shard-{index:05d}.h5" in taken:
            index += 1
        name = f"shards/shard-{index:05d}.h5"
        write_shard(self.root / name, [(meta.id, arrays) for meta, _, arrays in self._pending])
        for row, (meta, split, _) in enumerate(self._pending):
            self._add_entry(meta, split, {"file": name, "shard_row": row})
        self._pending = []

    def register(self, meta: EpisodeMeta, split: str) -> None:
        """Record an episode file already written (e.g. by a worker process)."""
        self._add_entry(meta, split, {"file": f"episodes/{meta.id}.h5"})

    def _add_entry(self, meta: EpisodeMeta, split: str, where: dict) -> None:
        self.manifest["episodes"].append({**meta.as_dict(), **where, "split": split})
        self.manifest["splits"].setdefault(split, []).append(meta.id)

    def close(self) -> None:
        self._flush_shard()
        self.manifest["episodes"].sort(key=lambda e: e["id"])  # one order whatever finished first
        self.manifest["splits"] = {name: sorted(ids) for name, ids in sorted(self.manifest["splits"].items())}
        tmp = self.root / "manifest.json.tmp"
        tmp.write_text(json.dumps(self.manifest, indent=1))
        os.replace(tmp, self.root / "manifest.json")


class Dataset:
    """Read access to a dataset directory."""

    def __init__(self, root: str | Path):
        self.root = Path(root)
        path = self.root / "manifest.json"
        try:
            self.manifest = json.loads(path.read_text())
        except FileNotFoundError:
            raise MmhriError(f"{self.root}: not a dataset (no manifest.json)") from None
        except json.JSONDecodeError as e:
            raise MmhriError(f"{path}: corrupt manifest ({e})") from None
        if self.manifest.get("format") != FORMAT_NAME:
            raise MmhriError(f"{path}: not an mmHRI dataset manifest")
        if self.manifest.get("version", 0) > FORMAT_VERSION:
            raise MmhriError(
                f"{path}: format version {self.manifest['version']} is newer than this mmHRI ({FORMAT_VERSION})"
            )
        self._meta = {e["id"]: e for e in self.manifest["episodes"]}
        self._shards: dict[str, dict[str, np.ndarray]] = {}  # the last few shards read, by file

    @property
    def classes(self) -> list[str]:
        return self.manifest["classes"]

    @property
    def frame_rate_hz(self) -> float | None:
        return manifest_frame_rate_hz(self.manifest)

    @property
    def splits(self) -> dict[str, list[str]]:
        return self.manifest["splits"]

    def episodes(self, split: str | None = None) -> list[str]:
        """Episode ids of a split; 'a+b' is the union of splits a and b."""
        if split is None:
            return sorted(self._meta)
        if "+" in split:
            return [ep for part in split.split("+") for ep in self.episodes(part)]
        if split not in self.splits:
            raise MmhriError(f"{self.root}: no split {split!r} (splits: {', '.join(sorted(self.splits))})")
        return list(self.splits[split])

    def meta(self, episode_id: str) -> dict:
        return self._meta[episode_id]

    def load(self, episode_id: str, keys: tuple[str, ...] | None = None) -> dict[str, np.ndarray]:
        """Arrays of one episode (all present keys, or `keys`); RD maps come back as float32."""
        meta = self._meta[episode_id]
        if "shard_row" in meta:
            return self._load_from_shard(episode_id, meta, keys)
        path = self.root / meta["file"]
        try:
            with h5py.File(path, "r") as f:
                names = [k for k in (keys or f.keys()) if k in f]
                out: dict[str, np.ndarray] = {k: np.asarray(h5_array(f, k)[()]) for k in names}
        except FileNotFoundError:
            raise MmhriError(f"{self.root}: the manifest names episode {episode_id}, but {path} is missing") from None
        except OSError as e:
            raise MmhriError(f"{path}: truncated or corrupt episode file ({str(e).splitlines()[0]})") from None
        if "rd" in out:
            out["rd"] = out["rd"].astype(np.float32)
        return out

    def _shard(self, name: str) -> dict[str, np.ndarray]:
        """A shard's arrays: RD maps memory-mapped, the rest read whole (once; the last 4 kept)."""
        if name in self._shards:
            return self._shards[name]
        path = self.root / name
        out: dict[str, np.ndarray] = {}
        try:
            with h5py.File(path, "r") as f:
                for k in list(f.keys()):
                    node = h5_array(f, str(k))
                    offset = node.id.get_offset() if k == "rd" and node.chunks is None else None
                    if offset is not None:
                        out[k] = np.memmap(path, dtype=node.dtype, mode="r", offset=offset, shape=node.shape)
                    else:
                        out[k] = np.asarray(node[()])
        except FileNotFoundError:
            raise MmhriError(f"{self.root}: the manifest names shard {name}, but it is missing") from None
        except OSError as e:
            raise MmhriError(f"{path}: truncated or corrupt shard file ({str(e).splitlines()[0]})") from None
        if len(self._shards) >= 4:
            self._shards.pop(next(iter(self._shards)))
        self._shards[name] = out
        return out

    def _load_from_shard(self, episode_id: str, meta: dict, keys: tuple[str, ...] | None) -> dict[str, np.ndarray]:
        shard = self._shard(meta["file"])
        row = int(meta["shard_row"])
        start, stop = (int(x) for x in shard["episode_start"][row : row + 2])
        k_points = int(shard["episode_points"][row])
        if stop - start != meta["n_frames"]:
            raise MmhriError(f"{self.root / meta['file']}: episode {episode_id} is not where the manifest says")
        out: dict[str, np.ndarray] = {}
        for k in keys or [k for k in shard if k not in ("episode_start", "episode_points")]:
            if k not in shard or k in ("episode_start", "episode_points"):
                continue
            v = shard[k][start:stop]
            out[k] = np.array(v[:, :k_points] if k in ("points", "points_valid") else v)
        if "rd" in out:
            out["rd"] = out["rd"].astype(np.float32)
        return out
