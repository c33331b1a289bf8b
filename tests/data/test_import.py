"""`mmhri data import`: point clouds of any radar as a dataset (TI visualiser CSV, other CSV/NPZ
layouts), labels from folders, names or a label file, units converted, frame rate stored and checked."""

import subprocess
import sys

import numpy as np
import pytest

from mmhri.data.format import Dataset
from mmhri.data.pointcloud_import import ColumnMap, LabelRule, energy_db, import_point_clouds
from mmhri.errors import MmhriError
from mmhri.perception.checkpoint import check_frame_rate


def mmhri(*args):
    return subprocess.run(
        [sys.executable, "-m", "mmhri.cli", *map(str, args)], capture_output=True, text=True, timeout=120
    )


def _points(rng, n_frames, skip=()):
    """Rows (frame, x, y, z, doppler, intensity) with a varying count per frame; frames in `skip` have none."""
    rows = []
    for f in range(n_frames):
        if f in skip:
            continue
        for _ in range(3 + f % 4):
            rows.append((f, *rng.normal([0.2, 2.0, 0.1], 0.1), rng.normal(0, 0.5), 10 ** rng.uniform(1, 4)))
    return np.array(rows)


def _write_ti_csv(path, rows):
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "w") as f:
        f.write("Frame#,#Obj,X,Y,Z,Doppler,Intensity\n")
        for r in rows:
            f.write(f"{int(r[0])},0,{r[1]:.6f},{r[2]:.6f},{r[3]:.6f},{r[4]:.6f},{r[5]:.6f}\n")


def test_energy_units_convert_to_db():
    np.testing.assert_allclose(energy_db(np.array([100.0, 1.0]), "linear"), [20.0, 0.0])
    np.testing.assert_allclose(energy_db(np.array([100.0]), "amplitude"), [40.0])
    np.testing.assert_allclose(energy_db(np.array([253.0]), "tenth-db"), [25.3])
    np.testing.assert_allclose(energy_db(np.array([7.5]), "db"), [7.5])
    assert energy_db(np.array([0.0]), "linear")[0] == -np.inf  # never the strongest point
    with pytest.raises(MmhriError, match="energy unit"):
        ColumnMap("f", "x", "y", "z", energy_unit="mW")


def test_ti_visualiser_csv_round_trip_through_the_cli(tmp_path, rng):
    rows = {("train", "wave", "a"): _points(rng, 12, skip={4}), ("test", "static", "b"): _points(rng, 9)}
    for (split, label, name), r in rows.items():
        _write_ti_csv(tmp_path / "rec" / split / label / f"{name}.csv", r)
    res = mmhri(
        "data", "import", tmp_path / "rec", "-o", tmp_path / "ds", "--frame-rate", 30, "--stride", 3, "--max-points", 5
    )
    assert res.returncode == 0, res.stderr
    ds = Dataset(tmp_path / "ds")
    assert ds.classes == ["static", "wave"] and ds.frame_rate_hz == pytest.approx(10.0)
    assert {s: len(v) for s, v in ds.splits.items()} == {"train": 1, "test": 1}
    a = ds.load(ds.episodes("train")[0])
    r = rows[("train", "wave", "a")]
    assert a["points"].shape == (4, 5, 5) and (a["action"] == 1).all()  # frames 0, 3, 6, 9 of 12
    for i, f in enumerate((0, 3, 6, 9)):
        mine = r[r[:, 0] == f]
        keep = mine[np.argsort(-mine[:, 5], kind="stable")[:5]] if len(mine) > 5 else mine  # the strongest 5
        n = len(keep)
        assert a["points_valid"][i].sum() == n
        np.testing.assert_allclose(a["points"][i, :n, :4], keep[:, 1:5], atol=1e-5)
        np.testing.assert_allclose(a["points"][i, :n, 4], 10 * np.log10(keep[:, 5]), atol=1e-4)
    dropped = sum(max(0, (r[:, 0] == f).sum() - 5) for (_, _, _), r in rows.items() for f in range(0, 12, 3))
    assert (f"{dropped} points over --max-points" in res.stderr) == (dropped > 0)


def test_a_frame_without_points_is_kept_empty(tmp_path, rng):
    r = _points(rng, 6, skip={2})
    _write_ti_csv(tmp_path / "rec" / "wave" / "a.csv", r)
    summary = import_point_clouds(
        [tmp_path / "rec" / "wave" / "a.csv"],
        tmp_path / "rec",
        tmp_path / "ds",
        "csv",
        LabelRule(),
        10.0,
        ColumnMap("Frame#", "X", "Y", "Z", "Doppler", "Intensity", "linear"),
    )
    a = Dataset(tmp_path / "ds").load(Dataset(tmp_path / "ds").episodes("train")[0])
    assert summary["frames"] == 6 and not a["points_valid"][2].any() and a["points_valid"][3].any()


def test_npz_and_a_custom_csv_with_a_column_map_give_the_same_episode(tmp_path, rng):
    r = _points(rng, 5)
    (tmp_path / "csv" / "wave").mkdir(parents=True)
    with open(tmp_path / "csv" / "wave" / "a.csv", "w") as f:
        f.write("t,px,py,pz,vr,snr\n")
        for row in r:
            f.write(",".join(f"{v:.6f}" for v in row) + "\n")
    (tmp_path / "npz" / "wave").mkdir(parents=True)
    np.savez(
        tmp_path / "npz" / "wave" / "a.npz", t=r[:, 0], px=r[:, 1], py=r[:, 2], pz=r[:, 3], vr=r[:, 4], snr=r[:, 5]
    )
    cols = "frame=t,x=px,y=py,z=pz,velocity=vr,energy=snr"
    for layout in ("csv", "npz"):
        res = mmhri(
            "data",
            "import",
            tmp_path / layout,
            "-o",
            tmp_path / f"ds_{layout}",
            "--layout",
            layout,
            "--columns",
            cols,
            "--energy-unit",
            "linear",
            "--frame-rate",
            10,
        )
        assert res.returncode == 0, res.stderr
    a, b = (Dataset(tmp_path / f"ds_{k}") for k in ("csv", "npz"))
    ea, eb = a.load(a.episodes("train")[0]), b.load(b.episodes("train")[0])
    np.testing.assert_allclose(ea["points"], eb["points"], atol=1e-5)
    assert (ea["points_valid"] == eb["points_valid"]).all()


def test_labels_from_a_file_name_pattern_and_from_a_label_file(tmp_path, rng):
    for name in ("p1_wave_01.csv", "p1_static_01.csv", "p2_wave_02.csv"):
        _write_ti_csv(tmp_path / "rec" / name, _points(rng, 3))
    files = sorted((tmp_path / "rec").glob("*.csv"))
    by_name = LabelRule("name:_(wave|static)_", split_from="all").labels(files, tmp_path / "rec")
    assert by_name == [("static", "all"), ("wave", "all"), ("wave", "all")]
    (tmp_path / "labels.csv").write_text(
        "file,label,split\np1_wave_01.csv,wave,train\np1_static_01.csv,static,train\np2_wave_02.csv,wave,test\n"
    )
    by_file = LabelRule("file", tmp_path / "labels.csv", "file").labels(files, tmp_path / "rec")
    assert by_file == [("static", "train"), ("wave", "train"), ("wave", "test")]
    with pytest.raises(MmhriError, match="does not match"):
        LabelRule("name:_(jump)_").labels(files, tmp_path / "rec")


@pytest.mark.parametrize(
    "args,message",
    [
        ([], "--frame-rate is required"),
        (["--frame-rate", 10, "--layout", "csv"], "needs --columns"),
        (["--frame-rate", 10, "--columns", "frame=Frame#,x=X,y=Y,z=Height"], "no column 'Height'"),
        (["--frame-rate", 10, "--layout", "moon"], "--layout must be one of"),
    ],
)
def test_bad_imports_are_one_line_and_leave_nothing(tmp_path, rng, args, message):
    _write_ti_csv(tmp_path / "rec" / "wave" / "a.csv", _points(rng, 3))
    res = mmhri("data", "import", tmp_path / "rec", "-o", tmp_path / "ds", *args)
    assert res.returncode == 2 and message in res.stderr and res.stderr.strip().count("\n") == 0, res.stderr
    assert not (tmp_path / "ds").exists()


def test_a_checkpoint_refuses_data_at_another_frame_rate(tmp_path, rng):
    _write_ti_csv(tmp_path / "rec" / "wave" / "a.csv", _points(rng, 3))
    assert mmhri("data", "import", tmp_path / "rec", "-o", tmp_path / "ds", "--frame-rate", 30).returncode == 0
    ds = Dataset(tmp_path / "ds")
    with pytest.raises(
        MmhriError, match=r"30 frames/s, but the checkpoint was trained at 10 frames/s \(re-import with --stride 3\)"
    ):
        check_frame_rate({"input": {"frame_rate_hz": 10.0}}, ds)
    check_frame_rate({"input": {"frame_rate_hz": 30.0}}, ds)  # the same rate passes
    check_frame_rate({"input": {}}, ds)  # a checkpoint that does not say: nothing to compare


def test_frames_to_arrays_keeps_the_strongest_points_of_a_full_frame(rng):
    from mmhri.data.pointcloud_import import frames_to_arrays

    frames = [rng.normal(size=(int(k), 5)).astype(np.float32) for k in rng.integers(0, 12, 300)]
    frames[3] = rng.normal(size=(9, 5)).astype(np.float32)
    frames[3][:, 4] = 1.0  # ties: kept in file order
    frames[4] = rng.normal(size=(8, 5)).astype(np.float32)
    frames[4][:3, 4] = -np.inf  # no energy (a linear 0): the weakest
    pts, valid, dropped = frames_to_arrays(frames, max_points=6)
    assert dropped == sum(max(len(f) - 6, 0) for f in frames)
    for i, f in enumerate(frames):  # the rule, one frame at a time
        if len(f) > 6:
            f = f[np.argsort(-f[:, 4], kind="stable")[:6]]
        np.testing.assert_array_equal(pts[i, : len(f)], f)
        assert valid[i].sum() == len(f) and valid[i, : len(f)].all()
        assert not pts[i, len(f) :].any()
    empty = frames_to_arrays([], 6)
    assert empty[0].shape == (0, 6, 5) and empty[2] == 0


def _ti_map():
    from mmhri.data.pointcloud_import import LAYOUTS

    return LAYOUTS["ti-visualiser"]


@pytest.mark.parametrize("line_end", ["\n", "\r\n"])
def test_a_csv_reads_the_same_as_numpy_parses_it_and_its_first_mib_alone(tmp_path, rng, line_end):
    from mmhri.data import pointcloud_import as pci

    path = tmp_path / "a.csv"
    rows = _points(rng, 60, skip={7})
    _write_ti_csv(path, rows)
    path.write_bytes(b"\xef\xbb\xbf" + path.read_bytes().replace(b"\n", line_end.encode()))  # a BOM too
    frames = pci.read_csv_frames(path, _ti_map())
    assert len(frames) == 60 and len(frames[7]) == 0
    table = np.loadtxt(path, delimiter=",", skiprows=1, encoding="utf-8-sig")  # the file's own numbers
    want = pci._table_to_frames(
        {c: table[:, i] for i, c in enumerate(["Frame#", "#Obj", "X", "Y", "Z", "Doppler", "Intensity"])},
        _ti_map(),
        str(path),
    )
    for a, b in zip(frames, want, strict=True):
        np.testing.assert_array_equal(a, b)
    head = pci.read_csv_frames(path, _ti_map(), max_bytes=1000)  # the column-map check before an import
    assert 0 < len(head) < 60
    for a, b in zip(head[:-1], frames, strict=False):  # whole frames but the last, which may be cut
        np.testing.assert_array_equal(a, b)


def test_a_bad_row_names_its_line_in_the_file(tmp_path, rng):
    from mmhri.data import pointcloud_import as pci

    path = tmp_path / "a.csv"
    _write_ti_csv(path, _points(rng, 40))
    lines = path.read_text().splitlines(keepends=True)
    lines[100] = "33,0,0.1,abc,0.2,0.0,10.0\n"  # line 101 of the file
    path.write_text("".join(lines))
    with pytest.raises(MmhriError, match="line 101, column 'Y': 'abc'"):
        pci.read_csv_frames(path, _ti_map())
    lines[100] = "33,0,0.1,0.2\n"
    path.write_text("".join(lines))
    with pytest.raises(MmhriError, match="line 101 has 4 columns, the header 7"):
        pci.read_csv_frames(path, _ti_map())


@pytest.mark.parametrize("stride", [1, 3])
def test_the_ragged_import_path_equals_the_frame_lists(tmp_path, rng, stride):
    from mmhri.data import pointcloud_import as pci

    path = tmp_path / "a.csv"
    _write_ti_csv(path, _points(rng, 50, skip={4, 5}))
    frames = pci.read_frames(path, "csv", _ti_map())[::stride]
    counts, flat = pci.every_nth_frame(*pci.read_ragged(path, "csv", _ti_map()), stride)
    want = pci.frames_to_arrays(frames, 4)  # 3-6 points a frame: some cut to the strongest 4
    got = pci.ragged_to_arrays(counts, flat, 4)
    assert want[2] > 0 and got[2] == want[2]
    np.testing.assert_array_equal(got[0], want[0])
    np.testing.assert_array_equal(got[1], want[1])
