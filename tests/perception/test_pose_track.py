"""The learned pose track: its cues on point sets with known answers, a new track serving the
network's pose, learning a habit (the waving hand) that only some frames show, and training one
for a checkpoint (written, served by evaluate, its inputs cached, dropped where it is stale)."""

import math

import numpy as np
import pytest
import torch

from mmhri.data.format import Dataset
from mmhri.errors import InvalidConfig, MmhriError
from mmhri.perception.checkpoint import load_checkpoint, save_checkpoint
from mmhri.perception.drp import DRPConfig, DRPModel
from mmhri.perception.evaluate import predict_split
from mmhri.perception.pose_track import (
    MOVING_MPS,
    NEAR_M,
    NEAR_POINTS,
    PointsSeen,
    PoseTrack,
    near_points,
    pose_cues,
)
from mmhri.perception.train import init_overrides
from mmhri.perception.train_track import (
    TrackTrainConfig,
    fit_pose_track,
    pose_error_m,
    train_track,
)

from .conftest import tiny_config


def _cloud(rows):
    """rows of (x, y, z, v) -> points [1, 1, N, 6] (energy and age zero) and a mask of all."""
    pts = torch.zeros(1, 1, len(rows), 6)
    pts[0, 0, :, :4] = torch.tensor(rows, dtype=torch.float32)
    return pts, torch.ones(1, 1, len(rows), dtype=torch.bool)


@pytest.mark.parametrize("azimuth_deg", [0.0, 40.0, -65.0])
def test_cues_read_the_moving_hands_side_and_the_bodys_top_wherever_the_person_stands(azimuth_deg):
    a = math.radians(azimuth_deg)
    root = torch.tensor([2.5 * math.sin(a), 2.5 * math.cos(a), -0.3])
    lateral = torch.tensor([math.cos(a), -math.sin(a), 0.0])  # the radar's right, seen along the line to the person
    forward = torch.tensor([math.sin(a), math.cos(a), 0.0])

    def at(side_m, ahead_m, up_m, v):
        p = root + side_m * lateral + ahead_m * forward + torch.tensor([0.0, 0.0, up_m])
        return [*p.tolist(), v]

    def cloud(hand):  # hand = +1: the waving hand on the radar's right, -1 on its left
        return [
            at(hand * 0.40, -0.1, 0.5, 0.6),  # the waving hand: two returns
            at(hand * 0.30, -0.1, 0.4, -0.2),
            at(0.0, 0.0, 0.0, 0.02),  # the still body: near, not moving
            at(-0.1, 0.05, 0.9, 0.01),  # the head: the top
            at(-(NEAR_M + 0.2), 0.0, 1.5, 0.8),  # a fast return out of reach: not the person's
            at(0.1, 0.0, 0.2, MOVING_MPS / 2),  # slower than a moving return
        ]

    rows = cloud(+1)
    pts, mask = _cloud(rows)
    cues = pose_cues(pts, mask, root[None, None])[0, 0]
    side, mass, top, near = cues.tolist()
    assert side == pytest.approx((0.40 * 0.6 + 0.30 * 0.2) / 0.8, abs=1e-5)
    assert mass == pytest.approx(math.log1p(0.8), abs=1e-5)
    assert top == pytest.approx(0.9, abs=1e-5)
    assert near == pytest.approx(math.log1p(5), abs=1e-5)
    assert pose_cues(*_cloud(cloud(-1)), root[None, None])[0, 0, 0] == pytest.approx(-side, abs=1e-5)


def test_cues_of_an_empty_or_still_cloud_are_zero_and_masked_points_never_count():
    root = torch.tensor([[[0.0, 2.0, 0.0]]])
    pts, mask = _cloud([[0.3, 2.0, 0.5, 1.0], [0.0, 2.1, 0.2, 0.0]])
    mask[..., 0] = False  # the fast return is padding
    side, mass, top, near = pose_cues(pts, mask, root)[0, 0].tolist()
    assert (side, mass) == (0.0, 0.0) and top == pytest.approx(0.2) and near == pytest.approx(math.log1p(1))
    none = pose_cues(pts, torch.zeros_like(mask), root)[0, 0]
    assert torch.equal(none, torch.zeros(4))


def test_near_points_are_the_strongest_returns_near_the_root_in_its_radial_frame():
    a = math.radians(30.0)
    root = torch.tensor([2.0 * math.sin(a), 2.0 * math.cos(a), -0.2])
    lateral = torch.tensor([math.cos(a), -math.sin(a), 0.0])  # x' at this azimuth
    forward = torch.tensor([math.sin(a), math.cos(a), 0.0])  # y'
    rows = []
    for i in range(NEAR_POINTS + 10):  # more near returns than are kept: the weakest 10 go
        p = root + 0.3 * lateral + 0.2 * forward + torch.tensor([0.0, 0.0, 0.5])
        rows.append([*p.tolist(), 0.4, -float(i) / 100, 0.5])
    far = root + (NEAR_M + 0.1) * lateral
    rows.append([*far.tolist(), 0.0, 1.0, 0.0])  # the strongest return, out of reach
    pts = torch.tensor(rows, dtype=torch.float32)[None, None]
    mask = torch.ones(pts.shape[:-1], dtype=torch.bool)
    mask[..., 3] = False  # padding never counts
    feats, kept = near_points(pts, mask, root[None, None])
    assert feats.shape == (1, 1, NEAR_POINTS, 6) and kept.all()
    energy = feats[0, 0, :, 4]
    assert energy.max() == pytest.approx(0.0) and energy.min() == pytest.approx(-0.96, abs=1e-3)  # 0..96 but 3
    assert not torch.isclose(energy, torch.tensor(-0.03)).any()
    torch.testing.assert_close(feats[0, 0, 0, :4], torch.tensor([0.3, 0.2, 0.5, 0.4]), atol=2e-3, rtol=0)
    few, few_kept = near_points(pts[..., :5, :], mask[..., :5], root[None, None])  # fewer returns than kept
    assert few.shape == (1, 1, NEAR_POINTS, 6) and few_kept.sum() == 4 and (few[~few_kept] == 0).all()


def _seen(b: int, t: int, rng: torch.Generator | None = None) -> PointsSeen:
    near = torch.randn(b, t, NEAR_POINTS, 6, generator=rng)
    return PointsSeen(torch.randn(b, t, 4, generator=rng), near, torch.rand(b, t, NEAR_POINTS, generator=rng) < 0.5)


@pytest.mark.parametrize("points", [0, 5])
def test_a_new_track_serves_the_networks_pose_and_streaming_equals_batched(points):
    torch.manual_seed(0)
    track = PoseTrack(n_joints=8, n_classes=4, hidden=6, points=points)
    pose, p_class, seen = torch.randn(2, 5, 8, 3), torch.softmax(torch.randn(2, 5, 4), -1), _seen(2, 5)
    root = torch.tensor([1.0, 2.0, -0.2]).expand(2, 5, 3)
    with torch.no_grad():
        served, _ = track.serve(pose, p_class, seen, root)
        torch.testing.assert_close(served, pose)  # the residual starts at zero
        torch.nn.init.normal_(track.residual.weight, std=0.2)
        batched, end = track(pose, p_class, seen)
        h, steps = None, []
        for t in range(5):
            out, h = track.step(pose[:, t], p_class[:, t], seen.frame(t), h)
            steps.append(out)
    torch.testing.assert_close(torch.stack(steps, 1), batched)
    assert end is not None and h is not None
    torch.testing.assert_close(end, h)


def _handed_episodes(rng, n: int, frames: int = 30):
    """The network always serves the right-handed wave; half the subjects wave with the left hand
    (the wrist 0.6 m to the other side). The hand-side cue shows the hand's side in one frame of
    three (noisy, 10 % of those the wrong sign), zero elsewhere: only memory can carry it."""
    right = np.zeros((8, 3), np.float32)
    right[7] = [0.3, 0.1, 0.5]  # the right wrist, raised
    eps = []
    for _ in range(n):
        left = rng.random() < 0.5
        true = right.copy()
        if left:
            true[7], true[4] = [0.0, -0.2, -0.5], [-0.3, 0.1, 0.5]  # the right wrist down, the left raised
        seen = rng.random(frames) < 1 / 3
        sign = (-1.0 if left else 1.0) * np.where(rng.random(frames) < 0.1, -1.0, 1.0)
        cues = np.zeros((frames, 4), np.float32)
        cues[seen, 0] = 0.35 * sign[seen]
        cues[seen, 1] = 1.0
        pose = np.repeat(right[None], frames, 0) + rng.normal(0, 0.01, (frames, 8, 3)).astype(np.float32)
        p_class = np.tile(np.float32([0, 1, 0, 0]), (frames, 1))
        near, near_mask = np.zeros((frames, NEAR_POINTS, 6), np.float16), np.zeros((frames, NEAR_POINTS), bool)
        eps.append((pose, p_class, cues, near, near_mask, np.repeat(true[None], frames, 0)))
    return eps


def test_the_track_learns_the_waving_hand_from_the_frames_that_show_it():
    rng = np.random.default_rng(0)
    train, val = _handed_episodes(rng, 64), _handed_episodes(rng, 16)
    torch.manual_seed(0)
    track = PoseTrack(n_joints=8, n_classes=4, hidden=8)
    raw_m = pose_error_m(track, val)  # a new track: the network's (right-handed) pose
    history = fit_pose_track(track, train, val, TrackTrainConfig(epochs=40, batch_episodes=16, lr=1e-2, hidden=8))
    learned_m = pose_error_m(track, val)
    # what a track without memory could do at best: the mean of the two hands' poses (~0.18 m)
    # on the frames no cue shows; with memory, the hand seen once is kept
    assert learned_m < 0.5 * raw_m, (learned_m, raw_m)
    assert learned_m * 100 == pytest.approx(min(h["val_MPJPE_cm"] for h in history), abs=0.01)  # the best epoch


def _turned_episodes(rng, n: int, frames: int = 10):
    """Each person faces the radar turned by their own angle (about z, up to 0.4 rad): the true pose
    is the network's turned by it. The four cues do not show it; the near returns do: 24 returns
    along the shoulder line, which turns with the body."""
    base = np.random.default_rng(0).normal(0, 0.25, (8, 3)).astype(np.float32)  # the same body in every episode
    eps = []
    for _ in range(n):
        turn = rng.uniform(-0.4, 0.4)
        c, s = np.cos(turn), np.sin(turn)
        true = base @ np.float32([[c, s, 0], [-s, c, 0], [0, 0, 1]])
        along = rng.uniform(-0.2, 0.2, (frames, 24))
        near = np.zeros((frames, NEAR_POINTS, 6), np.float32)
        near[:, :24, 0], near[:, :24, 1], near[:, :24, 2] = c * along, s * along, 0.5
        near[:, :24, :3] += rng.normal(0, 0.01, (frames, 24, 3))
        near_mask = np.zeros((frames, NEAR_POINTS), bool)
        near_mask[:, :24] = True
        cues = np.tile(np.float32([0.0, 0.0, 0.5, np.log1p(24)]), (frames, 1))
        p_class = np.tile(np.float32([1, 0, 0, 0]), (frames, 1))
        pose = np.repeat(base[None], frames, 0)
        eps.append((pose, p_class, cues, near.astype(np.float16), near_mask, np.repeat(true[None], frames, 0)))
    return eps


def test_a_track_that_reads_the_near_points_learns_what_the_cues_do_not_show():
    rng = np.random.default_rng(1)
    train, val = _turned_episodes(rng, 96), _turned_episodes(rng, 24)
    errors = {}
    for points in (0, 8):
        torch.manual_seed(0)
        track = PoseTrack(n_joints=8, n_classes=4, hidden=8, points=points)
        tc = TrackTrainConfig(epochs=30, batch_episodes=16, lr=1e-2, hidden=8, points=points)
        fit_pose_track(track, train, val, tc)
        errors[points] = pose_error_m(track, val)
    raw = pose_error_m(PoseTrack(n_joints=8, n_classes=4, hidden=8), val)  # the network's pose
    assert errors[0] > 0.8 * raw  # the cues alone cannot tell the turn
    assert errors[8] < 0.5 * errors[0], (errors, raw)


def test_a_pose_track_needs_a_root_track_and_a_pose():
    with pytest.raises(InvalidConfig, match="pose_track"):
        DRPConfig(pose_track=True)  # no root track
    with pytest.raises(InvalidConfig, match="pose_track"):
        DRPConfig(pose_track=True, root_track=True, with_pose=False)


@pytest.mark.parametrize("points", [0, 4])  # 4: the track reads the near returns too (`--points`)
def test_a_trained_pose_track_is_served_by_evaluate_cached_and_dropped_where_stale(
    tiny_dataset, tmp_path, monkeypatch, points
):
    ds = Dataset(tiny_dataset)
    torch.manual_seed(0)
    ck = tmp_path / "ck"
    save_checkpoint(ck, DRPModel(tiny_config()), {"classes": ds.classes, "method": "drp-mssm"})
    with pytest.raises(MmhriError, match="root track"):
        train_track(ck, tiny_dataset, "train", "test", tmp_path / "nope", TrackTrainConfig(epochs=1), pose=True)
    tracked = train_track(ck, tiny_dataset, "train", "test", tmp_path / "tracked", TrackTrainConfig(epochs=2, hidden=4))
    tc = TrackTrainConfig(epochs=3, hidden=6, lr=1e-2, points=points)
    out = train_track(tracked, tiny_dataset, "train", "test", tmp_path / "posed", tc, pose=True)
    model, meta = load_checkpoint(out)
    assert model.pose_track is not None and model.cfg.pose_track and model.cfg.pose_track_hidden == 6
    assert model.cfg.pose_track_points == points and (model.pose_track.embedding is not None) == bool(points)
    assert [h["epoch"] for h in meta["pose_track"]["history"]] == [1, 2, 3] and "track" in meta
    base, _ = load_checkpoint(tracked)  # the network and its root track unchanged
    for k, v in base.state_dict().items():
        torch.testing.assert_close(model.state_dict()[k], v)

    p = predict_split(model, ds, "test")
    cuts = np.flatnonzero(np.diff(p["episode"])) + 1
    names = ("pose_net", "p_class", "pose_cues", "pose_near", "pose_near_mask", "root_pred", "pose_pred")
    for pose, p_class, cues, near, near_mask, root, served in zip(*(np.split(p[k], cuts) for k in names), strict=True):
        with torch.no_grad():
            pose, p_class, cues, near, near_mask, root = (
                torch.from_numpy(a)[None] for a in (pose, p_class, cues, near, near_mask, root)
            )
            seen = PointsSeen(cues, near.float(), near_mask)
            expected, _ = model.pose_track.serve(pose, p_class, seen, root)
        np.testing.assert_allclose(served, expected[0].numpy(), atol=1e-5)  # the track's pose, not the network's
    best_cm = min(h["val_MPJPE_cm"] for h in meta["pose_track"]["history"])
    served_cm = 100 * np.linalg.norm(p["pose_pred"] - p["pose_true"], axis=-1).mean()
    assert best_cm == pytest.approx(served_cm, abs=0.01)  # what training chose by is what evaluation scores

    def no_network(*args, **kwargs):
        raise AssertionError("the network's outputs should come from the cache")

    monkeypatch.setattr("mmhri.perception.train_track.predict_split", no_network)
    again = TrackTrainConfig(epochs=1, seed=1)
    train_track(tracked, tiny_dataset, "train", "test", tmp_path / "posed", again, pose=True)
    # and from the pose-tracked checkpoint itself (another seed of a shipped pose track): the same network
    train_track(out, tiny_dataset, "train", "test", tmp_path / "posed", again, pose=True)
    monkeypatch.undo()
    # a new root track or a retrained network makes the pose track stale: both drop it
    retracked, _ = load_checkpoint(train_track(out, tiny_dataset, "train", "test", tmp_path / "re", tc))
    assert retracked.pose_track is None and retracked.track is not None
    for only in (None, "pose"):
        warm, _ = load_checkpoint(out, warm_start=True, overrides=init_overrides(ds, None, only))
        assert warm.pose_track is None and not warm.cfg.pose_track
