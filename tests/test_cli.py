"""The command line: real runs on a synthesised capture, and one clear line + exit 2 on bad input."""

import json
import subprocess
import sys

import numpy as np
import pytest

from mmhri.radar.profiles import profile_text
from mmhri.sim.body import SurfaceModel
from mmhri.sim.capture import parse_script, simulate_capture
from mmhri.sim.motion import Episode, Subject
from mmhri.sim.scene import load_scene
from mmhri.sim.simulator import SceneSimulator


def mmhri(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "mmhri.cli", *map(str, args)], capture_output=True, text=True, cwd=cwd)


@pytest.fixture(scope="module")
def capture(tmp_path_factory, reference_cfg):
    """A 6-frame simulated capture of a person waving 2 m in front of the radar, in `office`."""
    d = tmp_path_factory.mktemp("capture")
    cfg = reference_cfg.replace(n_loops=64)
    subject = Subject("T01")
    episode = Episode(subject, parse_script("azimuth_wave:0.6"), (0.0, 2.0), 0.0, seed=1)
    surface = SurfaceModel.build(subject.shape, np.random.default_rng(1))
    cfg_path, bin_path, labels = simulate_capture(
        SceneSimulator(cfg, load_scene("office"), seed=1), episode, surface, 6, d
    )
    return cfg_path, bin_path


def _assert_one_line_error(res, pattern):
    assert res.returncode == 2, res.stderr
    lines = [line for line in res.stderr.strip().splitlines() if line.strip()]
    assert len(lines) == 1, res.stderr
    assert "Traceback" not in res.stderr
    assert pattern in lines[0], lines[0]


def test_help_lists_subcommands():
    res = mmhri("--help")
    assert res.returncode == 0
    for cmd in ("radar", "demo"):
        assert cmd in res.stdout
    res = mmhri("radar", "--help")
    for cmd in ("info", "process", "plot"):
        assert cmd in res.stdout


def test_info_json_has_derived_numbers(tmp_path):
    cfg = tmp_path / "ref.cfg"
    cfg.write_text(profile_text())
    res = mmhri("radar", "info", cfg, "--json")
    assert res.returncode == 0, res.stderr
    s = json.loads(res.stdout)
    assert s["bytes_per_frame"] == 1_572_864
    assert s["range_resolution_m"] == pytest.approx(0.048794, abs=1e-6)
    assert s["virtual_array"]["a_z"] == [0] * 8 + [1] * 4
    res = mmhri("radar", "info", cfg)
    assert res.returncode == 0 and "range resolution" in res.stdout and "4.879 cm" in res.stdout


def test_process_writes_the_documented_arrays(tmp_path, capture):
    cfg_path, bin_path = capture
    out = tmp_path / "out.npz"
    res = mmhri("radar", "process", cfg_path, bin_path, "-o", out, "--topk", 64, "--range-window", "0.5:4")
    assert res.returncode == 0, res.stderr
    with np.load(out) as z:
        assert z["rd"].dtype == np.float32 and z["rd"].shape[0] == 6
        assert z["range_m"].shape == (z["rd"].shape[1],) and z["range_m"][0] >= 0.5 and z["range_m"][-1] <= 4.0
        assert z["velocity_mps"].shape == (64,) and z["velocity_mps"][32] == 0
        assert z["points"].shape == (6, 64, 5) and z["points"].dtype == np.float32
        assert z["points_valid"].shape == (6, 64) and z["points_valid"].dtype == bool
        assert z["frame_complete"].all()
        pts = z["points"][z["points_valid"]]
        # the person waves 2 m in front of the radar: a share of the detections is there
        rng_m = np.linalg.norm(pts[:, :3], axis=1)
        assert np.mean(np.abs(rng_m - 2.0) < 0.5) > 0.2
    res = mmhri("radar", "plot", out, "--frame", 5, "-o", tmp_path / "plots")
    assert res.returncode == 0, res.stderr
    pngs = sorted(p.name for p in (tmp_path / "plots").glob("*.png"))
    assert pngs == ["points_frame00005.png", "rd_frame00005.png", "rt_dt_frame00005.png"]
    assert all((tmp_path / "plots" / p).stat().st_size > 10_000 for p in pngs)


def test_missing_files(tmp_path, capture):
    cfg_path, bin_path = capture
    _assert_one_line_error(mmhri("radar", "info", tmp_path / "nope.cfg"), "no such file")
    _assert_one_line_error(
        mmhri("radar", "process", cfg_path, tmp_path / "nope.bin", "-o", tmp_path / "o.npz"), "no such file"
    )
    _assert_one_line_error(mmhri("radar", "plot", tmp_path / "nope.npz"), "no such file")


@pytest.mark.parametrize(
    "old,new,pattern",
    [
        ("lowPower 0 0", "bogusCmd 1", "unknown command 'bogusCmd'"),
        ("profileCfg 0 77 10 6 62", "profileCfg 0 77 x 6 62", "malformed number 'x'"),
        ("profileCfg 0 77 10 6 62", "profileCfg 0 77 10 6 30", "after the ramp ends"),
        ("frameCfg 0 2 128", "frameCfg 0 2 0", "loops"),
        ("frameCfg 0 2", "frameCfg 0 3", "no chirpCfg defines"),
        ("frameCfg 0 2 128", "frameCfg 0 2 nan", "not a finite number"),
        ("frameCfg 0 2 128", "frameCfg 0 2 1e400", "not a finite number"),
        ("profileCfg 0 77 10 6 62", "profileCfg 0 77 nan 6 62", "not a finite number"),
        ("profileCfg 0 77 10 6 62", "profileCfg 0 77 10 inf 62", "not a finite number"),
    ],
)
def test_bad_cfg(tmp_path, old, new, pattern):
    cfg = tmp_path / "bad.cfg"
    cfg.write_text(profile_text().replace(old, new))
    _assert_one_line_error(mmhri("radar", "info", cfg), pattern)


def test_bin_too_short_for_one_frame(tmp_path, capture):
    cfg_path, _ = capture
    short = tmp_path / "short.bin"
    short.write_bytes(b"\0" * 1000)
    _assert_one_line_error(
        mmhri("radar", "process", cfg_path, short, "-o", tmp_path / "o.npz"), "shorter than one frame"
    )
    assert not (tmp_path / "o.npz").exists()


def test_partial_last_frame_warns_and_is_processed_flagged(tmp_path, capture):
    cfg_path, bin_path = capture
    cut = tmp_path / "cut.bin"
    data = bin_path.read_bytes()
    frame_bytes = len(data) // 6
    cut.write_bytes(data[: 3 * frame_bytes + 777])
    out = tmp_path / "cut.npz"
    res = mmhri("radar", "process", cfg_path, cut, "-o", out)
    assert res.returncode == 0
    assert "the last frame is partial (777 of" in res.stderr
    with np.load(out) as z:
        assert z["rd"].shape[0] == 4 and z["frame_complete"].tolist() == [True] * 3 + [False]


def test_unwritable_output_fails_before_processing_and_keeps_old_file(tmp_path, capture):
    cfg_path, bin_path = capture
    _assert_one_line_error(
        mmhri("radar", "process", cfg_path, bin_path, "-o", tmp_path / "no" / "dir" / "o.npz"), "does not exist"
    )
    _assert_one_line_error(mmhri("radar", "process", cfg_path, bin_path, "-o", tmp_path), "is a directory")
    # a failing run (bad frame count) leaves an existing output untouched
    out = tmp_path / "keep.npz"
    out.write_bytes(b"precious")
    short = tmp_path / "short.bin"
    short.write_bytes(b"\0" * 10)
    _assert_one_line_error(mmhri("radar", "process", cfg_path, short, "-o", out), "shorter than one frame")
    assert out.read_bytes() == b"precious"
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith(".keep")] == []


def test_bad_options(tmp_path, capture):
    cfg_path, bin_path = capture
    _assert_one_line_error(
        mmhri("radar", "process", cfg_path, bin_path, "-o", tmp_path / "o.npz", "--range-window", "5"), "--range-window"
    )
    _assert_one_line_error(
        mmhri("radar", "process", cfg_path, bin_path, "-o", tmp_path / "o.npz", "--range-window", "20:30"),
        "holds no range bin",
    )
    _assert_one_line_error(
        mmhri("radar", "process", cfg_path, bin_path, "-o", tmp_path / "o.npz", "--lanes", "3"), "lanes must be 2 or 4"
    )
    _assert_one_line_error(
        mmhri("radar", "process", cfg_path, bin_path, "-o", tmp_path / "o.npz", "--topk", "0"), "top_k"
    )


def test_sim_perceive_runs_end_to_end(tmp_path):
    res = mmhri("sim", "perceive", "-o", tmp_path / "demo", "--script", "static:0.5,azimuth_wave:0.5")
    assert res.returncode == 0, res.stderr
    for name in (
        "adc_data.cfg",
        "adc_data.bin",
        "labels.npz",
        "processed.npz",
        "rd_frame00004.png",
        "points_frame00009.png",
    ):
        assert (tmp_path / "demo" / name).exists(), name
    with np.load(tmp_path / "demo" / "processed.npz") as z, np.load(tmp_path / "demo" / "labels.npz") as lab:
        assert z["rd"].shape[0] == 10 and lab["action"].tolist() == [0] * 5 + [1] * 5
        assert z["points_valid"].any(axis=1).all()


def _bad_checkpoint(tmp_path, what):
    import shutil

    from mmhri.perception.checkpoint import shipped_checkpoint

    ck = tmp_path / "ck"
    shutil.copytree(shipped_checkpoint(), ck)
    if what == "truncated":
        data = (ck / "model.safetensors").read_bytes()
        (ck / "model.safetensors").write_bytes(data[: len(data) // 3])
    elif what == "empty":
        (ck / "model.safetensors").write_bytes(b"")
    else:
        cfg = json.loads((ck / "config.json").read_text())
        cfg["model"]["range_bins"] = "ninety-two"
        (ck / "config.json").write_text(json.dumps(cfg))
    return ck


@pytest.mark.parametrize(
    "what,pattern",
    [("truncated", "corrupt or truncated"), ("empty", "corrupt or truncated"), ("wrong-type", "does not match")],
)
def test_broken_checkpoints_are_one_line(tmp_path, what, pattern):
    _assert_one_line_error(mmhri("trials", "--episodes", "1", "--checkpoint", _bad_checkpoint(tmp_path, what)), pattern)


def test_bad_scene_files_are_one_line(tmp_path):
    latin = tmp_path / "latin.toml"
    latin.write_bytes(b'description = "caf\xe9"\n')
    empty = tmp_path / "empty.toml"
    empty.write_text("")
    _assert_one_line_error(
        mmhri("sim", "capture", "--scene", latin, "--seconds", "1", "-o", tmp_path / "c1"), "not a UTF-8 text file"
    )
    _assert_one_line_error(
        mmhri("sim", "capture", "--scene", empty, "--seconds", "1", "-o", tmp_path / "c2"), "empty scene file"
    )


def test_broken_datasets_are_one_line(tmp_path):
    from mmhri.perception.checkpoint import shipped_checkpoint, trained_dsp_options

    ck = shipped_checkpoint()
    out = tmp_path / "ds"
    res = mmhri(
        "data",
        "generate",
        "--preset",
        "randomised",
        "--frames",
        "20",
        "--episode-seconds",
        "2",
        "-o",
        out,
        "--workers",
        "1",
        "--threshold-db",
        trained_dsp_options(ck)["threshold_db"],  # made as the shipped model's data was
    )
    assert res.returncode == 0, res.stderr
    manifest = (out / "manifest.json").read_text()
    m = json.loads(manifest)
    (out / "manifest.json").write_text(json.dumps({**m, "dsp": {**m["dsp"], "threshold_db": 3.0}}))
    _assert_one_line_error(
        mmhri("evaluate", "--checkpoint", ck, "--data", out, "--split", "random_train"),
        "made with the DSP option threshold_db = 3.0",
    )
    (out / "manifest.json").write_text(manifest)
    first = out / m["episodes"][0]["file"]
    first.write_bytes(first.read_bytes()[:200])
    _assert_one_line_error(
        mmhri("evaluate", "--checkpoint", ck, "--data", out, "--split", "random_train"), "truncated or corrupt episode"
    )
    first.unlink()
    _assert_one_line_error(
        mmhri("evaluate", "--checkpoint", ck, "--data", out, "--split", "random_train"), "is missing"
    )
    (tmp_path / "file").write_text("x")
    _assert_one_line_error(
        mmhri("train", "--data", out, "--split", "random_train", "-o", tmp_path / "file"), "not a directory"
    )
