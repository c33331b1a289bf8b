"""Training throughput of DRP + MSSM by clip length (truncated BPTT with burn-in).

    python benchmarks/train_clips.py --data DATASET [--split random_val] [--threads 2]

One optimiser step on 64 scored frames, for each (clip, scored) pair; the baseline in the same
run is clip 2 / scored 2 (no burn-in). Prints scored frames/s and the ratio to the baseline.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch

from mmhri.data.format import Dataset
from mmhri.perception.data import SplitTensors
from mmhri.perception.drp import DRPModel
from mmhri.perception.train import losses, model_config_for

PAIRS = ((2, 2), (4, 2), (6, 2), (8, 4), (8, 2))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", required=True)
    ap.add_argument("--split", default="random_val")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    ds = Dataset(args.data)
    data = SplitTensors(ds, args.split)
    cfg = model_config_for(ds, "drp-mssm", args.split)
    model = DRPModel(cfg).train()
    opt = torch.optim.AdamW(model.parameters(), 1e-3)
    rate = {}
    for clip, scored in PAIRS:
        ends = torch.as_tensor(np.random.default_rng(0).choice(np.arange(10, data.n_frames), 64 // scored))
        frames = torch.maximum(ends[:, None] - clip + 1 + torch.arange(clip), data.first[ends][:, None])
        times = []
        for _ in range(args.repeats):
            t0 = time.perf_counter()
            inputs, targets = data.batch(frames, scored=scored)
            loss = torch.stack(list(losses(model(inputs, head_frames=scored), targets, cfg, 1.0).values())).sum()
            opt.zero_grad()
            loss.backward()
            opt.step()
            times.append(time.perf_counter() - t0)
        rate[(clip, scored)] = 64 / float(np.median(times[1:] if len(times) > 1 else times))
    base = rate[PAIRS[0]]
    print(f"| clip / scored | clips a batch | scored frames/s | vs clip 2 |  ({args.threads} threads)")
    print("|---|---|---|---|")
    for (clip, scored), r in rate.items():
        print(f"| {clip} / {scored} | {64 // scored} | {r:.1f} | {r / base:.2f}× |")


if __name__ == "__main__":
    main()
