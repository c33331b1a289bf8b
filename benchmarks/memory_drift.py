"""Does the memory (MSSM) stay in the range it was trained on over long streams?

    python benchmarks/memory_drift.py --checkpoint DIR --data DATASET [--split test] [--every 3]

Scores a DRP-family checkpoint on every `--every`-th episode of a split three ways: the state
carried through each whole episode (as `mmhri evaluate` scores and a robot runs it), and
restarted every 20 and every 4 frames; with the largest state magnitude each reaches. Then one
episode replayed 15 times over, carrying the state: a memory that settles prints a constant.
One thread.
"""

from __future__ import annotations

import argparse

import numpy as np
import torch

from mmhri.data.format import Dataset
from mmhri.perception.checkpoint import load_checkpoint
from mmhri.perception.data import SplitTensors
from mmhri.perception.drp import predicted_class

CHUNK = 100  # frames per forward pass when the state is carried


def scored(model, data: SplitTensors, restart: int | None) -> tuple[float, float]:
    """(accuracy, max |h|) over the episodes, the state restarted every `restart` frames (None: never)."""
    true, pred, h_max = [], [], 0.0
    for _, sl in data.episode_slices():
        h, step = None, restart or CHUNK
        for lo in range(sl.start, sl.stop, step):
            inputs, _ = data.batch(torch.arange(lo, min(lo + step, sl.stop))[None])
            out = model(inputs, h0=None if restart else h)
            h = out["h"]
            h_max = max(h_max, float(h.abs().max()))
            pred.append(predicted_class(out, model.cfg)[0].numpy())
        true.append(data.action[sl].numpy())
    return float((np.concatenate(true) == np.concatenate(pred)).mean()), h_max


def replayed(model, data: SplitTensors, times: int = 15) -> list[float]:
    """max |h| after each replay of the first episode, the state carried across replays."""
    (_, sl), *_ = data.episode_slices()
    chunks = [data.batch(torch.arange(lo, min(lo + CHUNK, sl.stop))[None])[0] for lo in range(sl.start, sl.stop, CHUNK)]
    h, out = None, []
    for _ in range(times):
        for inputs in chunks:
            h = model(inputs, h0=h)["h"]
        assert h is not None
        out.append(round(float(h.abs().max()), 1))
    return out


@torch.no_grad()
def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--checkpoint", required=True)
    ap.add_argument("--data", required=True)
    ap.add_argument("--split", default="test")
    ap.add_argument("--every", type=int, default=3)
    args = ap.parse_args()
    torch.set_num_threads(1)
    model, _ = load_checkpoint(args.checkpoint)
    if model.mssm is None:
        raise SystemExit(f"{args.checkpoint}: a model without memory")
    ds = Dataset(args.data)
    data = SplitTensors.for_model(ds, args.split, model.cfg, ds.episodes(args.split)[:: args.every])
    for restart, label in (
        (None, "carried through each episode"),
        (20, "restarted every 20 frames"),
        (4, "restarted every 4 frames"),
    ):
        acc, h_max = scored(model, data, restart)
        print(f"state {label:30s}: ACC {100 * acc:5.1f} %, max |h| {h_max:8.1f}")
    print(f"max |h| after each of 15 replays of one episode: {replayed(model, data)}")


if __name__ == "__main__":
    main()
