"""Where the person is in the point cloud, and where the model's attention lands.

Per split, over the model's input point stacks (the 4-frame stack, capped to `max_points`):
how many points lie within 0.5 m of the true root (and how many of those move), the share of
frames with none, the nearest point's distance to the root (what a perfect point picker could
reach), and the distance of the point attention p_att — and, for a model with the root's own
attention, its anchor p_root — to the true root, with the signed range error (negative: short of
the person, towards the radar); for a model with the RT range readout (`root_range`), its slant-range
error (|dr|); then the served root's error (held, as `mmhri evaluate`'s TE)
over the frames with at least 3 points near the person and over the rest; last, a bound no model
can reach, an oracle: over the frames with at least 3 points near the person, the mean of those
points (chosen with the true root) plus the split's mean offset from it to the root — what
perfect point selection would give (optimistic: the selection itself leans on the truth).

`--gaps`: then, per split, the served root's error by the time since the person was last in the
cloud (>= 3 points within 0.5 m): while in it, 0-0.5, 0.5-1, 1-2, 2-5 and > 5 s after, and before
the first time in the episode — each with its share of the frames, how far the person moved since
(cm), and what holding the served root of the last frame with the person in the cloud would have
given (an oracle of when to hold; the person's own motion meanwhile bounds it).

    python benchmarks/person_in_cloud.py --data DATASET [--checkpoint CK] [--episodes 10] \
        [--splits clear_test,occlusion_test,cross_env_test,unseen_subject_test,unseen_clutter_test,random_val]
"""

from __future__ import annotations

import argparse

import numpy as np
import torch

from mmhri.data.format import Dataset
from mmhri.perception.checkpoint import load_checkpoint, shipped_checkpoint
from mmhri.perception.data import SplitTensors
from mmhri.perception.evaluate import predict_split

SPLITS = "clear_test,occlusion_test,cross_env_test,unseen_subject_test,unseen_clutter_test,random_val"
NEAR_M = 0.5
SEEN = 3  # points within NEAR_M: the person is in the cloud
MOVING_MPS = 0.05
FRAME_S = 0.1
GAP_BINS_S = ((0, 0.5), (0.5, 1), (1, 2), (2, 5), (5, np.inf))


def horizontal_range(xyz: np.ndarray) -> np.ndarray:
    return np.hypot(xyz[..., 0], xyz[..., 1])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", required=True)
    ap.add_argument("--checkpoint", default=None)
    ap.add_argument("--splits", default=SPLITS)
    ap.add_argument("--episodes", type=int, default=10, help="the first N episodes of each split")
    ap.add_argument("--gaps", action="store_true", help="the served root by the time since the person was seen")
    args = ap.parse_args()
    torch.set_num_threads(2)
    model, _ = load_checkpoint(args.checkpoint or shipped_checkpoint())
    if not model.locating:
        raise SystemExit("person_in_cloud: the model has no point attention (locate=False)")
    ds = Dataset(args.data)
    print(f"model: {args.checkpoint or 'shipped'}; the first {args.episodes} episodes of each split")
    head = f"{'split':20s} {'frames':>6s} {'near':>5s} {'moving':>6s} {'none %':>6s} {'nearest':>7s}"
    head += f" {'p_att':>6s} {'dR':>6s}" + (f" {'p_root':>6s} {'dR':>6s}" if model.root_where is not None else "")
    if model.range_read is not None:
        head += f" {'RT |dr|':>7s}"
    head += f" {'TE seen':>7s} {'TE not':>6s} {'oracle':>6s}"
    print(head + "   (points within 0.5 m of the root; distances cm, mean; dR: signed range error cm)")
    for split in args.splits.split(","):
        episodes = ds.episodes(split)[: args.episodes]
        data = SplitTensors.for_model(ds, split, model.cfg, episodes)
        served = predict_split(model, ds, split, episodes)
        rows, centroids, gaps = [], [], []
        for _, sl in data.episode_slices():
            inputs, _ = data.batch(torch.arange(sl.start, sl.stop)[None])
            with torch.no_grad():
                codes = model.encode_points(inputs["points"], inputs["points_mask"])
            xyz, vel = inputs["points"][0, ..., :3].numpy(), inputs["points"][0, ..., 3].numpy()
            valid = inputs["points_mask"][0].numpy()
            assert data.root is not None, f"{split}: no root labels"
            true = data.root[sl].numpy()
            dist = np.linalg.norm(xyz - true[:, None], axis=-1)
            dist[~valid] = np.inf
            near = dist < NEAR_M
            centroids.append((near[..., None] * xyz).sum(1) / np.maximum(near.sum(1, keepdims=True), 1))
            gaps.append(since_seen(near.sum(1) >= SEEN, true, served["root_pred"][sl]))
            anchors = [codes.where] + ([codes.root_anchor] if codes.root_anchor is not None else [])
            cols = [near.sum(1), (near & (np.abs(vel) > MOVING_MPS)).sum(1), dist.min(1)]
            for a in anchors:
                assert a is not None  # a locating model encodes where
                p = a[0, :, :3].numpy()
                cols += [np.linalg.norm(p - true, axis=-1), horizontal_range(p) - horizontal_range(true)]
            if model.range_read is not None:  # the RT range readout against the person's slant range
                with torch.no_grad():
                    rt_range = model(inputs)["root_range_m"][0].numpy()
                cols.append(np.abs(rt_range - np.linalg.norm(true, axis=-1)))
            rows.append(np.stack(cols, 1))
        r = np.concatenate(rows)
        te = np.linalg.norm(served["root_pred"] - served["root_true"], axis=-1)
        seen_person = r[:, 0] >= SEEN
        centroid, truth = np.concatenate(centroids)[seen_person], served["root_true"][seen_person]
        oracle = np.linalg.norm(centroid + (truth - centroid).mean(0) - truth, axis=-1)
        seen = np.isfinite(r[:, 2])
        line = f"{split:20s} {len(r):6d} {r[:, 0].mean():5.1f} {r[:, 1].mean():6.1f} {100 * (r[:, 0] == 0).mean():6.1f}"
        line += f" {100 * r[seen, 2].mean():7.1f}"
        for c in range(3, 3 + 2 * len(anchors), 2):
            line += f" {100 * r[:, c].mean():6.1f} {100 * r[:, c + 1].mean():+6.1f}"
        if model.range_read is not None:
            line += f" {100 * r[:, -1].mean():7.1f}"
        line += f" {100 * te[seen_person].mean():7.1f} {100 * te[~seen_person].mean():6.1f} {100 * oracle.mean():6.1f}"
        print(line, flush=True)
        if args.gaps:
            print_gaps(np.concatenate(gaps), te)


def since_seen(seen: np.ndarray, true: np.ndarray, served: np.ndarray) -> np.ndarray:
    """One episode's frames: seen [F], true and served roots [F, 3] -> [F, 3]: seconds since the
    person was last in the cloud (0 while in it, -1 before the first time), how far they moved
    since (m), the error of the served root held from then (m)."""
    out = np.zeros((len(seen), 3))
    last = None
    for i, s in enumerate(seen):
        if s:
            last = i
        if last is None:
            out[i] = (-1.0, 0.0, np.linalg.norm(served[i] - true[i]))
        else:
            moved_m, held_m = np.linalg.norm(true[i] - true[last]), np.linalg.norm(served[last] - true[i])
            out[i] = ((i - last) * FRAME_S, moved_m, held_m)
    return out


def print_gaps(g: np.ndarray, te: np.ndarray) -> None:
    n = len(te)
    bins = [("in the cloud", g[:, 0] == 0), ("never yet", g[:, 0] < 0)]
    bins += [
        (f"{lo}-{hi} s after" if np.isfinite(hi) else f"> {lo} s after", (g[:, 0] > lo) & (g[:, 0] <= hi))
        for lo, hi in GAP_BINS_S
    ]
    for name, m in bins:
        if m.any():
            print(
                f"    {name:14s} {100 * m.mean():5.1f} % of frames  TE held {100 * te[m].mean():6.1f}"
                f" ({100 * te[m].sum() / n:4.1f} cm of the mean)  moved {100 * g[m, 1].mean():5.1f}"
                f"  held from then {100 * g[m, 2].mean():6.1f}"
            )


if __name__ == "__main__":
    main()
