"""`mmhri average`: the mean of the weights of fine-tunes of one checkpoint (a model soup)."""

import json
import subprocess
import sys

import pytest
import torch

from mmhri.errors import MmhriError
from mmhri.perception.checkpoint import load_checkpoint
from mmhri.perception.train import TrainConfig, train
from mmhri.perception.weight_average import average_checkpoints

from .conftest import grow


def _cli(*args):
    return subprocess.run([sys.executable, "-m", "mmhri.cli", *map(str, args)], capture_output=True, text=True)


def test_the_average_is_the_mean_of_the_weights_and_names_its_ingredients(fine_tunes, tiny_dataset, tmp_path):
    out = tmp_path / "avg"
    res = _cli("average", fine_tunes / "seed1", fine_tunes / "seed2", "-o", out)
    assert res.returncode == 0, res.stderr
    (a, _), (b, _), (avg, meta) = (load_checkpoint(p) for p in (fine_tunes / "seed1", fine_tunes / "seed2", out))
    sa, sb, s = a.state_dict(), b.state_dict(), avg.state_dict()
    moved = [k for k in s if s[k].is_floating_point() and not torch.equal(sa[k], sb[k])]
    assert len(moved) > 10  # the two seeds made two different networks ...
    for k in s:  # ... and the average is their mean, batch-norm statistics included
        want = (sa[k] + sb[k]) / 2 if s[k].is_floating_point() else sa[k]
        torch.testing.assert_close(s[k], want, rtol=0, atol=1e-6, msg=k)
    assert meta["train"]["init"] == "base" and [r["seed"] for r in meta["train"]["average_of"]] == [1, 2]
    assert [(r["checkpoint"], r["split"]) for r in meta["train"]["average_of"]] == [
        ("seed1", "train"),
        ("seed2", "train"),
    ]
    assert all("history" not in r for r in meta["train"]["average_of"])
    assert meta["lineage"][-1]["checkpoint"] == "base" and meta["split"] == "train"
    # the average serves and fine-tunes like any checkpoint: evaluate reads it, train --init grows from it
    res = _cli("evaluate", "--checkpoint", out, "--data", tiny_dataset, "--split", "test", "--json")
    assert res.returncode == 0, res.stderr
    assert json.loads(res.stdout)["frames"] == 80
    grown = tmp_path / "grown"
    grow(tiny_dataset, out, grown)
    assert load_checkpoint(grown)[1]["lineage"][-1]["train"]["average_of"][1]["seed"] == 2


def test_the_average_of_fine_tunes_on_other_splits_has_learned_from_their_union(fine_tunes, tiny_dataset, tmp_path):
    on_test = tmp_path / "on_test"
    tc = TrainConfig(epochs=1, batch_frames=16, clip_len=4, lr=1e-2, seed=3, max_steps_per_epoch=2)
    train(tiny_dataset, "test", on_test, tc=tc, init=fine_tunes / "base")
    _, meta = load_checkpoint(
        average_checkpoints([fine_tunes / "seed1", on_test, fine_tunes / "seed2"], tmp_path / "avg")
    )
    assert meta["split"] == "train+test" and meta["dataset"] == "ds"
    assert [r["split"] for r in meta["train"]["average_of"]] == ["train", "test", "train"]


def test_what_cannot_be_averaged_is_one_line_and_writes_nothing(fine_tunes, tmp_path):
    base, s1, s2 = fine_tunes / "base", fine_tunes / "seed1", fine_tunes / "seed2"
    out = tmp_path / "avg"
    for args, said in (
        ((s1,), "two or more"),
        ((s1, fine_tunes / "." / "seed1"), "given twice"),
        ((s1, tmp_path / "nothing"), "not a checkpoint"),
    ):
        with pytest.raises(MmhriError, match=said):
            average_checkpoints(list(args), out)
        assert not out.exists()
    res = _cli("average", base, s1, "-o", out)  # base starts from nothing, seed1 from base
    assert res.returncode == 2 and "not fine-tuned from the checkpoint" in res.stderr, res.stderr
    assert res.stderr.strip().count("\n") == 0 and not out.exists()
    # a written checkpoint is never overwritten
    out.mkdir()
    (out / "config.json").write_text("{}")
    with pytest.raises(MmhriError, match="already holds a checkpoint"):
        average_checkpoints([s1, s2], out)
    assert (out / "config.json").read_text() == "{}"


def test_networks_of_another_shape_or_with_a_track_are_refused(fine_tunes, tiny_dataset, tmp_path):
    from mmhri.perception.train_track import TrackTrainConfig, train_track

    tracked = tmp_path / "tracked"
    train_track(fine_tunes / "seed1", tiny_dataset, "train", "test", tracked, TrackTrainConfig(epochs=1))
    with pytest.raises(MmhriError, match="has a learned root track"):
        average_checkpoints([tracked, fine_tunes / "seed2"], tmp_path / "avg")
    other = tmp_path / "other"  # the same start, a wider network
    config = json.loads((fine_tunes / "seed2" / "config.json").read_text())
    other.mkdir()
    model, _ = load_checkpoint(fine_tunes / "seed2")
    from dataclasses import replace

    from mmhri.perception.checkpoint import save_checkpoint
    from mmhri.perception.drp import DRPModel

    save_checkpoint(
        other, DRPModel(replace(model.cfg, feature_dim=24)), {k: v for k, v in config.items() if k != "model"}
    )
    with pytest.raises(MmhriError, match="model config differs"):
        average_checkpoints([fine_tunes / "seed1", other], tmp_path / "avg")
    assert not (tmp_path / "avg").exists()
