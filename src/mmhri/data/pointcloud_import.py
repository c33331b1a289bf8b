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

import csv
import io
import re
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


def _points_to_ragged(frame: np.ndarray, pts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Points grouped by frame number as (points per frame [F], the points frame after frame
    [N, 5]): every number from the first to the last (a number with no row is a frame with no
    points); rows of one frame keep their file order."""
    if len(frame) == 0:
        return np.zeros(0, np.int64), pts
    order = np.argsort(frame, kind="stable")
    frame = frame[order]
    return np.bincount(frame - frame[0]), pts[order]


def _points_to_frames(frame: np.ndarray, pts: np.ndarray) -> list[np.ndarray]:
    counts, flat = _points_to_ragged(frame, pts)
    return np.split(flat, np.cumsum(counts)[:-1]) if len(counts) else []


def _table_to_frames(cols: dict[str, np.ndarray], cmap: ColumnMap, source: str) -> list[np.ndarray]:
    return _points_to_frames(*_table_to_points(cols, cmap, source))


CSV_CHECK_BYTES = 2**20  # `read_csv_frames(..., max_bytes=...)`: what the CLI reads to check a column map


def _csv_layout(path: Path, cmap: ColumnMap) -> tuple[list[str], list[str]]:
    """(the header's column names, stripped; the mapped ones among them) of a CSV file."""
    try:
        with open(path, newline="", encoding="utf-8-sig") as f:
            header = [h.strip() for h in next(csv.reader(f), [])]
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
    if len(set(header)) < len(header):
        header = [h if header.index(h) == i else f"{h} ({i + 1})" for i, h in enumerate(header)]  # unique names
    return header, wanted


def _bad_row(path: Path, header: list[str], wanted: list[str]) -> str:
    """Where the first row that is not numbers in the mapped columns is, and why (a scan with the
    csv module: only once Arrow has refused the file)."""
    cols = [header.index(c) for c in wanted]
    with open(path, newline="", encoding="utf-8-sig") as f:
        for line, row in enumerate(csv.reader(f), start=1):
            if line == 1 or not row:
                continue
            if len(row) != len(header):
                return f"line {line} has {len(row)} columns, the header {len(header)}"
            for c in cols:
                try:
                    float(row[c])
                except ValueError:
                    return f"line {line}, column {header[c]!r}: {row[c].strip()!r}"
    return ""


def read_csv_frames(path: str | Path, cmap: ColumnMap, max_bytes: int | None = None) -> list[np.ndarray]:
    """Frames of one CSV file (header row, one point per row), each float32 [n_points, 5]
    (`read_csv_points`, grouped by frame)."""
    return _points_to_frames(*read_csv_points(path, cmap, max_bytes))


def read_csv_points(path: str | Path, cmap: ColumnMap, max_bytes: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    """(frame number int64 [n], point float32 [n, 5]) of every row of one CSV file.

    The header is read with the csv module, the body by Apache Arrow's CSV reader (C++, on all
    cores; only the mapped columns; blank lines skipped, quoted numbers and CRLF line ends
    accepted): `benchmarks/import_csv.py`. `max_bytes`: only the rows in about the first that many
    bytes (a quick check of the column map)."""
    import pyarrow as pa
    import pyarrow.csv as pa_csv

    path = Path(path)
    header, wanted = _csv_layout(path, cmap)
    source: Path | io.BytesIO = path
    if max_bytes is not None and path.stat().st_size > max_bytes:
        with open(path, "rb") as f:  # up to the end of the line that byte is on
            source = io.BytesIO(f.read(max_bytes) + f.readline())
    read = pa_csv.ReadOptions(column_names=header, skip_rows=1, block_size=8 << 20)
    convert = pa_csv.ConvertOptions(column_types=dict.fromkeys(wanted, pa.float64()), include_columns=wanted)
    try:
        table = pa_csv.read_csv(source, read_options=read, convert_options=convert)
    except pa.ArrowInvalid as e:
        where = _bad_row(path, header, wanted) if max_bytes is None else ""
        raise MmhriError(
            f"{path}: a row that is not numbers in the mapped columns ({where or str(e).splitlines()[0]})"
        ) from None
    except (OSError, UnicodeDecodeError) as e:
        raise MmhriError(f"{path}: cannot read as CSV text ({e})") from None
    cols = {c: table.column(c).to_numpy() for c in wanted}
    return _table_to_points(cols, cmap, str(path))


def read_npz_frames(path: str | Path, cmap: ColumnMap) -> list[np.ndarray]:
    """Frames of one `.npz` whose arrays are the mapped columns (1-D, one entry per point)."""
    return _points_to_frames(*read_npz_points(path, cmap))


def read_npz_points(path: str | Path, cmap: ColumnMap) -> tuple[np.ndarray, np.ndarray]:
    """(frame number, point) of every entry of one `.npz` of mapped columns."""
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
    return _table_to_points(cols, cmap, str(path))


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


def read_frames(path: Path, layout: str, cmap: ColumnMap | None, max_bytes: int | None = None) -> list[np.ndarray]:
    """Frames of one file in `layout` ('radhar', 'csv' or 'npz'; 'ti-visualiser' is a CSV);
    `max_bytes` as for `read_csv_frames` (CSV only)."""
    if layout == "radhar":
        from mmhri.data.radhar import read_frames as read_radhar

        return read_radhar(path)
    if cmap is None:
        raise MmhriError(f"layout {layout!r} needs a column map (--columns)")
    if layout == "npz":
        return read_npz_frames(path, cmap)
    return read_csv_frames(path, cmap, max_bytes=max_bytes)


def read_ragged(path: Path, layout: str, cmap: ColumnMap | None) -> tuple[np.ndarray, np.ndarray]:
    """`read_frames` without a list: (points per frame [F], the points frame after frame [N, 5])."""
    if layout in ("csv", "npz") and cmap is not None:
        return _points_to_ragged(*(read_npz_points(path, cmap) if layout == "npz" else read_csv_points(path, cmap)))
    return _frames_to_ragged(read_frames(path, layout, cmap))


def _frames_to_ragged(frames: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """A list of frames [n_i, 5] as (points per frame [F], the points frame after frame [N, 5])."""
    counts = np.fromiter((len(f) for f in frames), np.int64, len(frames))
    return counts, np.concatenate(frames) if frames else np.zeros((0, len(POINT_COLUMNS)), np.float32)


def every_nth_frame(counts: np.ndarray, flat: np.ndarray, stride: int) -> tuple[np.ndarray, np.ndarray]:
    """Frames 0, stride, 2·stride, … of a ragged (counts, points) pair."""
    if stride == 1:
        return counts, flat
    kept = np.arange(len(counts)) % stride == 0
    return counts[kept], flat[np.repeat(kept, counts)]


def frames_to_arrays(frames: list[np.ndarray], max_points: int) -> tuple[np.ndarray, np.ndarray, int]:
    """Frames -> (points [F, max_points, 5], valid [F, max_points], points dropped); a frame with
    more points keeps the strongest."""
    return ragged_to_arrays(*_frames_to_ragged(frames), max_points)


def ragged_to_arrays(counts: np.ndarray, flat: np.ndarray, max_points: int) -> tuple[np.ndarray, np.ndarray, int]:
    """(points per frame [F], the points frame after frame [N, 5]) -> `frames_to_arrays`' result."""
    pts = np.zeros((len(counts), max_points, len(POINT_COLUMNS)), np.float32)
    over = counts > max_points
    if over.any():  # those frames' points strongest first (ties in file order), the others as they are
        frame_of = np.repeat(np.arange(len(counts)), counts)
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
) -> dict:
    """Write one episode per file into a new dataset at `out_dir`; returns a summary (episodes,
    frames, points dropped over `max_points`, classes, splits)."""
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
    for k, (path, (label, split)) in enumerate(zip(files, labels, strict=True)):
        counts, flat = every_nth_frame(*read_ragged(path, layout, cmap), stride)
        _add_file(w, summary, counts, flat, path, k, label, split, names, layout, max_points)
        if on_file:
            on_file()
    w.close()
    summary.update(classes=names, splits={s: len(v) for s, v in w.manifest["splits"].items()})
    return summary


def _add_file(
    w,
    summary: dict,
    counts: np.ndarray,
    flat: np.ndarray,
    path: Path,
    k: int,
    label: str,
    split: str,
    names: list[str],
    layout: str,
    max_points: int,
) -> None:
    """One imported file as an episode of writer `w` (an empty file is only counted in `summary`)."""
    if not len(counts):
        summary["empty_files"] += 1
        return
    pts, valid, dropped = ragged_to_arrays(counts, flat, max_points)
    action = np.full(len(counts), names.index(label), np.int8)
    stem = re.sub(r"[^A-Za-z0-9_.-]+", "_", path.name.split(".")[0]).strip("_") or "file"
    episode = {"points": pts, "points_valid": valid, "action": action}
    w.add_episode(f"{split}_{label}_{k:05d}_{stem}", episode, split=split, subject=stem, scene=layout)
    summary["episodes"] += 1
    summary["frames"] += len(counts)
    summary["points_dropped"] += dropped


def find_files(root: Path, layout: str) -> Iterator[Path]:
    """The files of `layout` below `root` (or `root` itself), in a stable order."""
    patterns = {"radhar": ("*.txt", "*.txt.gz"), "npz": ("*.npz",)}.get(layout, ("*.csv",))
    if root.is_file():
        yield root
        return
    yield from sorted({p for pat in patterns for p in root.rglob(pat) if p.is_file()})
