"""Importing point-cloud recordings of any radar into the mmHRI dataset format.

A point-cloud recording is a table of points, one row each, with a frame number: TI's mmWave demo
visualiser export (`Frame#, #Obj, X, Y, Z, Doppler, Intensity`), a CSV of another tool, a NumPy
`.npz` of columns, or RadHAR's text dumps (`mmhri.data.radhar`). `ColumnMap` names the columns;
`LAYOUTS` holds the known ones. Every file becomes one episode (points only: no RD maps, no pose).

Axes: mmHRI's radar frame is x right, y boresight, z up (metres), velocity radial (m/s, negative
towards the radar), energy in dB. TI's visualiser uses the same axes. The energy column's unit
must be declared — TI's `Intensity` is not in dB — and is converted:

- `db`: as is;  `linear`: a power ratio, 10·log10;  `amplitude`: 20·log10;
- `tenth-db`: TI's point side info `snr` (uint16 in 0.1 dB steps), divided by 10.

Labels come from the folder a file is in (`folder`), a regular expression on the file name whose
first group is the class (`name:REGEX`), or a label file (CSV `file,label[,split]`). The split
comes from the folder above the class folder (`folder`, as RadHAR's `Train/` and `Test/`), the
label file, or one name for all. The frame rate is declared and stored in the manifest
(`frame_rate_hz`); `stride` keeps every n-th frame (a 30 frames/s recording becomes 10 with 3).
"""

from __future__ import annotations

import concurrent.futures
import contextlib
import csv
import io
import re
import warnings
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from mmhri.dsp.pointcloud import POINT_COLUMNS
from mmhri.errors import MmhriError

ENERGY_UNITS = ("db", "linear", "amplitude", "tenth-db")


@dataclass(frozen=True)
class ColumnMap:
    """Which column holds what. `velocity` and `energy` may be empty (filled with 0)."""

    frame: str
    x: str
    y: str
    z: str
    velocity: str = ""
    energy: str = ""
    energy_unit: str = "db"

    def __post_init__(self) -> None:
        if self.energy_unit not in ENERGY_UNITS:
            raise MmhriError(f"energy unit must be one of {', '.join(ENERGY_UNITS)}, got {self.energy_unit!r}")

    @classmethod
    def parse(cls, text: str, energy_unit: str = "db") -> ColumnMap:
        """'frame=Frame#,x=X,y=Y,z=Z,velocity=Doppler,energy=Intensity' -> ColumnMap."""
        fields = {}
        for part in filter(None, (p.strip() for p in text.split(","))):
            key, sep, col = part.partition("=")
            if not sep or key.strip() not in cls.__dataclass_fields__ or key.strip() == "energy_unit":
                raise MmhriError(
                    f"--columns: expected KEY=COLUMN with KEY in frame, x, y, z, velocity, energy; got {part!r}"
                )
            fields[key.strip()] = col.strip()
        missing = [k for k in ("frame", "x", "y", "z") if not fields.get(k)]
        if missing:
            raise MmhriError(f"--columns: {', '.join(missing)} missing (frame, x, y and z are required)")
        return cls(**fields, energy_unit=energy_unit)


LAYOUTS = {
    "ti-visualiser": ColumnMap("Frame#", "X", "Y", "Z", "Doppler", "Intensity", "linear"),
}


def energy_db(values: np.ndarray, unit: str) -> np.ndarray:
    """Energy column in `unit` -> dB (non-positive linear values become -inf: never the strongest)."""
    v = np.asarray(values, np.float64)
    if unit == "db":
        return v
    if unit == "tenth-db":
        return v / 10.0
    with np.errstate(divide="ignore", invalid="ignore"):
        out = (10.0 if unit == "linear" else 20.0) * np.log10(np.where(v > 0, v, np.nan))
    return np.nan_to_num(out, nan=-np.inf)


def _table_to_points(cols: dict[str, np.ndarray], cmap: ColumnMap, source: str) -> tuple[np.ndarray, np.ndarray]:
    """Mapped columns (float64, one entry per point) -> (frame numbers int64 [n], points float32 [n, 5])."""
    n = len(cols[cmap.frame])
    for name in (cmap.x, cmap.y, cmap.z, cmap.velocity, cmap.energy):
        if name and not np.isfinite(cols[name]).all():
            raise MmhriError(f"{source}: column {name!r} holds a value that is not a finite number")
    frame = cols[cmap.frame]
    if n and not (np.isfinite(frame).all() and (frame == np.round(frame)).all()):
        raise MmhriError(f"{source}: frame column {cmap.frame!r} must hold whole numbers")
    pts = np.zeros((n, len(POINT_COLUMNS)), np.float32)
    pts[:, 0], pts[:, 1], pts[:, 2] = cols[cmap.x], cols[cmap.y], cols[cmap.z]
    if cmap.velocity:
        pts[:, 3] = cols[cmap.velocity]
    if cmap.energy:
        pts[:, 4] = energy_db(cols[cmap.energy], cmap.energy_unit)
    return frame.astype(np.int64), pts


def _points_to_frames(frame: np.ndarray, pts: np.ndarray) -> list[np.ndarray]:
    """Points grouped by frame number, every number from the first to the last (a number with no
    row is a frame with no points); rows of one frame keep their file order."""
    if len(frame) == 0:
        return []
    order = np.argsort(frame, kind="stable")
    frame, pts = frame[order], pts[order]
    ids = np.arange(frame[0], frame[-1] + 1)
    bounds = np.searchsorted(frame, np.append(ids, ids[-1] + 1))
    return [pts[bounds[i] : bounds[i + 1]] for i in range(len(ids))]


def _table_to_frames(cols: dict[str, np.ndarray], cmap: ColumnMap, source: str) -> list[np.ndarray]:
    return _points_to_frames(*_table_to_points(cols, cmap, source))


CSV_PIECE_BYTES = 16 * 2**20  # a big CSV body is parsed by worker processes in pieces of about this size
CSV_PARALLEL_MIN_BYTES = 48 * 2**20  # ... when it is at least this big


def _csv_layout(path: Path, cmap: ColumnMap) -> tuple[list[str], list[int], int]:
    """(mapped column names, their indices, the byte offset where the body starts) of a CSV file."""
    try:
        with open(path, newline="", encoding="utf-8-sig") as f:
            header = [h.strip() for h in next(csv.reader(f), [])]
        with open(path, "rb") as f:
            f.readline()
            body = f.tell()
    except FileNotFoundError:
        raise MmhriError(f"{path}: no such file") from None
    except (OSError, UnicodeDecodeError) as e:
        raise MmhriError(f"{path}: cannot read as CSV text ({e})") from None
    if not header:
        raise MmhriError(f"{path}: empty file (a header row is needed)")
    wanted = [c for c in (cmap.frame, cmap.x, cmap.y, cmap.z, cmap.velocity, cmap.energy) if c]
    missing = [c for c in wanted if c not in header]
    if missing:
        raise MmhriError(f"{path}: no column {', '.join(map(repr, missing))} (columns: {', '.join(header)})")
    return wanted, [header.index(c) for c in wanted], body


def _csv_pieces(path: Path, body: int, end: int) -> list[tuple[int, int]]:
    """Byte ranges [start, stop) of about `CSV_PIECE_BYTES` that cover the body [body, end), each
    ending after a newline."""
    piece_bytes = CSV_PIECE_BYTES
    cuts = [body]
    with open(path, "rb") as f:
        while cuts[-1] + piece_bytes < end:
            f.seek(cuts[-1] + piece_bytes)
            f.readline()
            if f.tell() >= end:
                break
            cuts.append(f.tell())
    return list(zip(cuts, [*cuts[1:], end], strict=True))


def _parse_csv_piece(
    path: Path, start: int, stop: int, usecols: list[int], wanted: list[str], cmap: ColumnMap, body: bool = False
) -> tuple[np.ndarray, np.ndarray]:
    """(frame numbers, points) of the rows in bytes [start, stop) of a CSV file, by numpy's C parser
    (`np.loadtxt`: only the mapped columns; blank lines skipped, quoted numbers accepted). `body`:
    the range is the whole body after the header row, read by numpy from the file itself (1.3x
    faster than from a string)."""
    try:
        if body:
            source = path
        else:
            with open(path, "rb") as f:
                f.seek(start)
                source = io.StringIO(f.read(stop - start).decode("utf-8"), newline=None)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", UserWarning)  # a header-only file: "input contained no data"
            table = np.loadtxt(
                source,
                delimiter=",",
                skiprows=1 if body else 0,
                usecols=usecols,
                quotechar='"',
                comments=None,
                encoding="utf-8-sig",
                ndmin=2,
                dtype=np.float64,
            )
    except (ValueError, IndexError) as e:
        message = str(e).splitlines()[0]
        row = re.search(r"at row (\d+)", message)
        if row:  # numpy counts rows from 0 within the piece; say the file's line
            with open(path, "rb") as f:
                line = f.read(start).count(b"\n") + int(row.group(1)) + 1
            message = message.replace(row.group(0), f"on line {line}")
        raise MmhriError(f"{path}: a row that is not numbers in the mapped columns ({message})") from None
    except (OSError, UnicodeDecodeError) as e:
        raise MmhriError(f"{path}: cannot read as CSV text ({e})") from None
    table = table.reshape(-1, len(wanted))
    return _table_to_points({c: table[:, i] for i, c in enumerate(wanted)}, cmap, str(path))


def read_csv_frames(
    path: str | Path,
    cmap: ColumnMap,
    pool: concurrent.futures.Executor | None = None,
    max_bytes: int | None = None,
) -> list[np.ndarray]:
    """Frames of one CSV file (header row, one point per row), each float32 [n_points, 5].

    The header is read with the csv module, the body by `_parse_csv_piece`. With a process
    `pool`, a body of `CSV_PARALLEL_MIN_BYTES` or more is cut at line ends into pieces of
    `CSV_PIECE_BYTES` (a quoted field may not hold a newline there), a piece per worker
    (`benchmarks/import_csv.py`). `max_bytes`: only the rows in about the first that many bytes (a
    quick check of the column map)."""
    path = Path(path)
    wanted, usecols, body = _csv_layout(path, cmap)
    end = path.stat().st_size
    if max_bytes is not None and body + max_bytes < end:
        with open(path, "rb") as f:  # to the end of the line that byte is on
            f.seek(body + max_bytes)
            f.readline()
            end = f.tell()
    args = (usecols, wanted, cmap)
    if pool is not None and end - body >= CSV_PARALLEL_MIN_BYTES:
        futures = [pool.submit(_parse_csv_piece, path, a, b, *args) for a, b in _csv_pieces(path, body, end)]
        parts = [fut.result() for fut in futures]
        return _points_to_frames(np.concatenate([f for f, _ in parts]), np.concatenate([p for _, p in parts]))
    return _points_to_frames(*_parse_csv_piece(path, body, end, *args, body=end == path.stat().st_size))


def read_npz_frames(path: str | Path, cmap: ColumnMap) -> list[np.ndarray]:
    """Frames of one `.npz` whose arrays are the mapped columns (1-D, one entry per point)."""
    path = Path(path)
    try:
        with np.load(path, allow_pickle=False) as z:
            wanted = [c for c in (cmap.frame, cmap.x, cmap.y, cmap.z, cmap.velocity, cmap.energy) if c]
            missing = [c for c in wanted if c not in z.files]
            if missing:
                raise MmhriError(f"{path}: no array {', '.join(map(repr, missing))} (arrays: {', '.join(z.files)})")
            cols = {c: np.asarray(z[c], np.float64).ravel() for c in wanted}
    except (OSError, ValueError) as e:
        raise MmhriError(f"{path}: not a readable .npz ({e})") from None
    if len({len(v) for v in cols.values()}) > 1:
        raise MmhriError(f"{path}: the mapped arrays differ in length")
    return _table_to_frames(cols, cmap, str(path))


@dataclass(frozen=True)
class LabelRule:
    """Where each file's class and split come from (see the module docstring)."""

    label_from: str = "folder"  # 'folder', 'name:REGEX' or 'file'
    label_file: Path | None = None
    split_from: str = "folder"  # 'folder', 'file' or a split name for every file

    def labels(self, files: list[Path], root: Path) -> list[tuple[str, str]]:
        """(class, split) of each file."""
        table = self._label_file() if self.label_from == "file" or self.split_from == "file" else {}
        out = []
        for f in files:
            key = f.relative_to(root).as_posix()
            if self.label_from == "folder":
                label = f.parent.name
            elif self.label_from.startswith("name:"):
                m = re.search(self.label_from[5:], f.name)
                if not m or not m.groups():
                    raise MmhriError(f"{f}: --label-from {self.label_from!r} does not match (or has no group)")
                label = m.group(1)
            elif self.label_from == "file":
                if key not in table:
                    raise MmhriError(f"{self.label_file}: no label for {key}")
                label = table[key][0]
            else:
                raise MmhriError(f"--label-from must be 'folder', 'name:REGEX' or 'file', got {self.label_from!r}")
            if self.split_from == "folder":  # root/SPLIT/CLASS/file; with no split level (root/CLASS/file): train
                split = f.parent.parent.name.lower() if f.parent.parent.resolve() != root.resolve() else "train"
            elif self.split_from == "file":
                split = table.get(key, ("", ""))[1]
                if not split:
                    raise MmhriError(f"{self.label_file}: no split for {key} (a third column)")
            else:
                split = self.split_from
            out.append((label, split))
        return out

    def _label_file(self) -> dict[str, tuple[str, str]]:
        if self.label_file is None:
            raise MmhriError("--label-from file / --split-from file need --labels FILE")
        try:
            with open(self.label_file, newline="", encoding="utf-8") as f:
                rows = [r for r in csv.reader(f) if r and not r[0].startswith("#")]
        except (OSError, UnicodeDecodeError) as e:
            raise MmhriError(f"{self.label_file}: cannot read the label file ({e})") from None
        if rows and rows[0][:2] == ["file", "label"]:
            rows = rows[1:]
        bad = [r for r in rows if len(r) < 2]
        if bad:
            raise MmhriError(f"{self.label_file}: rows must be file,label[,split]; got {bad[0]}")
        return {r[0].strip(): (r[1].strip(), r[2].strip() if len(r) > 2 else "") for r in rows}


def read_frames(
    path: Path,
    layout: str,
    cmap: ColumnMap | None,
    pool: concurrent.futures.Executor | None = None,
    max_bytes: int | None = None,
) -> list[np.ndarray]:
    """Frames of one file in `layout` ('radhar', 'csv' or 'npz'; 'ti-visualiser' is a CSV); `pool`
    and `max_bytes` as for `read_csv_frames` (CSV only)."""
    if layout == "radhar":
        from mmhri.data.radhar import read_frames as read_radhar

        return read_radhar(path)
    if cmap is None:
        raise MmhriError(f"layout {layout!r} needs a column map (--columns)")
    if layout == "npz":
        return read_npz_frames(path, cmap)
    return read_csv_frames(path, cmap, pool=pool, max_bytes=max_bytes)


def frames_to_arrays(frames: list[np.ndarray], max_points: int) -> tuple[np.ndarray, np.ndarray, int]:
    """Frames -> (points [F, max_points, 5], valid [F, max_points], points dropped); a frame with
    more points keeps the strongest."""
    pts = np.zeros((len(frames), max_points, len(POINT_COLUMNS)), np.float32)
    if not frames:
        return pts, np.zeros((0, max_points), bool), 0
    counts = np.fromiter((len(f) for f in frames), np.int64, len(frames))
    flat = np.concatenate(frames)
    over = counts > max_points
    if over.any():  # those frames' points strongest first (ties in file order), the others as they are
        frame_of = np.repeat(np.arange(len(frames)), counts)
        flat = flat[np.lexsort((np.where(over[frame_of], -flat[:, 4], 0.0), frame_of))]
        slot = np.arange(len(flat)) - np.repeat(np.cumsum(counts) - counts, counts)  # place within its frame
        flat = flat[slot < max_points]
    valid = np.arange(max_points) < np.minimum(counts, max_points)[:, None]
    pts[valid] = flat  # the mask's rows in C order are the kept points, frame by frame
    return pts, valid, int(counts.sum() - len(flat))


def import_point_clouds(
    files: list[Path],
    root: Path,
    out_dir: Path,
    layout: str,
    rule: LabelRule,
    frame_rate_hz: float,
    cmap: ColumnMap | None = None,
    stride: int = 1,
    max_points: int = 64,
    classes: list[str] | None = None,
    on_file: Callable[[], None] | None = None,
    shard_episodes: int = 0,
    workers: int = 1,
) -> dict:
    """Write one episode per file into a new dataset at `out_dir`; returns a summary (episodes,
    frames, points dropped over `max_points`, classes, splits). `workers` > 1: big CSV files are
    parsed by that many processes (started at the first such file)."""
    from mmhri.cluster import process_pool
    from mmhri.data.format import DatasetWriter

    if not (np.isfinite(frame_rate_hz) and frame_rate_hz > 0):
        raise MmhriError(f"--frame-rate must be a positive number of frames/s, got {frame_rate_hz}")
    if stride < 1 or max_points < 1:
        raise MmhriError("--stride and --max-points must be >= 1")
    labels = rule.labels(files, root)
    names = list(classes) if classes else sorted({c for c, _ in labels})
    unknown = sorted({c for c, _ in labels} - set(names))
    if unknown:
        raise MmhriError(f"labels {', '.join(unknown)} are not among --classes {', '.join(names)}")
    info = {
        "source": f"import ({layout})",
        "files": len(files),
        "stride": stride,
        "max_points": max_points,
        **({"columns": cmap.__dict__} if cmap is not None else {}),
    }
    w = DatasetWriter(
        out_dir, classes=names, info=info, frame_rate_hz=frame_rate_hz / stride, shard_episodes=shard_episodes
    )
    summary: dict = {"episodes": 0, "frames": 0, "points_dropped": 0, "empty_files": 0}
    with contextlib.ExitStack() as stack:
        pool = None
        for k, (path, (label, split)) in enumerate(zip(files, labels, strict=True)):
            if pool is None and workers > 1 and layout == "csv" and path.stat().st_size >= CSV_PARALLEL_MIN_BYTES:
                pool = stack.enter_context(process_pool(workers))
            frames = read_frames(path, layout, cmap, pool=pool)[::stride]
            _add_file(w, summary, frames, path, k, label, split, names, layout, max_points)
            if on_file:
                on_file()
    w.close()
    summary.update(classes=names, splits={s: len(v) for s, v in w.manifest["splits"].items()})
    return summary


def _add_file(
    w,
    summary: dict,
    frames: list[np.ndarray],
    path: Path,
    k: int,
    label: str,
    split: str,
    names: list[str],
    layout: str,
    max_points: int,
) -> None:
    """One imported file as an episode of writer `w` (an empty file is only counted in `summary`)."""
    if not frames:
        summary["empty_files"] += 1
        return
    pts, valid, dropped = frames_to_arrays(frames, max_points)
    action = np.full(len(frames), names.index(label), np.int8)
    stem = re.sub(r"[^A-Za-z0-9_.-]+", "_", path.name.split(".")[0]).strip("_") or "file"
    episode = {"points": pts, "points_valid": valid, "action": action}
    w.add_episode(f"{split}_{label}_{k:05d}_{stem}", episode, split=split, subject=stem, scene=layout)
    summary["episodes"] += 1
    summary["frames"] += len(frames)
    summary["points_dropped"] += dropped


def find_files(root: Path, layout: str) -> Iterator[Path]:
    """The files of `layout` below `root` (or `root` itself), in a stable order."""
    patterns = {"radhar": ("*.txt", "*.txt.gz"), "npz": ("*.npz",)}.get(layout, ("*.csv",))
    if root.is_file():
        yield root
        return
    yield from sorted({p for pat in patterns for p in root.rglob(pat) if p.is_file()})
