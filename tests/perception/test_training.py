import json
import subprocess
import sys

import numpy as np
import pytest

from mmhri.data.format import Dataset
from mmhri.errors import MmhriError
from mmhri.perception.checkpoint import load_checkpoint
from mmhri.perception.drp import DRPConfig
from mmhri.perception.evaluate import evaluate_model, metrics_from_predictions, predict_split
from mmhri.perception.metrics import boundary_collar, classification, pose_errors
from mmhri.perception.train import TrainConfig, stream_clips, train


def test_metrics_on_known_inputs():
    true = np.array([0, 0, 0, 0, 1, 2, 3, 1])
    pred = np.array([0, 1, 0, 0, 1, 2, 1, 0])
    m = classification(true, pred)
    assert m["ACC"] == pytest.approx(5 / 8)
    assert m["FPR"] == pytest.approx(1 / 4)
    # static: tp 3, predicted static 4, true static 4 -> P = R = 0.75
    assert m["Static-F1"] == pytest.approx(0.75)
    root_t = np.zeros((3, 3))
    root_p = np.array([[0.03, 0.04, 0], [0, 0, 0], [0, 0, 0.1]])
    pose_t = np.zeros((3, 2, 3))
    pose_p = np.zeros((3, 2, 3))
    pose_p[:, 0, 0] = 0.02
    e = pose_errors(root_t, root_p, pose_t, pose_p, np.zeros(3, int))
    assert e["MPJPE_cm"] == pytest.approx(1.0)
    assert e["TE_cm"] == pytest.approx((5 + 0 + 10) / 3)
    # displacement errors of joint 0: frame 0->1: (−3, −4, 0) cm = 5; 1->2: (0, 0, 10) = 10; joint 1 the same
    assert e["jitter_cm"] == pytest.approx(7.5)
    assert np.isnan(
        pose_errors(root_t, root_p, pose_t, pose_p, np.arange(3))["jitter_cm"]
    )  # no pairs within an episode


def test_collar_leaves_out_the_frames_around_each_label_change_of_an_episode():
    true = np.array([0, 0, 0, 0, 0, 1, 1, 1, 1, 1, 0, 0, 0, 0, 1, 1, 1, 1])
    episode = np.repeat([0, 1], [10, 8])  # 9 -> 10 is a new episode, not a label change
    near = boundary_collar(true, episode, frames=2)
    assert np.flatnonzero(near).tolist() == [3, 4, 5, 6, 12, 13, 14, 15]  # 2 frames before each change, 2 after
    pred = true.copy()
    pred[5] = 0  # the wave seen one frame late
    pred[13] = 2  # a false activation just before the next one
    p = {"true": true, "pred": pred, "episode": episode}
    m = metrics_from_predictions(p, 0)
    assert m["recall_1"] == pytest.approx(8 / 9, abs=1e-4) and m["recall_1_collar"] == 1.0
    assert m["FPR"] == pytest.approx(1 / 9, abs=1e-4) and m["FPR_collar"] == 0.0
    pred[10] = 2  # an episode's first frame is no boundary: counted
    assert metrics_from_predictions(p, 0)["FPR_collar"] == pytest.approx(1 / 5)


def test_training_learns_resumes_and_reloads(tiny_dataset, tmp_path, monkeypatch):
    from mmhri.perception import train as train_mod

    from .conftest import tiny_config

    monkeypatch.setattr(train_mod, "model_config_for", lambda ds, method, split: tiny_config())
    ck = tmp_path / "ck"
    tc = TrainConfig(epochs=15, batch_frames=32, clip_len=8, lr=1e-2, seed=0)
    train(tiny_dataset, "train", ck, tc=tc)
    model, meta = load_checkpoint(ck)
    hist = meta["train"]["history"]
    assert len(hist) == 15 and hist[-1]["action"] < hist[0]["action"]
    m = evaluate_model(model, Dataset(tiny_dataset), "test")
    assert m["ACC"] > 0.6  # the class is planted in the data; chance is 0.25
    assert set(m) >= {"ACC", "FPR", "Static-F1", "MPJPE_cm", "TE_cm", "jitter_cm"}
    p = predict_split(model, Dataset(tiny_dataset), "test")  # each class's probability, as the class is chosen
    assert p["p_class"].shape == (len(p["true"]), 4) and np.allclose(p["p_class"].sum(1), 1, atol=1e-5)
    np.testing.assert_allclose(p["p_class"][:, 0], 1 - p["p_active"], atol=1e-6)  # static: class 0 of ACTIONS
    active = p["p_active"] >= 0.5
    assert np.array_equal(p["pred"], np.where(active, 1 + p["p_class"][:, 1:].argmax(1), 0))
    train(
        tiny_dataset, "train", ck, tc=TrainConfig(epochs=16, batch_frames=32, clip_len=8, lr=1e-2, seed=0), resume=True
    )
    assert len(load_checkpoint(ck)[1]["train"]["history"]) == 16


def test_bfloat16_on_the_cpu_trains_like_float32_and_keeps_float32_weights(tiny_dataset, tmp_path, monkeypatch):
    import torch

    from mmhri.perception import train as train_mod
    from mmhri.perception.drp import DRPModel

    from .conftest import tiny_config

    monkeypatch.setattr(train_mod, "model_config_for", lambda ds, method, split: tiny_config())
    dtypes = set()
    forward = DRPModel.forward

    def spy(self, batch, h0=None, head_frames=None):
        out = forward(self, batch, h0=h0, head_frames=head_frames)
        dtypes.add(out["z"].dtype if "z" in out else next(v.dtype for v in out.values() if torch.is_tensor(v)))
        return out

    monkeypatch.setattr(DRPModel, "forward", spy)
    hist, acc = {}, {}
    for bf16 in (False, True):
        dtypes.clear()
        ck = tmp_path / f"bf16_{bf16}"
        train(tiny_dataset, "train", ck, tc=TrainConfig(epochs=15, batch_frames=32, clip_len=8, lr=1e-2, cpu_bf16=bf16))
        model, meta = load_checkpoint(ck)
        hist[bf16] = h = meta["train"]["history"]
        assert h[-1]["action"] < 0.5 * h[0]["action"]  # it learns either way
        assert all(p.dtype == torch.float32 for p in model.parameters())
        assert (torch.bfloat16 in dtypes) == bf16  # the forward ran in bfloat16 only when asked
        acc[bf16] = evaluate_model(model, Dataset(tiny_dataset), "test")["ACC"]

    def late(k: str, bf16: bool) -> float:  # the mean training loss over the last 4 epochs
        return float(np.mean([h[k] for h in hist[bf16][-4:]]))

    # the same optimisation: the losses end where float32's do (the 80 test frames are too few to
    # tell the two apart by accuracy: both must just be well above chance, 0.25)
    assert late("action", True) < 1.5 * late("action", False) + 0.05
    # within 15 % where the CPU has bfloat16 instructions (where --cpu-bf16 is for); where it is
    # emulated (AVX2 only) the rounding differs and the tiny runs drift further apart: measured
    # 21-30 % on one of root / pose in two runs of a 2-core EPYC, so 50 % there
    rel = 0.15 if train_mod.cpu_runs_bf16_natively() else 0.5
    for k in ("root", "pose"):
        assert late(k, True) == pytest.approx(late(k, False), rel=rel)
    assert min(acc.values()) > 0.4


def test_stream_clips_walk_whole_episodes_and_mark_where_memory_starts_empty():
    first, length = np.array([0, 10, 25, 60, 67]), np.array([10, 15, 35, 7, 30])
    ends, fresh = stream_clips(first, length, n_streams=3, clip=3, rng=np.random.default_rng(0))
    episode = np.searchsorted(first, ends, side="right") - 1
    assert ends.shape == fresh.shape and ends.shape[1] == 3 and ends.shape[0] >= 6
    assert len(np.unique(ends)) == ends.size  # no clip scored twice an epoch
    assert (ends - 2 >= first[episode]).all() and (ends < first[episode] + length[episode]).all()  # clips inside
    assert fresh[0].all()
    for i in range(3):
        same = episode[1:, i] == episode[:-1, i]
        np.testing.assert_array_equal(fresh[1:, i], ~same)  # empty memory exactly where a new episode starts
        assert (np.diff(ends[:, i])[same] == 3).all()  # within an episode: the very next clip


def test_carried_state_reaches_the_next_step_and_restarts_at_each_episode(tiny_dataset, tmp_path, monkeypatch):
    import torch

    from mmhri.perception import train as train_mod
    from mmhri.perception.drp import DRPModel

    from .conftest import tiny_config

    monkeypatch.setattr(train_mod, "model_config_for", lambda ds, method, split: tiny_config())
    seen = []
    forward = DRPModel.forward

    def spy(self, batch, h0=None, head_frames=None):
        out = forward(self, batch, h0=h0, head_frames=head_frames)
        seen.append((None if h0 is None else h0.clone(), out["h"].detach().clone()))
        return out

    monkeypatch.setattr(DRPModel, "forward", spy)
    tc = TrainConfig(epochs=1, batch_frames=8, clip_len=2, scored_frames=2, lr=1e-3, seed=0, carry_state=True)
    train(tiny_dataset, "train", tmp_path / "ck", tc=tc)
    steps = [s for s in seen if s[1].shape[0] == 4]  # the training steps (4 streams of 2 frames)
    assert len(steps) >= 3 and steps[0][0] is None
    carried = [(h0, prev_h) for (h0, _), (_, prev_h) in zip(steps[1:], steps[:-1], strict=True)]
    for h0, prev_h in carried:
        assert h0 is not None
        kept = h0.abs().sum(-1) > 0
        torch.testing.assert_close(h0[kept], prev_h[kept])  # the previous step's state, where not restarted
    assert any(bool((h0.abs().sum(-1) > 0).all()) for h0, _ in carried)  # carried for whole batches too


def test_checkpoint_that_does_not_match_its_config(tiny_dataset, tmp_path, monkeypatch):
    from mmhri.perception import train as train_mod

    from .conftest import tiny_config

    monkeypatch.setattr(train_mod, "model_config_for", lambda ds, method, split: tiny_config())
    ck = tmp_path / "ck"
    train(tiny_dataset, "train", ck, tc=TrainConfig(epochs=1, batch_frames=16, clip_len=8, max_steps_per_epoch=1))
    cfg = json.loads((ck / "config.json").read_text())
    cfg["model"]["feature_dim"] = 32
    (ck / "config.json").write_text(json.dumps(cfg))
    with pytest.raises(MmhriError, match="weights do not match"):
        load_checkpoint(ck)
    cfg["model"]["no_such_field"] = 1
    (ck / "config.json").write_text(json.dumps(cfg))
    with pytest.raises(MmhriError, match="model config does not match"):
        load_checkpoint(ck)


def _cli(*args):
    return subprocess.run([sys.executable, "-m", "mmhri.cli", *map(str, args)], capture_output=True, text=True)


def test_cli_train_and_evaluate_json(tiny_dataset, tmp_path):
    ck = tmp_path / "ck"
    res = _cli(
        "train",
        "--data",
        tiny_dataset,
        "--split",
        "train",
        "-o",
        ck,
        "--epochs",
        "1",
        "--max-steps",
        "1",
        "--batch",
        "16",
        "--method",
        "drp-fusion",
    )
    assert res.returncode == 0, res.stderr
    res = _cli("evaluate", "--checkpoint", ck, "--data", tiny_dataset, "--split", "test", "--json")
    assert res.returncode == 0, res.stderr
    m = json.loads(res.stdout)
    assert m["frames"] == 80 and sum(map(sum, m["confusion"])) == 80  # every frame of the split, once
    assert m["episodes"] == len(Dataset(tiny_dataset).episodes("test"))
    for k in ("ACC", "TE_cm", "MPJPE_cm"):  # each with its interval over the split's episodes
        lo, hi = m[f"{k}_ci95"]
        assert lo <= m[k] <= hi, k
    assert 0 <= m["azimuth_wave_confirmed"] <= 1 and m["radial_wave_false_per_min"] >= 0  # the tracker's view
    ranged = _cli("evaluate", "--checkpoint", ck, "--data", tiny_dataset, "--split", "test", "--json", "--by-range")
    assert ranged.returncode == 0, ranged.stderr
    rows = json.loads(ranged.stdout)["by_ground_range"]  # the tiny people stand ~2 m out: the 2-3 m bin
    assert sum(r["frames"] for r in rows) == 80 and rows[-1]["hi_m"] in (None, 3.0)
    assert sum(r["ACC"] * r["frames"] for r in rows) == pytest.approx(m["ACC"] * 80, abs=1e-3)
    people = _cli("evaluate", "--checkpoint", ck, "--data", tiny_dataset, "--split", "test", "--json", "--by-subject")
    assert people.returncode == 0, people.stderr
    rows = json.loads(people.stdout)["by_subject"]  # the test split: one episode of each of two people
    assert [(r["subject"], r["episodes"], r["frames"]) for r in rows] == [("P0", 1, 40), ("P1", 1, 40)]
    assert sum(r["ACC"] * r["frames"] for r in rows) == pytest.approx(m["ACC"] * 80, abs=1e-3)
    both = _cli("evaluate", "--checkpoint", ck, "--data", tiny_dataset, "--split", "train,test", "--json")
    assert both.returncode == 0, both.stderr
    per_split = json.loads(both.stdout)
    assert list(per_split) == ["train", "test"] and per_split["test"] == m  # each split as if alone
    table = _cli("evaluate", "--checkpoint", ck, "--data", tiny_dataset, "--split", "train,test")
    assert table.returncode == 0 and "train (" in table.stdout and "ACC (%)" in table.stdout, table.stderr
    bad = _cli("evaluate", "--checkpoint", ck, "--data", tiny_dataset, "--split", "test,bogus", "--json")
    assert bad.returncode == 2 and "no split 'bogus'" in bad.stderr and bad.stderr.strip().count("\n") == 0
    assert bad.stdout == ""  # nothing evaluated before every split is known
    ds = Dataset(tiny_dataset)
    quick = _cli("evaluate", "--checkpoint", ck, "--data", tiny_dataset, "--split", "test", "--json", "--every", "2")
    assert quick.returncode == 0, quick.stderr
    chosen = ds.episodes("test")[::2]
    assert json.loads(quick.stdout)["frames"] == sum(ds.meta(e)["n_frames"] for e in chosen) < 80
    again = _cli("train", "--data", tiny_dataset, "--split", "train", "-o", ck, "--epochs", "1")
    assert again.returncode == 2 and "already holds a checkpoint" in again.stderr


def test_cli_trains_the_unets_alone_on_the_classification_alone(tiny_dataset, tmp_path):
    """`--method drp-rdt` (DRP + MSSM without points) with `--position-weight 0`: the root's and
    the pose's losses are off, and the checkpoint says so."""
    from mmhri.perception.checkpoint import load_checkpoint

    ck = tmp_path / "ck"
    args = ["--epochs", "1", "--max-steps", "2", "--batch", "16", "--method", "drp-rdt", "--position-weight", "0"]
    res = _cli("train", "--data", tiny_dataset, "--split", "train", "-o", ck, *args)
    assert res.returncode == 0, res.stderr
    meta = json.loads((ck / "config.json").read_text())
    assert meta["train"]["position_weight"] == 0 and meta["method"] == "drp-rdt"
    row = meta["train"]["history"][-1]
    assert row["root"] == 0 and row["pose"] == 0 and row["action"] > 0
    model, _ = load_checkpoint(ck)
    assert model.cfg.use_rdt and not model.cfg.use_points and not hasattr(model, "rpc")
    bad = _cli("train", "--data", tiny_dataset, "--split", "train", "-o", tmp_path / "bad", "--position-weight", "-1")
    assert bad.returncode == 2 and "position_weight" in bad.stderr and not (tmp_path / "bad").exists()


@pytest.mark.parametrize("case", ["missing", "empty", "version", "split"])
def test_cli_bad_datasets(tmp_path, tiny_dataset, case):
    d = tmp_path / "d"
    if case == "empty":
        d.mkdir()
    elif case == "version":
        d.mkdir()
        m = json.loads((tiny_dataset / "manifest.json").read_text())
        m["version"] = 99
        (d / "manifest.json").write_text(json.dumps(m))
    elif case == "split":
        d = tiny_dataset
    res = _cli(
        "train", "--data", d, "--split", "nope" if case == "split" else "train", "-o", tmp_path / "ck", "--epochs", "1"
    )
    assert res.returncode == 2 and res.stderr.strip().count("\n") == 0, res.stderr
    assert {"missing": "not a dataset", "empty": "not a dataset", "version": "newer than", "split": "no split 'nope'"}[
        case
    ] in res.stderr


def test_fine_tuning_starts_from_the_given_weights(tiny_dataset, tmp_path, monkeypatch):
    import torch

    from mmhri.perception import train as train_mod

    from .conftest import tiny_config

    monkeypatch.setattr(train_mod, "model_config_for", lambda ds, method, split: tiny_config())
    base = tmp_path / "base"
    train(tiny_dataset, "train", base, tc=TrainConfig(epochs=3, batch_frames=32, clip_len=4, lr=1e-2, seed=0))
    tuned = tmp_path / "tuned"
    train(
        tiny_dataset,
        "train+test",
        tuned,
        tc=TrainConfig(epochs=1, batch_frames=32, clip_len=4, lr=1e-9, seed=1),
        init=base,
    )
    a, _ = load_checkpoint(base)
    b, meta = load_checkpoint(tuned)
    assert meta["split"] == "train+test" and meta["train"]["init"] == base.name  # by name: no path of this machine
    for (name, p), q in zip(a.named_parameters(), b.parameters(), strict=False):  # (batch-norm statistics do move)
        assert torch.allclose(p, q, atol=1e-5), name  # lr 1e-9: the weights are the initial ones
    # the checkpoint names what it grew from: base's recipe (no per-epoch history) ...
    assert [step["checkpoint"] for step in meta["lineage"]] == ["base"]
    assert meta["lineage"][0]["split"] == "train" and meta["lineage"][0]["train"]["epochs_done"] == 3
    assert "history" not in meta["lineage"][0]["train"]
    # ... a fine-tune of the fine-tune both steps, oldest first, and a resumed one keeps them
    again = tmp_path / "again"
    train(tiny_dataset, "test", again, tc=TrainConfig(epochs=1, batch_frames=32, clip_len=4, seed=2), init=tuned)
    train(tiny_dataset, "test", again, tc=TrainConfig(epochs=2, batch_frames=32, clip_len=4, seed=2), resume=True)
    _, meta = load_checkpoint(again)
    assert meta["train"]["epochs_done"] == 2 and meta["train"]["init"] == "tuned"
    assert [(step["checkpoint"], step["split"]) for step in meta["lineage"]] == [
        ("base", "train"),
        ("tuned", "train+test"),
    ]


def test_checkpoint_records_its_input_spec_and_refuses_another_radar(tiny_dataset, tmp_path):
    import json

    from mmhri.errors import MmhriError
    from mmhri.perception.checkpoint import check_radar_profile, load_checkpoint
    from mmhri.radar.profiles import load_profile

    ck = tmp_path / "ck"
    train(tiny_dataset, "train", ck, tc=TrainConfig(epochs=1, batch_frames=16, clip_len=4, max_steps_per_epoch=1))
    meta = json.loads((ck / "config.json").read_text())
    spec = meta["input"]
    assert spec["rdt_frames"] == 20 and spec["point_stack"] == 4 and spec["doppler_pool"] == 2 and "dsp" in spec
    assert str(tmp_path) not in (ck / "config.json").read_text() and not meta["dataset"].startswith("/")
    _, meta = load_checkpoint(ck)
    cfg = load_profile()
    assert spec["radar_profile"]["n_loops"] == cfg.n_loops
    check_radar_profile(meta, cfg)  # the profile it was trained on
    with pytest.raises(MmhriError, match="another radar profile: n_loops"):
        check_radar_profile(meta, cfg.replace(n_loops=64))


@pytest.mark.parametrize(
    "make,field",
    [
        (lambda: TrainConfig(lr=0.0), "lr"),
        (lambda: TrainConfig(epochs=0), "epochs"),
        (lambda: TrainConfig(max_steps_per_epoch=0), "max_steps_per_epoch"),
        (lambda: TrainConfig(carry_state=True, clip_len=4, scored_frames=2), "carry_state"),
        (lambda: DRPConfig(knn=0), "knn"),
        (lambda: DRPConfig(static_class=7), "static_class"),
        (lambda: DRPConfig(use_rdt=False, use_points=False), "stream"),
    ],
)
def test_configs_are_validated_on_construction(make, field):
    with pytest.raises(MmhriError, match=field):
        make()


@pytest.mark.parametrize("method", ["radhar", "waveman"])
def test_cli_trains_and_evaluates_a_window_classifier(tiny_dataset, tmp_path, method):
    ck = tmp_path / method
    args = ["--method", method, "--epochs", "10", "--lr", "1e-3", "--batch", "16"]
    res = _cli("train", "--data", tiny_dataset, "--split", "train", "-o", ck, *args)
    assert res.returncode == 0, res.stderr
    assert json.loads((ck / "config.json").read_text())["kind"] == "window-classifier"
    res = _cli("evaluate", "--checkpoint", ck, "--data", tiny_dataset, "--split", "test", "--json")
    assert res.returncode == 0, res.stderr
    m = json.loads(res.stdout)
    assert m["frames"] == 80 and sum(map(sum, m["confusion"])) == 80
    assert m["ACC"] > 0.4  # the class is planted in the data (chance 0.25; measured 0.5 radhar, 0.9 waveman)
    assert {f"recall_{k}" for k in range(4)} & set(m)  # per-class recall of the classes present
    again = _cli("train", "--data", tiny_dataset, "--split", "train", "-o", ck, "--method", method)
    assert again.returncode == 2 and "already holds a checkpoint" in again.stderr


def test_fine_tuning_into_the_other_rdt_stream_keeps_the_rest(tiny_dataset, tmp_path, monkeypatch):
    """`--init CK --rdt-stream frames`: the point stream, memory and heads come from CK; the RDT
    networks are new (a 2D window U-Net's tensors would mean nothing in a 1D frame encoder)."""
    import torch

    from mmhri.perception import train as train_mod

    from .conftest import tiny_config

    monkeypatch.setattr(train_mod, "model_config_for", lambda ds, method, split: tiny_config(rdt_stream="window"))
    base = tmp_path / "base"
    train(tiny_dataset, "train", base, tc=TrainConfig(epochs=1, batch_frames=16, clip_len=4, max_steps_per_epoch=2))
    old, _ = load_checkpoint(base)
    new, meta = load_checkpoint(base, warm_start=True, overrides={"rdt_stream": "frames"})
    assert old.cfg.rdt_stream == "window" and new.cfg.rdt_stream == "frames"
    fresh = set(meta["warm_start_fresh"])
    assert {k for k in new.state_dict() if k.startswith(("rt.", "dt."))} <= fresh
    assert not any(k.startswith(("rpc.", "mssm.", "fuse.")) for k in fresh)
    olds = old.state_dict()
    for k, v in new.state_dict().items():
        if k.startswith(("rpc.", "mssm.")):
            torch.testing.assert_close(v, olds[k])
    prof, meta = load_checkpoint(base, warm_start=True, overrides={"rdt_stream": "profiles"})
    assert {k for k in prof.state_dict() if k.startswith(("rt", "dt"))} <= set(meta["warm_start_fresh"])
    assert any(k.startswith("rt_time.level1") for k in prof.state_dict())
    tuned = tmp_path / "tuned"
    res = _cli(
        "train", "--data", tiny_dataset, "--split", "train", "-o", tuned, "--epochs", "1", "--max-steps", "1",
        "--batch", "16", "--init", base, "--rdt-stream", "frames",
    )  # fmt: skip
    assert res.returncode == 0, res.stderr
    assert load_checkpoint(tuned)[0].cfg.rdt_stream == "frames"
    bad = _cli("train", "--data", tiny_dataset, "--split", "train", "-o", tmp_path / "x", "--rdt-stream", "video")
    assert bad.returncode == 2 and "--rdt-stream must be one of window, frames, profiles" in bad.stderr


def _checkpoint_predating(field, tiny_dataset, tmp_path, monkeypatch, **model):
    """A tiny trained DRP checkpoint (model config `tiny_config(**model)`) whose config.json lacks
    `field`, as written before the field existed."""
    import json

    from mmhri.perception import train as train_mod

    from .conftest import tiny_config

    monkeypatch.setattr(train_mod, "model_config_for", lambda ds, method, split: tiny_config(**model))
    base = tmp_path / "base"
    train(tiny_dataset, "train", base, tc=TrainConfig(epochs=1, batch_frames=16, clip_len=4, max_steps_per_epoch=2))
    cfg = json.loads((base / "config.json").read_text())
    del cfg["model"][field]
    (base / "config.json").write_text(json.dumps(cfg))
    return base


def test_person_pool_is_added_by_fine_tuning_and_old_checkpoints_load_without_it(tiny_dataset, tmp_path, monkeypatch):
    """`--init CK --pose-points` on a checkpoint without the person-centred pose pooling: its
    layers and the pose head's first layer start fresh, everything else is CK's; a config that
    predates the field loads as trained (no pool)."""
    import torch

    base = _checkpoint_predating("pose_points", tiny_dataset, tmp_path, monkeypatch, pose_points=False)
    old, _ = load_checkpoint(base)
    assert old.person_pool is None
    tuned = tmp_path / "tuned"
    res = _cli(
        "train", "--data", tiny_dataset, "--split", "train", "-o", tuned, "--epochs", "1", "--max-steps", "1",
        "--batch", "16", "--init", base, "--pose-points",
    )  # fmt: skip
    assert res.returncode == 0, res.stderr
    new, meta = load_checkpoint(base, warm_start=True, overrides={"pose_points": True})
    fresh = set(meta["warm_start_fresh"])
    assert {k for k in new.state_dict() if k.startswith("person_pool.")} <= fresh
    assert "pose_head.0.weight" in fresh and not any(k.startswith(("rpc.", "mssm.", "fuse.", "where.")) for k in fresh)
    olds = old.state_dict()
    for k in ("rpc.embed.weight", "where.0.weight", "root_head.0.weight"):
        if k in olds:
            torch.testing.assert_close(new.state_dict()[k], olds[k])
    assert load_checkpoint(tuned)[0].person_pool is not None
    bad = _cli("train", "--data", tiny_dataset, "--split", "train", "-o", tuned, "--resume", "--no-pose-points")
    assert bad.returncode == 2 and "cannot change a checkpoint being resumed" in bad.stderr


def test_memory_form_is_chosen_at_training_and_recorded(tiny_dataset, tmp_path):
    """`--memory bounded` trains the running-mean MSSM and the checkpoint says so; a checkpoint from
    before the option (the shipped one) keeps the paper's update; wrong uses are one line, exit 2."""
    from mmhri.perception.checkpoint import shipped_checkpoint

    ck = tmp_path / "bounded"
    res = _cli(
        "train", "--data", tiny_dataset, "--split", "train", "-o", ck, "--epochs", "1", "--max-steps", "1",
        "--batch", "16", "--memory", "bounded",
    )  # fmt: skip
    assert res.returncode == 0, res.stderr
    model, _ = load_checkpoint(ck)
    assert model.cfg.memory == "bounded" and model.mssm is not None and model.mssm.form == "bounded"
    shipped, _ = load_checkpoint(shipped_checkpoint())
    assert shipped.cfg.memory == "paper" and shipped.mssm is not None and shipped.mssm.form == "paper"
    bad = _cli("train", "--data", tiny_dataset, "--split", "train", "-o", tmp_path / "x", "--memory", "lstm")
    assert bad.returncode == 2 and "--memory must be one of paper, bounded" in bad.stderr
    bad = _cli("train", "--data", tiny_dataset, "--split", "train", "-o", tmp_path / "y", "--method", "radhar",
               "--memory", "bounded")  # fmt: skip
    assert bad.returncode == 2 and "configure DRP models" in bad.stderr
    assert not (tmp_path / "x").exists() and not (tmp_path / "y").exists()


def test_action_loss_is_the_mean_over_active_frames_and_always_in_the_graph():
    """Whatever index the static class has; a share of a batch without an active frame gives 0
    but still reaches the action head (DDP runs without find_unused_parameters)."""
    import torch

    from mmhri.perception.drp import DRPConfig
    from mmhri.perception.train import losses

    cfg = DRPConfig(n_classes=3, static_class=2, with_pose=False)
    logits = torch.randn(1, 4, 2, requires_grad=True)
    out = {"active_logit": torch.zeros(1, 4), "action_logits": logits}
    got = losses(out, {"action": torch.tensor([[2, 0, 1, 2]])}, cfg, 1.0)["action"]
    torch.testing.assert_close(got, torch.nn.functional.cross_entropy(logits[0, 1:3], torch.tensor([0, 1])))
    none = losses(out, {"action": torch.full((1, 4), 2)}, cfg, 1.0)["action"]
    assert float(none.detach()) == 0.0 and none.requires_grad


def test_gesture_confirmations_count_segments_delays_and_false_starts():
    """A wave confirmed 0.5 s into its segment, one confirmed only a frame after it ended (missed,
    yet no false start: the collar), a false start in an all-static episode, and votes under the
    tracker's p_active bar that never count."""
    from mmhri.perception.metrics import ConfirmRule, gesture_confirmations

    rule = ConfirmRule(4, 6, 0.6)
    true = np.array([0] * 10 + [1] * 10 + [0] * 10 + [0] * 30 + [0] * 5 + [1] * 5 + [0] * 10)
    pred = np.array([0] * 12 + [1] * 8 + [0] * 10 + [0] * 5 + [1] * 5 + [0] * 20 + [0] * 7 + [1] * 5 + [0] * 8)
    episode = np.repeat([0, 1, 2], [30, 30, 20])
    p_active = np.full(true.size, 0.9)
    got = gesture_confirmations(true, pred, p_active, episode, 1, rule, 10.0)
    assert got["confirmed"] == 0.5 and got["confirm_s"] == 0.5
    assert got["false_per_min"] == pytest.approx(1 / (65 / 10 / 60))  # one false start in 65 other frames
    shy = gesture_confirmations(true, pred, np.full(true.size, 0.55), episode, 1, rule, 10.0)
    assert shy["confirmed"] == 0.0 and shy["false_per_min"] == 0.0 and np.isnan(shy["confirm_s"])
    # the last votes of an episode never reach into the next one's window
    carried = gesture_confirmations(
        np.zeros(12, int),
        np.array([0, 0, 0, 1, 1, 1] + [1] * 1 + [0] * 5),
        np.full(12, 0.9),
        np.repeat([0, 1], 6),
        1,
        rule,
        10.0,
    )
    assert carried["false_per_min"] == 0.0


def test_by_ground_range_bins_frames_by_where_the_person_stands():
    """Frames binned by the true root's distance on the floor (not by its height): each bin's
    classification over its own frames; empty bins left out; the last bin open-ended."""
    from mmhri.perception.metrics import by_ground_range

    root = np.array([[0.0, 0.5, -1.0], [0.6, 0.8, 3.0], [0.0, 2.5, 0.0], [0.0, 2.6, 0.0], [4.0, 3.0, 0.0]])
    true = np.array([0, 1, 1, 0, 2])
    pred = np.array([0, 0, 1, 1, 2])
    rows = by_ground_range(true, pred, root, static_class=0)
    assert [(r["lo_m"], r["frames"]) for r in rows] == [(0.0, 2), (2.0, 2), (4.5, 1)]  # 0.5 and 1.0 m, 2.5-2.6, 5.0
    assert rows[0]["ACC"] == 0.5 and rows[0]["recall_1"] == 0.0 and rows[0]["FPR"] == 0.0
    assert rows[1]["ACC"] == 0.5 and rows[1]["FPR"] == 1.0 and rows[2]["hi_m"] == np.inf
    assert rows[0]["share"] == pytest.approx(0.4)


def test_per_subject_scores_each_persons_frames_apart():
    """Rows by the person's name, sorted, each with its own episodes, frames and classification."""
    from mmhri.perception.metrics import per_subject

    true = np.array([1, 1, 0, 0, 1, 2])
    pred = np.array([1, 0, 0, 1, 1, 2])
    subject = np.array(["S02", "S02", "S02", "S01", "S01", "S01"])
    episode = np.array([0, 0, 1, 2, 2, 2])
    rows = per_subject(true, pred, subject, episode, static_class=0)
    assert [(r["subject"], r["episodes"], r["frames"]) for r in rows] == [("S01", 1, 3), ("S02", 2, 3)]
    assert rows[0]["FPR"] == 1.0 and rows[0]["recall_1"] == 1.0 and rows[0]["recall_2"] == 1.0
    assert rows[1]["FPR"] == 0.0 and rows[1]["recall_1"] == 0.5 and rows[1]["share"] == pytest.approx(0.5)


def test_by_range_on_a_split_without_roots_is_refused_before_predicting(tmp_path):
    from mmhri.data.format import DatasetWriter
    from mmhri.perception.evaluate import evaluate_checkpoint

    w = DatasetWriter(tmp_path / "ds", classes=["static", "wave"])
    w.add_episode(
        "e0",
        {
            "points": np.zeros((5, 4, 5), np.float32),
            "points_valid": np.ones((5, 4), bool),
            "action": np.zeros(5, np.int8),
        },
        split="test",
    )
    w.close()
    with pytest.raises(MmhriError, match="--by-range bins frames by the person's true root; split test has none"):
        evaluate_checkpoint(tmp_path / "no-checkpoint-read", Dataset(tmp_path / "ds"), "test", by_range=True)
    res = _cli("evaluate", "--checkpoint", "shipped", "--data", tmp_path / "ds", "--split", "test", "--by-range")
    assert res.returncode == 2 and "--by-range" in res.stderr
    assert len(res.stderr.splitlines()) == 1  # the line alone: refused before a progress bar was drawn
    res = _cli("evaluate", "--checkpoint", "shipped", "--data", tmp_path / "ds", "--split", "test", "--by-subject")
    assert res.returncode == 2 and len(res.stderr.splitlines()) == 1  # e0 records no person
    assert "--by-subject needs each episode's person in the manifest; e0 of split test has none" in res.stderr


def test_onset_weights_weigh_the_frames_just_after_a_label_change():
    """`--onset-weight`: the frames within `onset_s` of a label change (an episode's first frame
    counts as one) weigh more in the classification's losses; weight 1 everywhere changes nothing."""
    import numpy as np
    import torch

    from mmhri.perception.data import frames_since_change
    from mmhri.perception.drp import DRPConfig
    from mmhri.perception.frame_weights import onset_weights
    from mmhri.perception.train import losses

    action = np.array([0, 0, 1, 1, 1, 0, 2, 2])
    first = np.array([0, 0, 0, 0, 0, 0, 6, 6])  # two episodes: frames 0-5 and 6-7
    since = frames_since_change(action, first)
    assert since.tolist() == [0, 1, 0, 1, 2, 0, 0, 1]
    w = onset_weights(torch.tensor([0, 5, 9, 10, 30]), 2.0, 10)
    assert w is not None and w.tolist() == [3.0, 3.0, 3.0, 1.0, 1.0]
    assert onset_weights(torch.tensor([0, 1]), 0.0, 10) is None

    cfg = DRPConfig(n_classes=3, static_class=0, with_pose=False)
    torch.manual_seed(0)
    out = {"active_logit": torch.randn(1, 4), "action_logits": torch.randn(1, 4, 2)}
    targets = {"action": torch.tensor([[0, 1, 1, 2]])}
    plain = losses(out, targets, cfg, 1.0)
    ones = losses(out, targets, cfg, 1.0, class_weight=torch.ones(1, 4))
    assert all(torch.equal(plain[k], ones[k]) for k in plain)
    weight = torch.tensor([[1.0, 3.0, 1.0, 1.0]])  # the first frame of the wave (class 1) weighs 3
    got = losses(out, targets, cfg, 1.0, class_weight=weight)
    ce = torch.nn.functional.cross_entropy(out["action_logits"][0, 1:], torch.tensor([0, 0, 1]), reduction="none")
    torch.testing.assert_close(got["action"], (3 * ce[0] + ce[1] + ce[2]) / 3)
    bce = torch.nn.functional.binary_cross_entropy_with_logits(
        out["active_logit"], torch.tensor([[0.0, 1, 1, 1]]), reduction="none"
    )
    torch.testing.assert_close(got["active"], (bce * weight).mean())
    assert got["action"] > plain["action"] or ce[0] == 0


def test_place_weights_lift_the_rare_places_and_keep_the_mean():
    """`--place-balance`: frames weigh count(bin) ** -balance of their place's frames (ground range
    by azimuth), scaled to a mean of 1; balance 1 gives every place the same total (the cap
    allowing), 0 changes nothing, and the cap bounds the rarest against the commonest."""
    import torch

    from mmhri.perception.frame_weights import PLACE_WEIGHT_MAX, class_weights, place_bins, place_weights

    common = torch.tensor([[0.0, 2.2, 0.1]]).repeat(40, 1)  # 2.2 m on boresight
    wide = torch.tensor([[3.2, 2.7, 0.0]]).repeat(10, 1)  # 4.2 m, 50 deg to the right
    left = torch.tensor([[-3.2, 2.7, 0.0]]).repeat(10, 1)  # the same, to the left: another bin
    roots = torch.cat([common, wide, left])
    r, a = place_bins(roots)
    assert (r[0], a[0]) == (4, 0) and (r[40], a[40]) == (8, 4) and (r[50], a[50]) == (8, -5)
    assert torch.equal(place_weights(roots, 0.0), torch.ones(60))
    w = place_weights(roots, 1.0)
    torch.testing.assert_close(w.mean(), torch.tensor(1.0))
    torch.testing.assert_close(w[:40].sum(), w[40:50].sum())  # each place the same total
    torch.testing.assert_close(w[40:50].sum(), w[50:].sum())
    half = place_weights(roots, 0.5)
    torch.testing.assert_close(half[40] / half[0], torch.tensor(2.0))  # (40 / 10) ** 0.5
    lone = place_weights(torch.cat([common.repeat(100, 1), wide[:1]]), 1.0)  # 4,000 to 1: the cap holds
    torch.testing.assert_close(lone[-1] / lone[0], torch.tensor(PLACE_WEIGHT_MAX))
    since = torch.tensor([[0, 30]])
    torch.testing.assert_close(class_weights(since, 2.0, 10, torch.tensor([[2.0, 0.5]])), torch.tensor([[6.0, 0.5]]))
    assert class_weights(since, 0.0, 10, None) is None


def test_cli_trains_with_onset_and_place_weights_and_refuses_bad_ones(tiny_dataset, tmp_path):
    ck = tmp_path / "ck"
    args = ["--epochs", "1", "--max-steps", "2", "--batch", "16", "--onset-weight", "2", "--onset-s", "0.5"]
    res = _cli("train", "--data", tiny_dataset, "--split", "train", "-o", ck, *args, "--place-balance", "0.5")
    assert res.returncode == 0, res.stderr
    train = json.loads((ck / "config.json").read_text())["train"]
    assert train["onset_weight"] == 2 and train["onset_s"] == 0.5 and train["place_balance"] == 0.5
    assert train["history"][-1]["action"] > 0
    for option, value, field in (("--onset-weight", "-1", "onset_weight"), ("--place-balance", "1.5", "place_balance")):
        bad = _cli("train", "--data", tiny_dataset, "--split", "train", "-o", tmp_path / "bad", option, value)
        assert bad.returncode == 2 and bad.stderr.strip().count("\n") == 0 and field in bad.stderr
        assert not (tmp_path / "bad").exists()


def test_loss_weights_the_dataset_cannot_give_are_refused_before_the_split_is_loaded(tmp_path, monkeypatch):
    """Place weights need the person's root, onset weights a frame rate: a dataset without them is
    refused with one line before any episode array is read (a large split takes minutes)."""
    from mmhri.data.format import DatasetWriter
    from mmhri.perception import data as data_mod
    from mmhri.perception.train import check_weights_fit

    w = DatasetWriter(tmp_path / "ds", classes=["static", "wave"])  # no radar configuration: no frame rate
    n = 20
    points = np.zeros((n, 4, 5), np.float32)
    w.add_episode(
        "e0", {"points": points, "points_valid": np.ones((n, 4), bool), "action": np.zeros(n, np.int8)}, split="train"
    )
    w.close()
    ds = Dataset(tmp_path / "ds")

    def no_load(*args, **kwargs):
        raise AssertionError("the split was loaded before the refusal")

    monkeypatch.setattr(data_mod.SplitTensors, "for_model", no_load)
    check_weights_fit(ds, "train", TrainConfig())  # no weights asked for: nothing to refuse
    with pytest.raises(
        MmhriError, match="--place-balance weighs frames by where their person stands: train has no roots"
    ):
        train(tmp_path / "ds", "train", tmp_path / "ck", tc=TrainConfig(place_balance=0.5))
    with pytest.raises(MmhriError, match="--onset-weight needs the dataset's frame rate"):
        train(tmp_path / "ds", "train", tmp_path / "ck", tc=TrainConfig(onset_weight=2.0))
    assert not (tmp_path / "ck").exists()


def test_a_run_recorded_before_a_training_field_existed_reads_it_as_its_default(tmp_path):
    """`table1.json`, `bench.json` and checkpoints written before `TrainConfig` grew a field
    (here `onset_weight`) still count as the same training when the field is at its default,
    and as another one when it is not (`same_train_config`, `check_same_training`)."""
    from dataclasses import asdict

    from mmhri.errors import MmhriError
    from mmhri.perception.checkpoint import check_same_training
    from mmhri.perception.train import TrainConfig, same_train_config

    tc = TrainConfig(epochs=2, lr=1e-3)
    older = {k: v for k, v in asdict(tc).items() if k not in ("onset_weight", "onset_s")} | {"data": "d"}
    assert same_train_config(older, asdict(tc) | {"data": "d"})
    assert not same_train_config(older, asdict(TrainConfig(epochs=2, lr=1e-3, onset_weight=2.0)) | {"data": "d"})
    assert not same_train_config(older, asdict(tc) | {"data": "other"})
    (tmp_path / "config.json").write_text(json.dumps({"train": older}))
    check_same_training(tmp_path, tc)
    with pytest.raises(MmhriError, match="onset_weight 0.0 \\(now 2.0\\)"):
        check_same_training(tmp_path, TrainConfig(epochs=2, lr=1e-3, onset_weight=2.0))


def test_cli_trains_pt_agcn_as_one_checkpoint_and_resumes_its_pose_stage(tiny_dataset, tmp_path):
    """PT + AGCN (Table I's two-stage baseline) through `mmhri train` and `mmhri evaluate`: one
    directory with both stages; the pose stage continues with --resume; pose labels required."""
    from mmhri.data.format import DatasetWriter

    ck = tmp_path / "pt"
    args = ["--method", "pt-agcn", "--lr", "1e-3", "--batch", "16", "--max-steps", "3"]
    res = _cli("train", "--data", tiny_dataset, "--split", "train", "-o", ck, *args, "--epochs", "1")
    assert res.returncode == 0, res.stderr
    meta = json.loads((ck / "config.json").read_text())
    assert meta["kind"] == "pt-agcn" and meta["pose"] == "pose" and (ck / "pose/config.json").exists()
    res = _cli("evaluate", "--checkpoint", ck, "--data", tiny_dataset, "--split", "test", "--json")
    assert res.returncode == 0, res.stderr
    m = json.loads(res.stdout)
    assert m["frames"] == 80 and sum(map(sum, m["confusion"])) == 80
    assert 0 < m["MPJPE_cm"] < 200 and 0 < m["TE_cm"] < 300  # the pose stage's errors, in cm
    again = _cli("train", "--data", tiny_dataset, "--split", "train", "-o", ck, *args, "--epochs", "1")
    assert again.returncode == 2 and "--resume" in again.stderr
    res = _cli("train", "--data", tiny_dataset, "--split", "train", "-o", ck, *args, "--epochs", "2", "--resume")
    assert res.returncode == 0, res.stderr
    assert json.loads((ck / "pose/config.json").read_text())["train"]["epochs_done"] == 2
    w = DatasetWriter(tmp_path / "no_pose", classes=["static", "a", "b", "c"], frame_rate_hz=10.0)
    for i, split in enumerate(("train", "test")):
        n = 30
        w.add_episode(
            f"e{i}",
            {
                "points": np.ones((n, 4, 5), np.float32),
                "points_valid": np.ones((n, 4), bool),
                "action": np.zeros(n, np.int8),
            },
            split=split,
        )
    w.close()
    res = _cli("train", "--data", tmp_path / "no_pose", "--split", "train", "-o", tmp_path / "x", *args)
    assert res.returncode == 2 and "needs pose labels" in res.stderr and len(res.stderr.strip().splitlines()) == 1


def test_train_only_pose_changes_the_pose_alone(tiny_dataset, tmp_path, monkeypatch):
    """`--train-only pose` from a checkpoint: only the pose head and person pooling move; every other
    weight and buffer (batch-norm statistics included) stays the checkpoint's, so the class and the
    root it serves are unchanged; the pose head learns (its weights change); resuming it with the
    whole model is one clear error, and without --init it is refused."""
    import torch

    from mmhri.perception import train as train_mod

    from .conftest import tiny_config

    monkeypatch.setattr(train_mod, "model_config_for", lambda ds, method, split: tiny_config(pose_frame="radar"))
    base = tmp_path / "base"
    train(tiny_dataset, "train", base, tc=TrainConfig(epochs=1, batch_frames=16, clip_len=4, max_steps_per_epoch=2))
    tuned = tmp_path / "tuned"
    res = _cli(
        "train", "--data", tiny_dataset, "--split", "train", "-o", tuned, "--epochs", "1", "--max-steps", "3",
        "--batch", "16", "--lr", "1e-2", "--init", base, "--train-only", "pose", "--pose-frame", "radial",
    )  # fmt: skip
    assert res.returncode == 0, res.stderr
    old, new = load_checkpoint(base)[0], load_checkpoint(tuned)[0]
    assert new.cfg.pose_frame == "radial"
    olds, news = old.state_dict(), new.state_dict()
    moved = {k for k in news if not torch.equal(news[k], olds[k])}
    assert moved and all(k.startswith(("pose_head.", "person_pool.")) for k in moved), moved
    assert any(k.startswith("pose_head.") for k in moved)
    bad = _cli("train", "--data", tiny_dataset, "--split", "train", "-o", tuned, "--resume", "--epochs", "2")
    assert bad.returncode == 2 and "trained --train-only pose, resumed with the whole model" in bad.stderr
    bad = _cli("train", "--data", tiny_dataset, "--split", "train", "-o", tmp_path / "x", "--train-only", "pose")
    assert bad.returncode == 2 and "--train-only fine-tunes a trained model" in bad.stderr
    bad = _cli("train", "--data", tiny_dataset, "--split", "train", "-o", tmp_path / "x", "--train-only", "rdt")
    assert bad.returncode == 2 and "--train-only must be one of pose, root, pose+root" in bad.stderr


def _root_trained_alone(tiny_dataset, tmp_path, base, option):
    """`mmhri train --init base OPTION --train-only root` (3 steps): the model it writes."""
    tuned = tmp_path / "tuned"
    res = _cli(
        "train", "--data", tiny_dataset, "--split", "train", "-o", tuned, "--epochs", "1", "--max-steps", "3",
        "--batch", "16", "--lr", "1e-2", "--init", base, option, "--train-only", "root",
    )  # fmt: skip
    assert res.returncode == 0, res.stderr
    return load_checkpoint(tuned)[0]


def test_root_attention_added_by_fine_tuning_starts_as_the_point_attention(tiny_dataset, tmp_path, monkeypatch):
    """`--init CK --root-attention --train-only root`: the root's own attention starts as a copy of
    the point attention (so the anchor starts at p_att), the root's heads start fresh, the anchor
    gets a loss of its own, and only the root's parts move — `where`, which feeds the memory, stays."""
    import torch

    from mmhri.perception.data import SplitTensors
    from mmhri.perception.train import losses

    base = _checkpoint_predating("root_attention", tiny_dataset, tmp_path, monkeypatch, root_points=True)
    old, _ = load_checkpoint(base)
    assert old.root_where is None
    new, meta = load_checkpoint(base, warm_start=True, overrides={"root_attention": True})
    assert set(meta["warm_start_fresh"]) == {k for k in new.state_dict() if k.startswith(("root_head.", "sigma_head."))}
    olds = old.state_dict()
    for k, v in new.state_dict().items():
        if k.startswith("root_where."):
            assert torch.equal(v, olds["where." + k[len("root_where.") :]]), k
    ds = Dataset(tiny_dataset)
    data = SplitTensors.for_model(ds, "train", new.cfg)
    inputs, targets = data.batch(torch.arange(8)[None])
    out = new(inputs)
    codes = new.encode_points(inputs["points"], inputs["points_mask"])
    assert codes.root_anchor is not None and codes.where is not None
    torch.testing.assert_close(codes.root_anchor, codes.where)
    parts = losses(out, targets, new.cfg, 1.0)
    assert parts["anchor"] > 0
    trained = _root_trained_alone(tiny_dataset, tmp_path, base, "--root-attention")
    news = trained.state_dict()
    moved = {k for k in news if k not in olds or not torch.equal(news[k], olds[k])}
    assert all(k.startswith(("root_where.", "root_pool.", "root_head.", "sigma_head.")) for k in moved), moved
    assert any(k.startswith("root_where.") and not torch.equal(news[k], new.state_dict()[k]) for k in news)

    # its own point features on top: a copy of the Point Transformer's first stage, the same
    # outputs until trained, then trained with the root alone
    own, meta = load_checkpoint(tmp_path / "tuned", warm_start=True, overrides={"root_features": True})
    assert meta["warm_start_fresh"] == []
    with torch.no_grad():
        same, before = own(inputs), trained(inputs)
    for k in ("root_m", "root_sigma_m", "pose_m", "action_logits"):
        torch.testing.assert_close(same[k], before[k])
    tuned = _root_trained_alone(tiny_dataset, tmp_path / "own", tmp_path / "tuned", "--root-features")
    moved = {k for k, v in tuned.state_dict().items() if not torch.equal(v, own.state_dict()[k])}
    assert moved and all(
        k.startswith(("root_where.", "root_pool.", "root_head.", "sigma_head.", "root_embed.", "root_block."))
        for k in moved
    ), moved
    assert any(k.startswith("root_block.") for k in moved)


def test_root_points_added_by_fine_tuning_train_the_root_alone(tiny_dataset, tmp_path, monkeypatch):
    """`--init CK --root-points --train-only root` on a checkpoint without the root's point pooling:
    the pooling and the root's heads start fresh (their input and the offset's frame changed) and
    are all that moves; a config that predates the field loads without the pooling."""
    import torch

    base = _checkpoint_predating("root_points", tiny_dataset, tmp_path, monkeypatch)
    old, _ = load_checkpoint(base)
    assert old.root_pool is None
    new, meta = load_checkpoint(base, warm_start=True, overrides={"root_points": True})
    fresh = set(meta["warm_start_fresh"])
    want = {k for k in new.state_dict() if k.startswith(("root_pool.", "root_head.", "sigma_head."))}
    assert fresh == want, fresh ^ want
    trained = _root_trained_alone(tiny_dataset, tmp_path, base, "--root-points")
    assert trained.root_pool is not None
    olds, news = old.state_dict(), trained.state_dict()
    kept = {k for k in olds if k in news and torch.equal(news[k], olds[k])}
    assert kept == {k for k in olds if not k.startswith(("root_head.", "sigma_head."))}
    assert any(k.startswith("root_pool.") for k, v in news.items() if not torch.equal(v, new.state_dict()[k]))


def test_root_range_added_by_fine_tuning_starts_as_the_checkpoint_and_trains_the_root_alone(
    tiny_dataset, tmp_path, monkeypatch
):
    """`--init CK --root-range --train-only root`: the root's heads are widened by the RT range's
    inputs at zero weight, so the model starts with CK's outputs; the readout, new, learns on a
    range loss of its own; the dataset's range axis is recorded; only the root's parts move."""
    import torch

    from mmhri.perception.data import SplitTensors
    from mmhri.perception.train import losses, range_axis_of

    base = _checkpoint_predating("root_range", tiny_dataset, tmp_path, monkeypatch)
    old, _ = load_checkpoint(base)
    assert old.range_read is None
    ds = Dataset(tiny_dataset)
    axis = range_axis_of(ds)
    assert axis == pytest.approx({"range_first_m": 0.5, "range_step_m": 4.5 / 11})
    new, meta = load_checkpoint(base, warm_start=True, overrides={"root_range": True, **axis})
    assert set(meta["warm_start_fresh"]) == {k for k in new.state_dict() if k.startswith("range_read.")}
    data = SplitTensors.for_model(ds, "train", new.cfg)
    inputs, targets = data.batch(torch.arange(8)[None])
    with torch.no_grad():
        same, before = new(inputs), old(inputs)
    for k in ("root_m", "root_sigma_m", "pose_m", "action_logits"):
        torch.testing.assert_close(same[k], before[k])
    assert losses(new(inputs), targets, new.cfg, 1.0)["range"] > 0
    trained = _root_trained_alone(tiny_dataset, tmp_path, base, "--root-range")
    assert trained.cfg.root_range and trained.cfg.range_step_m == pytest.approx(axis["range_step_m"])
    olds, news = old.state_dict(), trained.state_dict()
    moved = {k for k in news if k not in olds or not torch.equal(news[k], olds[k])}
    assert any(k.startswith("range_read.") and not torch.equal(news[k], new.state_dict()[k]) for k in news)
    assert all(k.startswith(("range_read.", "root_head.", "sigma_head.")) for k in moved), moved


def test_an_override_the_model_cannot_take_is_one_line(tiny_dataset, tmp_path, monkeypatch):
    """`--root-features` on a checkpoint without the root's own attention: one line naming the
    change, exit 2, nothing written."""
    base = _checkpoint_predating("root_attention", tiny_dataset, tmp_path, monkeypatch, root_points=True)
    out = tmp_path / "x"
    res = _cli("train", "--data", tiny_dataset, "--split", "train", "-o", out, "--init", base, "--root-features")
    assert res.returncode == 2, res.stderr
    assert "cannot be changed to root_features = True" in res.stderr and "invalid root_features" in res.stderr
    errors = [line for line in res.stderr.splitlines() if "error" in line or "Traceback" in line]
    assert len(errors) == 1 and not (out / "config.json").exists()
    assert res.stderr.strip().count("\n") == 0, res.stderr  # that line alone: no progress bar before it


def test_knn_is_changed_by_fine_tuning_and_cpu_bf16_warns_where_it_is_emulated(tiny_dataset, tmp_path):
    """`--init CK --knn 8`: the same weights, 8 neighbours per point; `--cpu-bf16` on a CPU without
    bfloat16 instructions says, in one line, that it is slower there (and says nothing where it has them)."""
    import torch

    from mmhri.perception.train import cpu_runs_bf16_natively

    base, tuned = tmp_path / "base", tmp_path / "tuned"
    common = ("--data", tiny_dataset, "--split", "train", "--epochs", "1", "--max-steps", "1", "--batch", "16")
    assert _cli("train", *common, "-o", base).returncode == 0
    res = _cli("train", *common, "-o", tuned, "--init", base, "--knn", "8", "--lr", "1e-12", "--cpu-bf16")
    assert res.returncode == 0, res.stderr
    warned = [line for line in res.stderr.splitlines() if "--cpu-bf16 on a CPU without AVX512-BF16 or AMX" in line]
    assert len(warned) == (0 if cpu_runs_bf16_natively() else 1), res.stderr
    old, new = load_checkpoint(base)[0], load_checkpoint(tuned)[0]
    assert old.cfg.knn == 16 and new.cfg.knn == 8
    assert new.rpc.block1.attn.k == 8 and new.rpc.down.k == 8
    torch.testing.assert_close(new.rpc.embed[0].weight, old.rpc.embed[0].weight, atol=1e-6, rtol=0)  # lr ~0
    bad = _cli("train", *common, "-o", tmp_path / "x", "--init", base, "--knn", "0")
    assert bad.returncode == 2 and "invalid knn = 0" in bad.stderr and bad.stderr.strip().count("\n") == 0


def test_the_best_epoch_goes_each_metric_its_own_way_and_needs_the_metric():
    from mmhri.perception.metrics import lower_is_better
    from mmhri.perception.train import best_epoch

    history = [
        {"epoch": 1, "val": {"ACC": 0.70, "FPR": 0.09, "TE_cm": 30.0, "recall_1": float("nan")}},
        {"epoch": 2, "val": {"ACC": 0.80, "FPR": 0.12, "TE_cm": 25.0, "recall_1": 0.5}},
        {"epoch": 3, "val": {"ACC": 0.80, "FPR": 0.10, "TE_cm": 26.0, "recall_1": 0.4}},
    ]
    assert best_epoch(history, "ACC") == {"epoch": 2, "metric": "ACC", "value": 0.80}  # the earliest of equals
    assert best_epoch(history, "FPR")["epoch"] == 1 and best_epoch(history, "TE_cm")["epoch"] == 2
    assert best_epoch(history, "recall_1")["epoch"] == 2  # an undefined recall is never the best
    assert [lower_is_better(m) for m in ("FPR_collar", "recall_3_collar", "MPJPE_cm", "recall_x", "loss")] == [
        True, False, True, None, None,
    ]  # fmt: skip
    with pytest.raises(MmhriError, match="epoch 1's validation gave no MPJPE_cm"):
        best_epoch(history, "MPJPE_cm")
    with pytest.raises(MmhriError, match="validation gave no ACC .it gave nothing"):
        best_epoch([{"epoch": 1}], "ACC")


def test_keep_best_writes_the_epoch_best_on_validation_beside_the_last(tiny_dataset, tmp_path, monkeypatch):
    from mmhri.perception import train as train_mod

    from .conftest import tiny_config

    monkeypatch.setattr(train_mod, "model_config_for", lambda ds, method, split: tiny_config())
    ck = tmp_path / "ck"
    tc = TrainConfig(epochs=5, batch_frames=32, clip_len=8, lr=1e-2, seed=0, keep_best="TE_cm")
    train(tiny_dataset, "train", ck, tc=tc, val_split="test")
    _, meta = load_checkpoint(ck)
    te = [r["val"]["TE_cm"] for r in meta["train"]["history"]]
    best = meta["train"]["best"]
    assert best == {"epoch": int(np.argmin(te)) + 1, "metric": "TE_cm", "value": min(te)}
    assert best["epoch"] < tc.epochs  # (this seed's run is best before its last epoch: the copy is not the last)
    kept, kept_meta = load_checkpoint(ck / train_mod.BEST_DIR)  # a whole checkpoint: evaluate or --init takes it
    assert kept_meta["train"]["epochs_done"] == best["epoch"]
    again = evaluate_model(kept, Dataset(tiny_dataset), "test")  # its weights are that epoch's
    assert again["TE_cm"] == pytest.approx(best["value"], abs=1e-3)
    with pytest.raises(MmhriError, match="give --val-split"):
        train(tiny_dataset, "train", tmp_path / "no_val", tc=tc)
    assert not (tmp_path / "no_val").exists()


@pytest.mark.parametrize(
    ("extra", "said"),
    [
        (["--keep-best", "loss", "--val-split", "test"], "not a metric of an evaluation"),
        (["--keep-best", "ACC"], "give --val-split"),
        (["--keep-best", "ACC", "--val-split", "test", "--method", "waveman"], "--method waveman keeps its last"),
    ],
)
def test_cli_keep_best_refuses_what_it_cannot_choose_by(tiny_dataset, tmp_path, extra, said):
    res = _cli("train", "--data", tiny_dataset, "--split", "train", "-o", tmp_path / "ck", "--epochs", "1", *extra)
    assert res.returncode == 2 and said in res.stderr and res.stderr.strip().count("\n") == 0, res.stderr
    assert not (tmp_path / "ck").exists()


def test_cli_keep_best_says_which_epoch_it_kept(tiny_dataset, tmp_path):
    ck = tmp_path / "ck"
    args = ("--epochs", "2", "--max-steps", "1", "--batch", "16", "--val-split", "test", "--keep-best", "FPR")
    res = _cli("train", "--data", tiny_dataset, "--split", "train", "-o", ck, "--method", "drp-fusion", *args)
    assert res.returncode == 0, res.stderr
    best = json.loads((ck / "config.json").read_text())["train"]["best"]
    assert f"best epoch on test: {best['epoch']} (FPR" in res.stderr and (ck / "best" / "model.safetensors").exists()
    assert json.loads((ck / "best" / "config.json").read_text())["train"]["epochs_done"] == best["epoch"]
