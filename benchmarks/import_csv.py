"""Point-cloud CSV import throughput: MB/s of `mmhri.data.pointcloud_import.read_csv_frames` on a
TI mmWave demo visualiser export (Frame#, #Obj, X, Y, Z, Doppler, Intensity) written here, against
the straightforward reader (Python's csv module and float() per cell) in the same run; then
the whole import of that file (`import_point_clouds`: read, frames to arrays, the dataset
written), the figure the issue's goal (>= 50 MB/s) is about.

    python benchmarks/import_csv.py [--mb 200] [--keep /tmp/export_1gb.csv --no-baseline]
"""

from __future__ import annotations

import argparse
import csv
import os
import tempfile
import time
from pathlib import Path

import numpy as np

from mmhri.data.pointcloud_import import LAYOUTS, LabelRule, _table_to_frames, import_point_clouds, read_csv_frames


def write_export(path: Path, mb: float, seed: int = 0) -> int:
    """A visualiser-style export of about `mb` megabytes; returns the number of points."""
    rng = np.random.default_rng(seed)
    rows, n = [], 0
    with open(path, "w") as f:
        f.write("Frame#,#Obj,X,Y,Z,Doppler,Intensity\n")
        frame = 0
        while f.tell() < mb * 1e6:
            k = int(rng.integers(5, 60))
            pts = np.column_stack([rng.uniform(-2, 2, k), rng.uniform(0.5, 5, k), rng.uniform(-1, 1, k)])
            dop, inten = rng.normal(0, 0.5, k), rng.uniform(50, 5000, k)
            rows = "".join(
                f"{frame},{k},{x:.4f},{y:.4f},{z:.4f},{d:.4f},{i:.1f}\n"
                for (x, y, z), d, i in zip(pts, dop, inten, strict=True)
            )
            f.write(rows)
            frame += 1
            n += k
    return n


def straightforward(path: Path) -> list[np.ndarray]:
    cmap = LAYOUTS["ti-visualiser"]
    with open(path, newline="") as f:
        rows = list(csv.reader(f))
    header = rows[0]
    wanted = [cmap.frame, cmap.x, cmap.y, cmap.z, cmap.velocity, cmap.energy]
    idx = [header.index(c) for c in wanted if c]
    table = np.array([[float(r[i]) for i in idx] for r in rows[1:] if r], np.float64)
    return _table_to_frames({c: table[:, j] for j, c in enumerate(w for w in wanted if w)}, cmap, str(path))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--mb", type=float, default=200.0)
    ap.add_argument(
        "--keep", type=Path, help="write the export here (or reuse it when it exists) instead of a temp dir"
    )
    ap.add_argument("--no-baseline", action="store_true", help="skip the straightforward reader (7 MB/s)")
    args = ap.parse_args()
    print(f"load average {' '.join(f'{x:.2f}' for x in os.getloadavg())} on {os.cpu_count()} cores")
    with tempfile.TemporaryDirectory() as tmp:
        path = args.keep or Path(tmp) / "export.csv"
        if not path.exists():
            path.parent.mkdir(parents=True, exist_ok=True)
            write_export(path, args.mb)
        rec = Path(tmp) / "rec" / "train" / "wave"  # the layout's labels: split / class folders
        rec.mkdir(parents=True)
        (rec / "export.csv").symlink_to(path.resolve())
        size_mb = path.stat().st_size / 1e6
        t0 = time.perf_counter()
        frames = read_csv_frames(path, LAYOUTS["ti-visualiser"])
        fast = time.perf_counter() - t0
        n = sum(len(f) for f in frames)
        if not args.no_baseline:
            t0 = time.perf_counter()
            ref = straightforward(path)
            slow = time.perf_counter() - t0
            assert len(frames) == len(ref) and all(np.array_equal(a, b) for a, b in zip(frames, ref, strict=True))
        del frames
        rule = LabelRule("folder", None, "folder")
        t0 = time.perf_counter()
        summary = import_point_clouds(
            [rec / "export.csv"], Path(tmp) / "rec", Path(tmp) / "ds", "csv", rule, 30.0, LAYOUTS["ti-visualiser"]
        )
        whole = time.perf_counter() - t0
    print(
        f"{size_mb:.0f} MB, {n} points in {summary['frames']} frames"
        + ("" if args.no_baseline else " (the two readers agree)")
    )
    print(f"  read_csv_frames     : {size_mb / fast:7.1f} MB/s")
    if not args.no_baseline:
        print(f"  csv module + float(): {size_mb / slow:7.1f} MB/s   ratio {slow / fast:.1f}x")
    print(f"whole import (read, arrays, dataset written): {size_mb / whole:.1f} MB/s (goal 50 MB/s)")
    print(f"load average after {' '.join(f'{x:.2f}' for x in os.getloadavg())}")


if __name__ == "__main__":
    main()
