"""The pose priors: the pose as a residual on the training poses' per-class median in the pose frame,
weighted by the frame's class probabilities (`DRPConfig.pose_prior`), or on a mixture of prototype
poses (k-means of the training poses), weighted by a learned choice (`DRPConfig.pose_prototypes`)."""

import math
import subprocess
import sys

import pytest
import torch

from mmhri.data.format import Dataset
from mmhri.errors import InvalidConfig, MmhriError
from mmhri.perception.checkpoint import load_checkpoint, save_checkpoint
from mmhri.perception.data import SplitTensors
from mmhri.perception.drp import DRPModel, class_probabilities
from mmhri.perception.person_frame import from_radial
from mmhri.perception.train import (
    PROTOTYPE_CHOICE_WEIGHT,
    TrainConfig,
    losses,
    nearest_prototype,
    pose_prior,
    pose_prototypes,
    train,
)
from mmhri.perception.train_track import TrackTrainConfig, train_track

from .conftest import tiny_config


def test_the_prior_is_each_class_s_pose_in_the_radial_frame_wherever_the_person_stands():
    torch.manual_seed(0)
    cfg = tiny_config(n_classes=4, pose_frame="radial")
    canonical = torch.randn(4, cfg.n_joints, 3) * 0.3  # each class's pose as seen from the radar's side
    action = torch.tensor([0, 1, 2] * 30)  # class 3 has no frame
    azimuth = torch.linspace(-math.radians(60), math.radians(60), len(action))
    range_m = torch.linspace(1.0, 4.5, len(action))
    root = torch.stack([range_m * azimuth.sin(), range_m * azimuth.cos(), torch.full_like(range_m, 1.0)], -1)
    joints = root[:, None] + from_radial(canonical[action], root)  # the same pose, turned to face the radar
    prior = pose_prior(joints, root, action, cfg)
    torch.testing.assert_close(prior[:3], canonical[:3], atol=1e-5, rtol=0)
    everyone = canonical[action].median(0).values  # a class no training frame shows: every frame's median
    torch.testing.assert_close(prior[3], everyone, atol=1e-5, rtol=0)
    in_radar_frame = pose_prior(joints, root, action, tiny_config(pose_frame="radar"))
    torch.testing.assert_close(in_radar_frame[0], (joints - root[:, None])[action == 0].median(0).values)
    assert not torch.allclose(in_radar_frame[0], canonical[0], atol=1e-2)  # turned with the azimuth: not one pose


def test_class_probabilities_put_static_where_the_class_list_has_it():
    cfg = tiny_config(n_classes=4, static_class=2)
    out = {"active_logit": torch.tensor([0.0, 3.0]), "action_logits": torch.tensor([[0.0, 0.0, 0.0], [9.0, 0.0, 0.0]])}
    p = class_probabilities(out, cfg)
    torch.testing.assert_close(p.sum(-1), torch.ones(2))
    torch.testing.assert_close(p[0], torch.tensor([1 / 6, 1 / 6, 0.5, 1 / 6]))
    assert p[1].argmax() == 0 and p[1, 2] == pytest.approx(1 - torch.sigmoid(torch.tensor(3.0)).item())
    no_static = class_probabilities({"action_logits": torch.zeros(3)}, tiny_config(n_classes=3, static_class=None))
    torch.testing.assert_close(no_static, torch.full((3,), 1 / 3))


def test_a_new_pose_prior_model_serves_its_prior_mixture(tiny_dataset):
    """Its head's last layer starts at zero: the pose is the prior of the likely classes, turned
    by the estimated root's azimuth."""
    torch.manual_seed(1)
    cfg = tiny_config(pose_prior=True)
    model = DRPModel(cfg).eval()
    assert model.pose_prior_m is not None
    model.pose_prior_m.copy_(torch.randn_like(model.pose_prior_m) * 0.3)
    inputs, _ = SplitTensors.for_model(Dataset(tiny_dataset), "test", cfg).batch(torch.arange(6)[None])
    with torch.no_grad():
        out = model(inputs)
    mixture = torch.einsum("btc,cjk->btjk", class_probabilities(out, cfg), model.pose_prior_m)
    torch.testing.assert_close(out["pose_m"], from_radial(mixture, out["root_m"]), atol=1e-5, rtol=0)
    plain = DRPModel(tiny_config())
    assert plain.pose_prior_m is None and "pose_prior_m" not in plain.state_dict()


def test_a_pose_only_fine_tune_with_the_prior_keeps_the_root_track(tiny_dataset, tmp_path):
    """`mmhri train --init TRACKED --pose-prior --train-only pose`: the prior from the training
    split, the pose head and person pooling trained, every other weight and the learned root track
    (its weights and its record) the checkpoint's; a whole-model fine-tune would drop the track."""
    torch.manual_seed(0)
    ds = Dataset(tiny_dataset)
    net = tmp_path / "net"
    save_checkpoint(net, DRPModel(tiny_config()), {"classes": ds.classes, "method": "drp-mssm"})
    tracked = train_track(
        net, tiny_dataset, "train", "test", tmp_path / "tracked", TrackTrainConfig(epochs=2, hidden=4)
    )
    tuned = tmp_path / "tuned"
    res = subprocess.run(
        [sys.executable, "-m", "mmhri.cli", "train", "--data", str(tiny_dataset), "--split", "train", "-o", str(tuned),
         "--epochs", "1", "--max-steps", "3", "--batch", "16", "--lr", "1e-2", "--init", str(tracked),
         "--pose-prior", "--train-only", "pose"],
        capture_output=True, text=True,
    )  # fmt: skip
    assert res.returncode == 0, res.stderr
    (old, old_meta), (new, meta) = load_checkpoint(tracked), load_checkpoint(tuned)
    assert new.cfg.pose_prior and new.track is not None and meta["track"] == old_meta["track"]
    data = SplitTensors.for_model(ds, "train", new.cfg)
    assert data.joints is not None and data.root is not None and new.pose_prior_m is not None
    torch.testing.assert_close(new.pose_prior_m, pose_prior(data.joints, data.root, data.action, new.cfg))
    olds, news = old.state_dict(), new.state_dict()
    moved = {k for k in olds if not torch.equal(news[k], olds[k])}
    assert moved and all(k.startswith(("pose_head.", "person_pool.")) for k in moved), moved
    assert any(k.startswith("pose_head.2.") for k in moved)  # the residual learns (it started at zero)
    assert [step["checkpoint"] for step in meta["lineage"]] == ["tracked"]


def _people_facing_the_radar(canonical: torch.Tensor, which: torch.Tensor, noise_m: float = 0.01):
    """Frames of the poses canonical[which] [N, J, 3] (the radial frame), each person at its own
    azimuth and range and turned to face the radar, with joint noise -> (joints, roots)."""
    g = torch.Generator().manual_seed(3)
    n = len(which)
    azimuth = (torch.rand(n, generator=g) - 0.5) * math.radians(120)
    range_m = 1.0 + 3.5 * torch.rand(n, generator=g)
    root = torch.stack([range_m * azimuth.sin(), range_m * azimuth.cos(), torch.full_like(range_m, 0.9)], -1)
    pose = canonical[which] + noise_m * torch.randn(n, *canonical.shape[1:], generator=g)
    return root[:, None] + from_radial(pose, root), root


def test_the_prototypes_are_the_pose_clusters_in_the_radial_frame():
    """k-means finds the poses people take wherever they stand (sitting, waving with the left hand:
    what the class does not tell), and each frame's nearest prototype is its own pose's."""
    torch.manual_seed(0)
    cfg = tiny_config(pose_frame="radial", pose_prototypes=3)
    canonical = torch.randn(3, cfg.n_joints, 3) * 0.3
    which = torch.arange(300) % 3
    joints, root = _people_facing_the_radar(canonical, which)
    protos = pose_prototypes(joints, root, cfg, seed=0)
    assert protos.shape == (3, cfg.n_joints, 3)
    match = (canonical[:, None] - protos[None]).norm(dim=-1).mean(-1).argmin(1)  # each pose's prototype
    assert sorted(match.tolist()) == [0, 1, 2]
    torch.testing.assert_close(protos[match], canonical, atol=0.01, rtol=0)  # 1 cm noise, 100 frames each
    nearest = nearest_prototype(joints - root[:, None], root, protos, cfg)
    assert torch.equal(nearest, match[which])
    assert torch.equal(pose_prototypes(joints, root, cfg, seed=0), protos)  # seeded
    with pytest.raises(MmhriError, match="need as many training frames"):
        pose_prototypes(joints[:2], root[:2], cfg)


def test_a_new_prototype_model_serves_the_mixture_of_its_choice(tiny_dataset):
    """The residual and the choice start at zero: the pose is the prototypes' mean, turned by the
    estimated root's azimuth; a trained choice mixes the prototypes by its softmax."""
    torch.manual_seed(2)
    cfg = tiny_config(pose_prototypes=4)
    model = DRPModel(cfg).eval()
    assert model.pose_prototypes_m is not None and model.pose_prior_m is None
    model.pose_prototypes_m.copy_(torch.randn_like(model.pose_prototypes_m) * 0.3)
    inputs, _ = SplitTensors.for_model(Dataset(tiny_dataset), "test", cfg).batch(torch.arange(6)[None])
    with torch.no_grad():
        out = model(inputs)
    assert torch.equal(out["pose_choice_logits"], torch.zeros(1, 6, 4))
    even = model.pose_prototypes_m.mean(0).expand(1, 6, -1, -1)
    torch.testing.assert_close(out["pose_m"], from_radial(even, out["root_m"]), atol=1e-5, rtol=0)
    choice = model.pose_choice
    assert choice is not None
    torch.nn.init.normal_(choice[-1].weight)
    with torch.no_grad():
        out = model(inputs)
    mixture = torch.einsum("btk,kjc->btjc", out["pose_choice_logits"].softmax(-1), model.pose_prototypes_m)
    torch.testing.assert_close(out["pose_m"], from_radial(mixture, out["root_m"]), atol=1e-5, rtol=0)
    for bad in ({"pose_prototypes": 1}, {"pose_prototypes": 4, "pose_prior": True}):
        with pytest.raises(InvalidConfig, match="pose_prototypes"):
            tiny_config(**bad)


def test_the_choice_loss_is_the_cross_entropy_of_the_nearest_prototype():
    cfg = tiny_config(pose_prototypes=3)
    canonical = torch.randn(3, cfg.n_joints, 3, generator=torch.Generator().manual_seed(4)) * 0.3
    which = torch.tensor([2, 0, 1, 1])
    joints, root = _people_facing_the_radar(canonical, which, noise_m=0.0)
    targets = {
        "action": torch.zeros(1, 4, dtype=torch.long),
        "root_m": root[None],
        "pose_m": (joints - root[:, None])[None],
    }
    out = {
        "active_logit": torch.zeros(1, 4),
        "action_logits": torch.zeros(1, 4, 3),
        "root_m": root[None],
        "pose_m": targets["pose_m"],
    }
    right = torch.nn.functional.one_hot(which, 3).float()[None] * 20
    for logits, expected in ((right, 0.0), (torch.zeros(1, 4, 3), math.log(3))):
        parts = losses({**out, "pose_choice_logits": logits}, targets, cfg, 1.0, pose_prototypes_m=canonical)
        assert float(parts["choice"]) == pytest.approx(PROTOTYPE_CHOICE_WEIGHT * expected, abs=1e-6)
    assert "choice" not in losses({**out, "pose_choice_logits": right}, targets, cfg, 1.0)  # no prototypes given


def test_a_pose_only_fine_tune_onto_prototypes_replaces_the_class_prior(tiny_dataset, tmp_path):
    """From a checkpoint with the class prior: the prior goes, the prototypes come from the
    training split (seeded), and only the pose's modules (head, person pooling, choice) move."""
    torch.manual_seed(0)
    ds = Dataset(tiny_dataset)
    net = tmp_path / "net"
    save_checkpoint(net, DRPModel(tiny_config(pose_prior=True)), {"classes": ds.classes, "method": "drp-mssm"})
    tc = TrainConfig(epochs=1, batch_frames=16, clip_len=4, max_steps_per_epoch=3, lr=1e-2, train_only="pose", seed=7)
    tuned = train(
        tiny_dataset,
        "train",
        tmp_path / "tuned",
        tc=tc,
        init=net,
        model_overrides={"pose_prototypes": 4},
    )
    (old, _), (new, meta) = load_checkpoint(net), load_checkpoint(tuned)
    assert not new.cfg.pose_prior and new.cfg.pose_prototypes == 4 and new.pose_prior_m is None
    data = SplitTensors.for_model(ds, "train", new.cfg)
    assert data.joints is not None and data.root is not None and new.pose_prototypes_m is not None
    torch.testing.assert_close(new.pose_prototypes_m, pose_prototypes(data.joints, data.root, new.cfg, seed=7))
    olds, news = old.state_dict(), new.state_dict()
    moved = {k for k in news if k in olds and not torch.equal(news[k], olds[k])}
    assert moved and all(k.startswith(("pose_head.", "person_pool.")) for k in moved), moved
    assert not torch.equal(news["pose_choice.2.weight"], torch.zeros_like(news["pose_choice.2.weight"]))  # it learned
    assert "choice" in meta["train"]["history"][-1]
