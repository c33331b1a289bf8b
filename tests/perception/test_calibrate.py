"""`mmhri calibrate`: the served decision's logit offsets, fitted on a validation split."""

import json
import subprocess
import sys

import numpy as np
import pytest
import torch

from mmhri.data.format import Dataset
from mmhri.errors import MmhriError
from mmhri.perception.calibrate import calibrate_checkpoint, class_recalls, decide, fit_offsets
from mmhri.perception.checkpoint import load_checkpoint
from mmhri.perception.drp import predicted_class
from mmhri.perception.evaluate import evaluate_checkpoint
from mmhri.perception.weight_average import average_checkpoints

from .conftest import grow, tiny_config


def _cli(*args):
    return subprocess.run([sys.executable, "-m", "mmhri.cli", *map(str, args)], capture_output=True, text=True)


def test_the_numpy_rule_is_the_served_one():
    """`decide` (what calibration scores) and `drp.predicted_class` (what is served) agree."""
    g = torch.Generator().manual_seed(0)
    out = {"action_logits": torch.randn(500, 3, generator=g), "active_logit": torch.randn(500, generator=g)}
    for active, actions in ((0.0, ()), (0.4, (0.6, -0.2, 0.0)), (-1.0, (0.0, 1.5, 0.0))):
        cfg = tiny_config(active_offset=active, action_offsets=actions)
        served = predicted_class(out, cfg).numpy()
        mine = decide(out["active_logit"].numpy(), out["action_logits"].numpy(), 0, active, actions or None)
        np.testing.assert_array_equal(served, mine)
    assert len(np.unique(served)) == 4


def _drifted(n: int = 4000, drift: float = 1.2, seed: int = 0):
    """Frames of 4 balanced classes with logits that tell them, the azimuth wave's logit drifted
    down by `drift` (as in a world the network never saw)."""
    rng = np.random.default_rng(seed)
    true = rng.integers(0, 4, n)
    active = np.where(true > 0, 1.5, -1.5) + rng.normal(0, 1.2, n)
    actions = 2.0 * np.eye(3)[np.maximum(true - 1, 0)] * (true > 0)[:, None] + rng.normal(0, 1.0, (n, 3))
    actions[:, 0] -= drift
    return true, active, actions


def _fpr(true, pred) -> float:
    return float((pred[true == 0] != 0).mean())


def test_fitted_offsets_undo_a_drift_without_more_false_activations():
    true, active, actions = _drifted()
    before = decide(active, actions, 0)
    fpr = _fpr(true, before)
    a, o = fit_offsets(true, active, actions, 0, max_fpr=fpr)
    after = decide(active, actions, 0, a, o)
    r0, r1 = class_recalls(true, before, 4), class_recalls(true, after, 4)
    assert r1.mean() > r0.mean() + 0.04  # the drifted class is won back ...
    assert r1[1] > r0[1] + 0.2 and 0.8 <= o[0] - o[2] <= 1.7  # ... by about the drift
    assert _fpr(true, after) <= fpr and o[2] == 0  # no more false activations; the last action's stays 0
    # a lower ceiling on the FPR: the active logit is pulled down to meet it
    a2, o2 = fit_offsets(true, active, actions, 0, max_fpr=fpr / 2)
    assert a2 < 0 and _fpr(true, decide(active, actions, 0, a2, o2)) <= fpr / 2
    # without a drift there is little to win: the offsets stay small
    true, active, actions = _drifted(drift=0.0, seed=1)
    _, o3 = fit_offsets(true, active, actions, 0, max_fpr=_fpr(true, decide(active, actions, 0)))
    assert np.abs(o3).max() <= 0.35


def test_an_fpr_no_offset_reaches_is_one_clear_error():
    true = np.array([0, 0, 1, 2, 3] * 20)
    active = np.where(true == 0, 10.0, 5.0)  # static frames look active beyond any offset's reach
    with pytest.raises(MmhriError, match="FPR"):
        fit_offsets(true, active, np.zeros((true.size, 3)), 0, max_fpr=0.0)


def test_calibrate_writes_a_checkpoint_that_serves_its_offsets(fine_tunes, tiny_dataset, tmp_path):
    out = tmp_path / "cal"
    args = ("--data", tiny_dataset, "--split", "test")
    res = _cli("calibrate", "--checkpoint", fine_tunes / "base", *args, "-o", out, "--max-fpr", "1", "--json")
    assert res.returncode == 0, res.stderr
    record = json.loads(res.stdout)
    (net, _), (cal, meta) = load_checkpoint(fine_tunes / "base"), load_checkpoint(out)
    assert meta["calibration"] == record and record["split"] == "test" and record["max_fpr"] == 1.0
    assert cal.cfg.active_offset == record["active_offset"] and list(cal.cfg.action_offsets) == record["action_offsets"]
    for k, v in net.state_dict().items():  # the weights are the network's
        torch.testing.assert_close(cal.state_dict()[k], v, rtol=0, atol=0)
    # what calibration scored is what evaluate measures of the written checkpoint (the served rule)
    ev, _, _ = evaluate_checkpoint(out, Dataset(tiny_dataset), "test")
    assert ev["ACC"] == pytest.approx(record["calibrated"]["ACC"], abs=1e-4)
    assert ev["FPR"] == pytest.approx(record["calibrated"]["FPR"], abs=1e-4)
    mean = lambda r: np.mean([v for k, v in r.items() if k.startswith("recall_")])  # noqa: E731
    assert mean(record["calibrated"]) >= mean(record["network"])
    # calibrating again starts from the network's own logits, not from the offsets already there
    again = calibrate_checkpoint(out, tiny_dataset, "test", tmp_path / "again", max_fpr=1.0)
    assert again["action_offsets"] == record["action_offsets"] and again["network"] == record["network"]
    # one line, exit 2, nothing lost: -o holding another checkpoint, or the checkpoint itself
    for target in (fine_tunes / "seed1", fine_tunes / "base"):
        before = (target / "config.json").read_text()
        res = _cli("calibrate", "--checkpoint", fine_tunes / "base", *args, "-o", target)
        assert res.returncode == 2 and "already holds a checkpoint" in res.stderr and len(res.stderr.splitlines()) == 1
        assert (target / "config.json").read_text() == before
    # a fine-tune starts without them (they were fitted to the init's logits), an average refuses them
    grown = tmp_path / "grown"
    grow(tiny_dataset, out, grown)
    assert load_checkpoint(grown)[0].cfg.active_offset == 0 and load_checkpoint(grown)[0].cfg.action_offsets == ()
    with pytest.raises(MmhriError, match="calibrated"):
        average_checkpoints([out, fine_tunes / "seed1"], tmp_path / "avg")
