"""The learned root track: known answers of its gain, learning which frames to trust, and
training one for a checkpoint (written, served by evaluate, its inputs cached, dropped on a warm start)."""

import numpy as np
import pytest
import torch

from mmhri.data.format import Dataset
from mmhri.errors import InvalidConfig
from mmhri.perception.checkpoint import load_checkpoint, save_checkpoint
from mmhri.perception.drp import DRPModel
from mmhri.perception.evaluate import predict_split
from mmhri.perception.root_track import MIN_SIGMA_M, RootTrack, evidence_size
from mmhri.perception.train import init_overrides
from mmhri.perception.train_track import TrackTrainConfig, fit_track, track_error_m, train_track

from .conftest import tiny_config

ROOT_RANGE = dict(root_points=True, root_attention=True, root_range=True, range_first_m=0.5, range_step_m=0.4)


def _forced(gain_bias: float) -> RootTrack:
    track = RootTrack(evidence_size(False), hidden=4)
    with torch.no_grad():
        track.gain.weight.zero_()
        track.gain.bias.fill_(gain_bias)
    return track


def test_the_gain_follows_or_holds_and_streaming_equals_batched():
    torch.manual_seed(0)
    roots = torch.randn(2, 6, 3)
    evidence = torch.stack([torch.full((2, 6), -1.0), torch.rand(2, 6)], -1)  # log σ, p_active
    with torch.no_grad():
        follow, sigma, _ = _forced(30.0)(roots, evidence)
        held, _, _ = _forced(-30.0)(roots, evidence)
    torch.testing.assert_close(follow, roots)  # gain 1: the network's root each frame
    torch.testing.assert_close(held, roots[:, :1].expand(-1, 6, -1))  # gain 0: the first frame's root kept
    assert (sigma >= MIN_SIGMA_M).all()
    track = RootTrack(evidence_size(False), hidden=4)
    with torch.no_grad():
        batched, batched_sigma, end = track(roots, evidence)
        state, steps = None, []
        for t in range(6):
            est, sig, state = track.step(roots[:, t], evidence[:, t], state)
            steps.append((est, sig))
    torch.testing.assert_close(torch.stack([e for e, _ in steps], 1), batched)
    torch.testing.assert_close(torch.stack([s for _, s in steps], 1), batched_sigma)
    assert end is not None and state is not None
    torch.testing.assert_close(end.root_m, state.root_m)


def _flagged_episodes(rng, n: int, frames: int = 40):
    """A still person per episode; the network's root is right (±5 cm) where its σ is small and
    1-2 m off where its σ is large (the person out of the cloud): 40 % of the frames."""
    eps = []
    for _ in range(n):
        true = np.tile(rng.uniform([-1, 1, -0.5], [1, 4, 0]), (frames, 1)).astype(np.float32)
        lost = rng.random(frames) < 0.4
        lost[0] = False
        root = true + rng.normal(0, 0.05, (frames, 3)).astype(np.float32)
        root[lost] += rng.uniform(1, 2, (lost.sum(), 1)).astype(np.float32) * rng.normal(0, 1, (lost.sum(), 3)).astype(
            np.float32
        )
        log_sigma = np.where(lost, np.log(1.0), np.log(0.1)) + rng.normal(0, 0.1, frames)
        ev = np.stack([log_sigma, rng.random(frames)], -1).astype(np.float32)
        eps.append((root, ev, true))
    return eps


def test_the_track_learns_to_keep_the_frames_its_evidence_trusts():
    rng = np.random.default_rng(0)
    train, val = _flagged_episodes(rng, 48), _flagged_episodes(rng, 16)
    raw_m = np.mean([np.linalg.norm(r - t, axis=-1).mean() for r, _, t in val])
    torch.manual_seed(0)
    track = RootTrack(evidence_size(False), hidden=8)
    history = fit_track(track, train, val, TrackTrainConfig(epochs=25, batch_episodes=16, lr=1e-2))
    learned_m = track_error_m(track, val)
    assert learned_m < 0.3 * raw_m, (learned_m, raw_m)  # the flagged frames are not taken
    assert learned_m * 100 == pytest.approx(min(h["val_TE_cm"] for h in history), abs=0.01)  # the best epoch kept


def test_track_config_refuses_bad_values():
    with pytest.raises(InvalidConfig, match="epochs"):
        TrackTrainConfig(epochs=0)


def _checkpoint(tiny_dataset, tmp_path):
    ds = Dataset(tiny_dataset)
    torch.manual_seed(0)
    model = DRPModel(tiny_config(**ROOT_RANGE))
    ck = tmp_path / "ck"
    save_checkpoint(ck, model, {"classes": ds.classes, "method": "drp-mssm"})
    return ds, ck


def test_a_trained_track_is_served_by_evaluate_cached_and_dropped_on_a_warm_start(tiny_dataset, tmp_path, monkeypatch):
    ds, ck = _checkpoint(tiny_dataset, tmp_path)
    out = train_track(ck, tiny_dataset, "train", "test", tmp_path / "tracked", TrackTrainConfig(epochs=3, hidden=4))
    model, meta = load_checkpoint(out)
    assert model.track is not None and model.cfg.root_track and model.cfg.track_hidden == 4
    assert [h["epoch"] for h in meta["track"]["history"]] == [1, 2, 3] and meta["track"]["init"] == "ck"
    base, _ = load_checkpoint(ck)  # the network itself unchanged
    for k, v in base.state_dict().items():
        torch.testing.assert_close(model.state_dict()[k], v)
    p = predict_split(model, ds, "test")
    with torch.no_grad():
        cuts = np.flatnonzero(np.diff(p["episode"])) + 1
        for root, ev, served in zip(
            np.split(p["root_net"], cuts), np.split(p["evidence"], cuts), np.split(p["root_pred"], cuts), strict=True
        ):
            est, _, _ = model.track(torch.from_numpy(root)[None], torch.from_numpy(ev)[None])
            np.testing.assert_allclose(served, est[0].numpy(), atol=1e-5)  # the track, not the hold
    assert min(h["val_TE_cm"] for h in meta["track"]["history"]) == pytest.approx(
        100 * np.linalg.norm(p["root_pred"] - p["root_true"], axis=-1).mean(), abs=0.01
    )

    again = train_track(out, tiny_dataset, "train", "test", tmp_path / "again", TrackTrainConfig(epochs=3, hidden=4))
    retracked, _ = load_checkpoint(again)  # a checkpoint's own track is not where a new one starts
    for k, v in retracked.state_dict().items():
        torch.testing.assert_close(model.state_dict()[k], v)

    def no_network(*args, **kwargs):
        raise AssertionError("the network's outputs should come from the cache")

    monkeypatch.setattr("mmhri.perception.train_track.network_outputs", no_network)
    train_track(ck, tiny_dataset, "train", "test", tmp_path / "tracked", TrackTrainConfig(epochs=1, hidden=4, seed=1))
    warm, _ = load_checkpoint(out, warm_start=True, overrides=init_overrides(ds, None))
    assert warm.track is None and not warm.cfg.root_track  # retraining the network drops its track


def test_train_track_bad_input_is_one_line_and_writes_nothing(tiny_dataset, tmp_path):
    import subprocess
    import sys

    _, ck = _checkpoint(tiny_dataset, tmp_path)
    out = tmp_path / "x"
    for args, said in (
        (["--epochs", "0"], "invalid epochs = 0"),
        (["--split", "nosuch"], "no split 'nosuch'"),
        (["--pose"], "a pose track needs a model with a pose and a root track"),  # the network has no root track
        (["--points", "8"], "--points is a pose track's"),  # a root track reads no points
        (["--pose", "--points", "-1"], "must be >= 0"),
    ):
        res = subprocess.run(
            [sys.executable, "-m", "mmhri.cli", "train-track", "--init", str(ck), "--data", str(tiny_dataset),
             "--split", "train", "--val-split", "test", "-o", str(out), *args],
            capture_output=True, text=True,
        )  # fmt: skip
        assert res.returncode == 2, res.stderr
        assert said in res.stderr and res.stderr.strip().count("\n") == 0, res.stderr
        assert not out.exists()


def test_a_diverged_track_is_one_line_not_a_checkpoint_of_nan(monkeypatch):
    from mmhri.errors import MmhriError

    rng = np.random.default_rng(1)
    eps = _flagged_episodes(rng, 4, frames=10)
    monkeypatch.setattr("mmhri.perception.train_track.track_error_m", lambda track, episodes: float("nan"))
    with pytest.raises(MmhriError, match="diverged at epoch 1"):
        fit_track(RootTrack(evidence_size(False), hidden=4), eps, eps, TrackTrainConfig(epochs=2))


def test_a_network_checkpoint_is_never_overwritten_and_a_tracked_one_is_not_resumed(tiny_dataset, tmp_path):
    from mmhri.errors import MmhriError
    from mmhri.perception.train import TrainConfig, train

    ds, ck = _checkpoint(tiny_dataset, tmp_path)
    before = (ck / "config.json").read_bytes()
    with pytest.raises(MmhriError, match="without a track"):
        train_track(ck, tiny_dataset, "train", "test", ck, TrackTrainConfig(epochs=1, hidden=4))
    assert (ck / "config.json").read_bytes() == before
    out = train_track(ck, tiny_dataset, "train", "test", tmp_path / "tracked", TrackTrainConfig(epochs=1, hidden=4))
    with pytest.raises(MmhriError, match="no train_state.pt to resume"):
        train(tiny_dataset, "train", out, "drp-mssm", TrainConfig(epochs=2), resume=True)
