import json

import numpy as np
import pytest
import torch

from mmhri.data.format import DatasetWriter
from mmhri.labels import ACTIONS, JOINTS
from mmhri.perception.baselines import VOXEL_SHAPE, voxelize
from mmhri.perception.bench import run_table1
from mmhri.perception.train import TrainConfig
from mmhri.perception.window_methods import load_window_method

R, D, K = 92, 128, 16  # the bench's WaveMan/DRP take the dataset's own RD size


def _paper_like(root, rng):
    w = DatasetWriter(
        root,
        classes=ACTIONS,
        joints=JOINTS,
        range_m=np.linspace(0.5, 5, R),
        velocity_mps=np.linspace(-4, 4, D, endpoint=False),
    )
    for split, scene in (
        ("clear_train", "office"),
        ("clear_test", "office"),
        ("occlusion_test", "office-curtain"),
        ("cross_env_test", "ward-curtain"),
    ):
        n = 24
        action = np.repeat(rng.integers(0, 4, 3), 8).astype(np.int8)
        root_m = np.tile([0.0, 2.0, -0.5], (n, 1)).astype(np.float32)
        w.add_episode(
            f"{split}_0",
            {
                "rd": rng.normal(50, 2, (n, R, D)).astype(np.float32),
                "points": rng.normal(0, 1, (n, K, 5)).astype(np.float32) + [0, 2, 0, 0, 70],
                "points_valid": rng.random((n, K)) > 0.3,
                "action": action,
                "root_m": root_m,
                "joints_m": root_m[:, None] + rng.normal(0, 0.2, (n, 8, 3)).astype(np.float32),
            },
            split=split,
            scene=scene,
        )
    w.close()


def test_voxel_grid_counts_points_on_the_fixed_metric_grid():
    import torch

    pts = torch.tensor([[[0.0, 2.0, 0.0, 0, 0], [0.01, 2.01, 0.01, 0, 0], [9.0, 2.0, 0.0, 0, 0]]])
    vox = voxelize(pts, torch.tensor([[True, True, True]]))
    assert vox.shape == (1, 1, VOXEL_SHAPE[2], VOXEL_SHAPE[1], VOXEL_SHAPE[0])
    assert vox.sum() == 2  # the point at x = 9 m is outside the grid
    # x = 0 in [-2.5, 2.5] over 32 cells -> cell 16; y = 2 in [0.5, 5] -> cell 10;
    # z = 0 in [-1.6, 1.4] over 10 cells -> cell 5
    assert vox[0, 0, 5, 10, 16] == 2


@pytest.mark.slow
def test_table1_runs_every_method_and_marks_the_camera_invalid_behind_curtains(tmp_path, rng):
    _paper_like(tmp_path / "ds", rng)
    res = run_table1(
        tmp_path / "ds",
        tmp_path / "out",
        TrainConfig(epochs=1, max_steps_per_epoch=1, batch_frames=16, clip_len=8),
        log=lambda s: None,
    )
    assert set(res["methods"]) == {"radhar", "waveman", "pt-agcn", "drp-fusion", "drp-mssm", "rgb-agcn"}
    for m, r in res["methods"].items():  # every method scored every frame of the clear test
        assert r["clear_test"]["frames"] == 24 and "seconds" in r, m
    assert res["methods"]["rgb-agcn"]["occlusion_test"]["valid"] is False
    assert (
        "MPJPE_cm" in res["methods"]["drp-mssm"]["clear_test"] and "MPJPE_cm" in res["methods"]["pt-agcn"]["clear_test"]
    )
    md = (tmp_path / "out" / "table1.md").read_text()
    assert "DRP Fusion + MSSM" in md and "n/a" in md
    same = lambda a, b: json.dumps(a, sort_keys=True) == json.dumps(b, sort_keys=True)  # noqa: E731 - NaN-safe equality
    assert same(json.loads((tmp_path / "out" / "table1.json").read_text())["methods"], res["methods"])
    logged = []  # a rerun with the same configuration resumes: nothing is trained again
    again = run_table1(
        tmp_path / "ds",
        tmp_path / "out",
        TrainConfig(epochs=1, max_steps_per_epoch=1, batch_frames=16, clip_len=8),
        log=logged.append,
    )
    assert same(again["methods"], res["methods"]) and all(
        "kept from" in line for line in logged if "training" not in line
    )
    assert not any("training on" in line for line in logged)


def test_table1_continues_a_window_classifier_after_its_last_finished_epoch(tmp_path, rng):
    _paper_like(tmp_path / "ds", rng)
    tc = TrainConfig(epochs=3, max_steps_per_epoch=1, batch_frames=16)
    whole = run_table1(tmp_path / "ds", tmp_path / "whole", tc, methods=("waveman",), log=lambda s: None)

    def stop_in_epoch_2(line: str) -> None:  # the log line comes before the epoch's state is saved
        if "epoch 2/3" in line:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        run_table1(tmp_path / "ds", tmp_path / "cut", tc, methods=("waveman",), log=stop_in_epoch_2)
    assert (tmp_path / "cut" / "waveman" / "train_state.pt").exists()
    logged: list[str] = []
    resumed = run_table1(tmp_path / "ds", tmp_path / "cut", tc, methods=("waveman",), log=logged.append)
    assert any("continuing after epoch 1/3" in line for line in logged)
    assert not any("epoch 1/3: loss" in line for line in logged)  # epoch 1 is not trained again
    for split in ("clear_test", "occlusion_test", "cross_env_test"):
        assert resumed["methods"]["waveman"][split]["ACC"] == whole["methods"]["waveman"][split]["ACC"], split
    a, b = (load_window_method(tmp_path / d / "waveman")[0].state_dict() for d in ("whole", "cut"))
    assert all(torch.equal(a[k], b[k]) for k in a)  # the weights an uninterrupted run has
    # done: a checkpoint `mmhri evaluate` reads, and no state left behind
    assert (tmp_path / "cut" / "waveman" / "config.json").exists()
    assert not (tmp_path / "cut" / "waveman" / "train_state.pt").exists()


def test_table1_ablations_drop_one_stream_of_drp_and_score_like_the_rest(tmp_path, rng):
    from mmhri.perception.checkpoint import load_checkpoint

    _paper_like(tmp_path / "ds", rng)
    tc = TrainConfig(epochs=1, max_steps_per_epoch=1, batch_frames=16)
    res = run_table1(tmp_path / "ds", tmp_path / "out", tc, methods=("drp-rdt", "rpc-mssm"), log=lambda s: None)
    for m in ("drp-rdt", "rpc-mssm"):
        assert res["methods"][m]["clear_test"]["frames"] == 24, m
        assert 0 <= res["methods"][m]["occlusion_test"]["ACC"] <= 1, m
    rdt, _ = load_checkpoint(tmp_path / "out" / "drp-rdt")
    rpc, _ = load_checkpoint(tmp_path / "out" / "rpc-mssm")
    assert (rdt.cfg.use_rdt, rdt.cfg.use_points) == (True, False) and not hasattr(rdt, "rpc")
    assert (rpc.cfg.use_rdt, rpc.cfg.use_points, rpc.mssm is not None) == (False, True, True)
    assert "DRP, U-Nets only (ablation)" in (tmp_path / "out" / "table1.md").read_text()


@pytest.mark.xdist_group("ray")  # one local Ray instance at a time (pytest -n: one worker runs these)
def test_table1_methods_as_ray_tasks_equal_the_sequential_run(tmp_path, rng):
    pytest.importorskip("ray")

    _paper_like(tmp_path / "ds", rng)
    tc = TrainConfig(epochs=1, max_steps_per_epoch=2, batch_frames=16, clip_len=8)
    threads = torch.get_num_threads()
    torch.set_num_threads(1)  # as each Ray task runs (2 CPUs, 2 methods: one thread each)
    try:
        seq = run_table1(tmp_path / "ds", tmp_path / "seq", tc, methods=("radhar", "waveman"), log=lambda s: None)
    finally:
        torch.set_num_threads(threads)
    logged = []
    par = run_table1(
        tmp_path / "ds", tmp_path / "par", tc, methods=("radhar", "waveman"), log=logged.append, parallel=2
    )
    assert any("2 methods as Ray tasks" in line for line in logged)
    for m in ("radhar", "waveman"):
        for split in ("clear_test", "occlusion_test", "cross_env_test"):
            assert par["methods"][m][split]["ACC"] == seq["methods"][m][split]["ACC"], (m, split)
    saved = json.loads((tmp_path / "par" / "table1.json").read_text())
    assert set(saved["methods"]) == {"radhar", "waveman"}


def test_bench_run_on_any_named_splits_resumes_and_scores_through_evaluate(tiny_dataset, tmp_path):
    """`mmhri bench run`: methods trained on a named split, scored on others (ACC, per-class recall,
    confusion), the same as `evaluate` re-scores the checkpoint; a rerun keeps what finished; a
    missing split is one line before any training."""
    import json
    import subprocess
    import sys

    from mmhri.data.format import Dataset
    from mmhri.perception.evaluate import evaluate_checkpoint

    out = tmp_path / "bench"
    cmd = [sys.executable, "-m", "mmhri.cli", "bench", "run", "--data", str(tiny_dataset), "--train", "train"]
    cmd += ["--test", "test,train", "--methods", "radhar,rpc-mssm", "-o", str(out), "--epochs", "1"]
    cmd += ["--max-steps", "2", "--lr", "1e-3", "--batch", "8"]
    res = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, res.stderr
    doc = json.loads((out / "bench.json").read_text())
    ds = Dataset(tiny_dataset)
    for method in ("radhar", "rpc-mssm"):
        r = doc["methods"][method]
        for split in ("test", "train"):
            cm = np.array(r[split]["confusion"])
            frames = sum(ds.meta(e)["n_frames"] for e in ds.episodes(split))
            assert cm.shape == (4, 4) and cm.sum() == frames  # every frame scored once
            assert r[split]["ACC"] == pytest.approx(np.trace(cm) / frames, abs=1e-4)
        again, _, _ = evaluate_checkpoint(out / method, ds, "test")  # the checkpoint re-scores the same
        assert again["ACC"] == pytest.approx(r["test"]["ACC"], abs=1e-4)
        # a window classifier too is scored per episode: its intervals, the collar
        sure, _, _ = evaluate_checkpoint(out / method, ds, "test", resamples=50)
        assert sure["episodes"] == len(ds.episodes("test")) and "ACC_collar" in sure, method
        assert sure["ACC_ci95"][0] <= sure["ACC"] <= sure["ACC_ci95"][1], method
    md = (out / "bench.md").read_text()
    assert "| rpc-mssm | test |" in md and "recall static" in md
    stamp = (out / "rpc-mssm" / "model.safetensors").stat().st_mtime_ns
    res = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
    assert res.returncode == 0 and (out / "rpc-mssm" / "model.safetensors").stat().st_mtime_ns == stamp
    assert json.loads((out / "bench.json").read_text())["methods"] == doc["methods"]
    bad = subprocess.run([*cmd[:-6], "--methods", "waveman", "--test", "nope"], capture_output=True, text=True)
    assert bad.returncode == 2 and "nope" in bad.stderr and len(bad.stderr.strip().splitlines()) == 1


def test_a_window_classifier_continues_after_its_last_epoch_as_if_never_stopped(tiny_dataset, tmp_path):
    from dataclasses import replace

    import torch

    from mmhri.data.format import Dataset
    from mmhri.perception.baselines import RadHARNet
    from mmhri.perception.bench import train_window_classifier
    from mmhri.perception.data import SplitTensors
    from mmhri.perception.train import TrainConfig

    data = SplitTensors(Dataset(tiny_dataset), "train", need_rd=False)
    tc = TrainConfig(epochs=2, lr=1e-3, batch_frames=16, seed=3, max_steps_per_epoch=3)

    def net():
        torch.manual_seed(0)  # the same initial weights, as `train_window_method` seeds before building
        return RadHARNet(4)

    whole = train_window_classifier("radhar", net(), data, tc, log=lambda s: None)
    state = tmp_path / "train_state.pt"
    train_window_classifier("radhar", net(), data, replace(tc, epochs=1), log=lambda s: None, state_path=state)
    assert state.exists()
    resumed = train_window_classifier("radhar", net(), data, tc, log=lambda s: None, state_path=state)
    for (name, a), (_, b) in zip(whole.state_dict().items(), resumed.state_dict().items(), strict=True):
        assert torch.equal(a, b), name


def test_a_bench_never_reuses_a_model_trained_with_other_settings(tiny_dataset, tmp_path):
    """A rerun with another learning rate (or batch, seed, steps) into the same directory is one
    clear error, for a finished checkpoint and for a window classifier stopped part-way; more
    epochs continue a run."""
    from dataclasses import replace

    from mmhri.data.format import Dataset
    from mmhri.errors import MmhriError
    from mmhri.perception.baselines import RadHARNet
    from mmhri.perception.bench import train_window_classifier
    from mmhri.perception.data import SplitTensors
    from mmhri.perception.split_bench import RADHAR_PRESET, run_bench
    from mmhri.perception.train import TrainConfig

    tc = TrainConfig(epochs=1, lr=1e-3, batch_frames=8, seed=0, max_steps_per_epoch=2)
    out = tmp_path / "bench"
    res = run_bench(
        tiny_dataset, out, "train", ["test"], ["radhar"], tc, log=lambda s: None, lr_by_method=RADHAR_PRESET["lr"]
    )
    assert res["config"]["recipes"]["radhar"]["lr"] == RADHAR_PRESET["lr"]["radhar"]
    with pytest.raises(MmhriError, match="trained with other settings.*lr 0.001 \\(now 0.0005\\)"):
        run_bench(tiny_dataset, out, "train", ["test"], ["radhar"], replace(tc, lr=5e-4), log=lambda s: None)
    data = SplitTensors(Dataset(tiny_dataset), "train", need_rd=False)
    state = tmp_path / "train_state.pt"
    train_window_classifier("radhar", RadHARNet(4), data, tc, log=lambda s: None, state_path=state)
    with pytest.raises(MmhriError, match="other settings"):
        train_window_classifier("radhar", RadHARNet(4), data, replace(tc, seed=1), log=lambda s: None, state_path=state)
    train_window_classifier("radhar", RadHARNet(4), data, replace(tc, epochs=2), log=lambda s: None, state_path=state)


def test_a_bench_trains_the_drp_methods_with_the_memory_it_is_given(tiny_dataset, tmp_path):
    """`--memory bounded` shapes the DRP methods (not the window classifiers), is part of their
    recipe in bench.json and bench.md, and a rerun with the other memory is one clear error."""
    from mmhri.errors import MmhriError
    from mmhri.perception.checkpoint import load_checkpoint
    from mmhri.perception.split_bench import run_bench
    from mmhri.perception.train import TrainConfig

    tc = TrainConfig(epochs=1, lr=1e-3, batch_frames=8, seed=0, max_steps_per_epoch=2)
    out = tmp_path / "bench"
    bounded = {"memory": "bounded"}
    res = run_bench(tiny_dataset, out, "train", ["test"], ["radhar", "rpc-mssm"], tc, lambda s: None, None, bounded)
    assert res["config"]["recipes"]["rpc-mssm"]["model"] == bounded
    assert "model" not in res["config"]["recipes"]["radhar"]
    assert load_checkpoint(out / "rpc-mssm")[0].cfg.memory == "bounded"
    assert "rpc-mssm: 1 epochs, lr 0.001, batch 8, seed 0, memory bounded" in (out / "bench.md").read_text()
    with pytest.raises(MmhriError, match="trained with another model \\(memory bounded \\(now paper\\)\\)"):
        run_bench(tiny_dataset, out, "train", ["test"], ["rpc-mssm"], tc, log=lambda s: None)
    import json

    cfg = json.loads((out / "rpc-mssm" / "config.json").read_text())
    del cfg["model"]["pose_points"]  # a model from before the person pooling: not what a new run would train
    (out / "rpc-mssm" / "config.json").write_text(json.dumps(cfg))
    with pytest.raises(MmhriError, match="trained with another model \\(pose_points False \\(now True\\)\\)"):
        run_bench(tiny_dataset, out, "train", ["test"], ["rpc-mssm"], tc, lambda s: None, None, bounded)


def test_bench_radhar_trains_each_method_at_the_presets_rate(tiny_dataset, tmp_path):
    import json
    import subprocess
    import sys

    out = tmp_path / "rh"
    cmd = [sys.executable, "-m", "mmhri.cli", "bench", "radhar", "--data", str(tiny_dataset), "-o", str(out)]
    res = subprocess.run([*cmd, "--epochs", "1", "--max-steps", "2"], capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, res.stderr
    recipes = json.loads((out / "bench.json").read_text())["config"]["recipes"]
    assert (recipes["radhar"]["lr"], recipes["rpc-mssm"]["lr"]) == (1e-3, 1e-3)  # not the CLI's 1e-4
    assert "radhar: 1 epochs, lr 0.001" in (out / "bench.md").read_text()
    assert "published RadHAR" in res.stderr
