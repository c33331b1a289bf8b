import json
import subprocess
import sys

import numpy as np
import pytest

from mmhri.data.format import Dataset, DatasetWriter
from mmhri.data.generate import GenerationOptions, generate, paper_preset
from mmhri.data.loader import WindowDataset, cut_window
from mmhri.errors import MmhriError
from mmhri.radar.profiles import profile_text
from mmhri.sim.episodes import EpisodeSpec


def _episode(rng, n=30, k=8, r=6, d=4, with_rd=True, with_pose=True):
    arrays = {
        "points": rng.standard_normal((n, k, 5)).astype(np.float32),
        "points_valid": rng.random((n, k)) > 0.5,
        "action": rng.integers(0, 3, n).astype(np.int8),
    }
    if with_rd:
        arrays["rd"] = rng.uniform(40, 100, (n, r, d)).astype(np.float32)
    if with_pose:
        arrays["root_m"] = rng.standard_normal((n, 3)).astype(np.float32)
        arrays["joints_m"] = rng.standard_normal((n, 8, 3)).astype(np.float32)
    return arrays


def test_writer_reader_round_trip_with_any_class_list(tmp_path, rng):
    w = DatasetWriter(
        tmp_path / "ds",
        classes=["sit", "stand", "wave"],
        joints=[f"j{i}" for i in range(8)],
        range_m=np.arange(6) * 0.1,
        velocity_mps=np.arange(4) - 2.0,
    )
    a = _episode(rng)
    b = _episode(rng, with_rd=False, with_pose=False)  # point-cloud-only, no pose labels
    w.add_episode("rec01", a, split="train", subject="P1", scene="lab", seed=5)
    w.add_episode("rec02", b, split="test", subject="P2", scene="lab")
    w.close()
    ds = Dataset(tmp_path / "ds")
    assert ds.classes == ["sit", "stand", "wave"] and ds.splits == {"train": ["rec01"], "test": ["rec02"]}
    got = ds.load("rec01")
    for key in ("points", "points_valid", "action", "root_m", "joints_m"):
        np.testing.assert_array_equal(got[key], a[key])
    np.testing.assert_allclose(got["rd"], a["rd"], atol=0.06)  # float16 storage
    assert "rd" not in ds.load("rec02") and "joints_m" not in ds.load("rec02")
    assert ds.meta("rec01")["subject"] == "P1"


def test_windows_cut_at_load_time(tmp_path, rng):
    w = DatasetWriter(tmp_path / "ds", classes=["a", "b", "c"])
    a = _episode(rng)
    w.add_episode("e", a, split="train")
    w.close()
    win = WindowDataset(tmp_path / "ds", "train")
    assert len(win) == 30 - 19
    item = win[0]  # ends at frame 19
    np.testing.assert_allclose(item["rdt"], a["rd"][:20], atol=0.06)
    assert item["points"].shape == (32, 6) and item["points_mask"].shape == (32,)
    np.testing.assert_array_equal(item["points_mask"], a["points_valid"][16:20].reshape(-1))
    np.testing.assert_allclose(item["pose_m"], a["joints_m"][19] - a["root_m"][19], atol=1e-6)
    assert item["action"] == a["action"][19]
    early = cut_window({k: v.astype(np.float32) if k == "rd" else v for k, v in a.items()}, 2)
    assert early["rdt_valid"].sum() == 3 and np.array_equal(early["rdt"][0], a["rd"][0])
    assert early["points_mask"][:8].sum() == 0  # no frame before the first
    assert WindowDataset(tmp_path / "ds", "train", min_history=1).labels().tolist() == a["action"].tolist()


def test_bad_dataset_paths(tmp_path):
    with pytest.raises(MmhriError, match="not a dataset"):
        Dataset(tmp_path)
    (tmp_path / "manifest.json").write_text("{}")
    with pytest.raises(MmhriError, match="not an mmHRI dataset"):
        Dataset(tmp_path)


def test_paper_preset_shape():
    specs = paper_preset(seed=0)
    frames = {}
    for s in specs:
        frames[s.split] = frames.get(s.split, 0) + round(s.duration_s * 10)
    assert frames["clear_train"] + frames["clear_test"] == 12000
    assert frames["clear_train"] == 9600
    assert frames["occlusion_test"] == 2000 and frames["cross_env_test"] == 2000
    subj = lambda split: {s.subject for s in specs if s.split == split}
    assert not subj("clear_train") & subj("clear_test")  # split by subject
    assert not subj("unseen_subject_test") & (subj("clear_train") | subj("clear_test") | subj("occlusion_test"))
    assert {s.scene for s in specs if s.split == "cross_env_test"} == {"ward-curtain"}
    assert len({s.seed for s in specs}) == len(specs)


def test_generation_is_deterministic_and_independent_of_workers(tmp_path):
    specs = [
        EpisodeSpec(f"e{i}", "train", "office-curtain", f"S0{i + 1}", 11 + i, seed=100 + i, duration_s=0.8)
        for i in range(2)
    ]
    opts = GenerationOptions(cfg_text=profile_text())
    generate(specs, tmp_path / "one", opts, workers=1)
    generate(specs, tmp_path / "two", opts, workers=2)
    a, b = Dataset(tmp_path / "one"), Dataset(tmp_path / "two")
    for ep in ("e0", "e1"):
        x, y = a.load(ep), b.load(ep)
        for k in x:
            np.testing.assert_array_equal(x[k], y[k])
    ea = a.load("e0")
    assert ea["rd"].shape == (8, 92, 128) and ea["points"].shape == (8, 128, 5)
    m = json.loads((tmp_path / "one" / "manifest.json").read_text())
    assert m["classes"] == ["static", "azimuth_wave", "radial_wave", "body_move"] and m["radar_cfg"].startswith("%")


def test_cli_generate_from_a_scene_file_and_refuse_to_overwrite(tmp_path):
    scene = tmp_path / "lab.toml"
    scene.write_text(
        'description = "my lab"\n[room]\nx_m = [-2.0, 2.0]\ny_m = [-0.5, 4.0]\n[person]\nx_m = [-0.5, 0.5]\ny_m = '
        "[1.5, 2.5]\n"
    )
    out = tmp_path / "ds"
    cmd = [
        sys.executable,
        "-m",
        "mmhri.cli",
        "data",
        "generate",
        "--scene",
        str(scene),
        "--frames",
        "30",
        "--subjects",
        "1",
        "--episode-seconds",
        "3",
        "-o",
        str(out),
        "--workers",
        "1",
        "--threshold-db",
        "9",
    ]
    bad = subprocess.run([*cmd[:-1], "-3"], capture_output=True, text=True)
    assert bad.returncode == 2 and "--threshold-db must be within" in bad.stderr and not out.exists()
    res = subprocess.run(cmd, capture_output=True, text=True)
    assert res.returncode == 0, res.stderr
    ds = Dataset(out)
    assert ds.episodes() == ["all_000"] and ds.meta("all_000")["n_frames"] == 30
    assert ds.manifest["dsp"]["threshold_db"] == 9.0  # recorded: a model trained on it is served with it
    again = subprocess.run(cmd, capture_output=True, text=True)
    assert again.returncode == 2 and "not empty" in again.stderr and again.stderr.strip().count("\n") == 0


def test_cli_generate_only_some_of_the_paper_presets_splits(tmp_path):
    """--splits makes those splits' episodes exactly as the whole preset would (same ids, same seeds)."""
    out = tmp_path / "ds"
    base = [sys.executable, "-m", "mmhri.cli", "data", "generate", "--preset", "mmhri-paper", "--scale", "0.02"]
    base += ["--episode-seconds", "2", "--workers", "1", "-o", str(out)]
    wanted = ("cross_env_test", "unseen_subject_test")
    res = subprocess.run([*base, "--splits", "bogus"], capture_output=True, text=True)
    assert res.returncode == 2 and "the preset's splits are" in res.stderr, res.stderr
    assert res.stderr.strip().count("\n") == 0 and not out.exists()
    res = subprocess.run([*base, "--splits", ",".join(wanted)], capture_output=True, text=True)
    assert res.returncode == 0, res.stderr
    m = json.loads((out / "manifest.json").read_text())
    expected = {s.id: s.seed for s in paper_preset(seed=0, scale=0.02, episode_s=2.0) if s.split in wanted}
    assert {e["id"]: e["seed"] for e in m["episodes"]} == expected and len(expected) == 3
    assert {e["split"] for e in m["episodes"]} == set(wanted)
    scene = tmp_path / "lab.toml"
    scene.write_text("[room]\nx_m = [-2.0, 2.0]\ny_m = [-0.5, 4.0]\n")
    res = subprocess.run(
        [sys.executable, "-m", "mmhri.cli", "data", "generate", "--scene", str(scene), "--splits", "clear_test"]
        + ["-o", str(tmp_path / "other")],
        capture_output=True,
        text=True,
    )
    assert res.returncode == 2 and "--splits goes with --preset mmhri-paper" in res.stderr, res.stderr


def test_report_measures_realism(tmp_path):
    from mmhri.data.report import write_report

    specs = [
        EpisodeSpec("e0", "clear_test", "office", "S01", 11, seed=3, duration_s=2.5, action_mix=(0.0, 1.0, 0.0, 0.0))
    ]
    generate(specs, tmp_path / "ds", GenerationOptions(cfg_text=profile_text()), workers=1)
    out = tmp_path / "report"
    out.mkdir()
    path = write_report(Dataset(tmp_path / "ds"), out)
    rep = json.loads((out / "report.json").read_text())
    person = rep["stats"]["splits"]["clear_test"]["person_points_per_frame"]
    assert 1 <= person["median"] < 128
    snr = rep["link_budget"]["snr_db"]
    # R^-4: 1 m -> 4 m costs ~24 dB of SNR; the 5 dB curtain costs ~10 dB at every range
    assert 18 < snr["hand, curtain 0 dB"]["1 m"] - snr["hand, curtain 0 dB"]["4 m"] < 30
    assert abs(snr["hand, curtain 0 dB"]["2 m"] - snr["hand, curtain 5 dB"]["2 m"] - 10) < 2
    assert rep["stats"]["actions"]["azimuth_wave"]["speed_mps"]["median"] < 1.0
    for fig in ("actions.png", "points_per_frame.png"):
        assert (out / fig).stat().st_size > 20_000
    assert "## Link budget" in path.read_text()


def test_extend_adds_a_split_and_unions_read_as_one(tmp_path):
    specs = [EpisodeSpec("a0", "clear", "office", "S01", 1, seed=5, duration_s=0.5)]
    opts = GenerationOptions(cfg_text=profile_text())
    generate(specs, tmp_path / "ds", opts)
    more = [EpisodeSpec("b0", "curtain", "office-curtain", "S01", 1, seed=6, duration_s=0.3)]
    generate(more, tmp_path / "ds", opts, extend=True)
    ds = Dataset(tmp_path / "ds")
    assert (
        ds.episodes("clear") == ["a0"]
        and ds.episodes("curtain") == ["b0"]
        and ds.episodes("clear+curtain") == ["a0", "b0"]
    )
    assert ds.load("a0")["rd"].shape[0] == 5 and ds.load("b0")["rd"].shape[0] == 3
    with pytest.raises(MmhriError, match="already has episodes b0"):
        generate(more, tmp_path / "ds", opts, extend=True)
    with pytest.raises(MmhriError, match="another radar profile"):
        generate(
            [EpisodeSpec("c0", "x", "office", "S01", 1, seed=7, duration_s=0.3)],
            tmp_path / "ds",
            GenerationOptions(cfg_text=profile_text(), threshold_db=9.0),
            extend=True,
        )
    assert Dataset(tmp_path / "ds").episodes() == ["a0", "b0"]  # the refused extensions left the dataset alone


def test_an_interrupted_generation_blocks_nothing_and_extending_adds_the_next_worlds(tmp_path):
    out = tmp_path / "ds"
    stale = tmp_path / ".ds.partial"  # what a killed run leaves
    (stale / "episodes").mkdir(parents=True)
    (stale / "episodes" / "half.h5").write_bytes(b"\0" * 10)
    cmd = [
        sys.executable,
        "-m",
        "mmhri.cli",
        "data",
        "generate",
        "--preset",
        "randomised",
        "--frames",
        "20",
        "--episode-seconds",
        "2",
        "-o",
        str(out),
        "--workers",
        "1",
    ]
    res = subprocess.run(cmd, capture_output=True, text=True)
    assert res.returncode == 0, res.stderr
    assert not stale.exists() and sorted(p.name for p in tmp_path.iterdir()) == ["ds"]
    ds = Dataset(out)
    ep = ds.episodes("random_train")[0]
    assert (
        ds.meta(ep)["scene"].startswith("worlds/") and (out / ds.meta(ep)["scene"]).is_file()
    )  # the world, replayable, inside the dataset
    first_world = (out / "worlds" / "world_0000000.toml").read_text()
    for _ in range(2):  # --extend, twice: each run makes the world after the dataset's last
        res = subprocess.run([*cmd, "--extend"], capture_output=True, text=True)
        assert res.returncode == 0, res.stderr
    ds = Dataset(out)
    assert ds.episodes("random_train") == ["random_train_00000", "random_train_00001", "random_train_00002"]
    assert (out / "worlds" / "world_0000000.toml").read_text() == first_world  # the first world kept
    assert ds.meta("random_train_00002")["scene"] == "worlds/world_0000002.toml"


def test_window_index_repeats_the_episode_start_and_flags_it():
    from mmhri.data.loader import window_index

    idx, real = window_index(2, 4)
    assert idx.tolist() == [0, 0, 1, 2] and real.tolist() == [False, True, True, True]
    idx, real = window_index(np.array([[12, 30]]), 3, first=np.array([[11, 20]]))  # two episodes
    assert idx.tolist() == [[[11, 11, 12], [28, 29, 30]]] and real.tolist() == [[[False, True, True], [True] * 3]]
