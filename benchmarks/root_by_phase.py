"""Where the served root's error is: before the person first moves in an episode, and after.

A person who stands still from an episode's first frame is hardly in the cloud behind a curtain
(static clutter removal takes what does not move); one who has moved was placed while moving.
Per split, the served root's error TE (cm) over all frames, over the frames before the episode's
first non-static action (by the true labels: the person has not moved yet) and over the rest,
with the share of frames each is, the served σ and how often the error is within 2σ; then the
network's own per-frame root (`TE net`) over the same frames.

    python benchmarks/root_by_phase.py --checkpoint CKPT --data DATASET \
        [--splits clear_test,occlusion_test,cross_env_test,unseen_subject_test,unseen_clutter_test]

The predictions are `mmhri evaluate`'s (`evaluate.predict_split`: whole episodes, the memory and
the served root's track carried through each).
"""

from __future__ import annotations

import argparse

import numpy as np
import torch

from mmhri.data.format import Dataset
from mmhri.perception.checkpoint import check_dsp_options, load_checkpoint, shipped_checkpoint
from mmhri.perception.evaluate import predict_split

SPLITS = "clear_test,occlusion_test,cross_env_test,unseen_subject_test,unseen_clutter_test"


def before_first_action(action: np.ndarray, episode: np.ndarray, static_class: int) -> np.ndarray:
    """bool [N]: the frames of each episode before its first non-static frame (all of an episode
    that never leaves the static class)."""
    out = np.zeros(action.shape, bool)
    for e in np.unique(episode):
        idx = np.flatnonzero(episode == e)
        moving = action[idx] != static_class
        first = int(np.argmax(moving)) if moving.any() else idx.size
        out[idx[:first]] = True
    return out


def phase_row(p: dict[str, np.ndarray], frames: np.ndarray) -> str:
    if not frames.any():
        return f"{'-':>6s} {'':>5s} {'':>5s} {'':>5s} {'':>6s}"
    err = np.linalg.norm(p["root_pred"] - p["root_true"], axis=-1)[frames]
    net = np.linalg.norm(p["root_net"] - p["root_true"], axis=-1)[frames]
    sigma = p["root_sigma"][frames]
    within = 100 * (err <= 2 * sigma).mean()
    share = frames.mean()
    return f"{share:6.2f} {100 * err.mean():5.1f} {100 * sigma.mean():5.1f} {within:4.0f}% {100 * net.mean():6.1f}"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--checkpoint", default=None, help="a DRP checkpoint with root σ (default: the shipped)")
    ap.add_argument("--data", required=True)
    ap.add_argument("--splits", default=SPLITS)
    ap.add_argument("--threads", type=int, default=2)
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    ds = Dataset(args.data)
    model, meta = load_checkpoint(args.checkpoint or shipped_checkpoint())
    check_dsp_options(meta, ds)
    if model.cfg.static_class is None or not model.locating:
        raise SystemExit("root_by_phase: needs a model with a static class and root σ (locate)")
    head = f"{'share':>6s} {'TE':>5s} {'σ':>5s} {'2σ':>5s} {'TE net':>6s}"
    print(f"{'split':20s} {'all frames':>6s} | before the first action: {head} | after: {head}")
    for split in args.splits.split(","):
        p = predict_split(model, ds, split)
        before = before_first_action(p["true"], p["episode"], model.cfg.static_class)
        te = 100 * np.linalg.norm(p["root_pred"] - p["root_true"], axis=-1).mean()
        print(f"{split:20s} {te:10.1f} | {'':24s}{phase_row(p, before)} | {'':6s}{phase_row(p, ~before)}")


if __name__ == "__main__":
    main()
