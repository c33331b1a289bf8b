"""Training throughput of DRP + MSSM (the shipped recipe's batch, clip and scored frames) on the CPU:
one process with all cores, one process with one thread, and DDP with one process per core (gloo),
in one run, for the paper's window RDT stream (the default); then, in the same run against that
baseline, bfloat16 autocast on the CPU (`--cpu-bf16`), and the frame-wise streams (each frame
encoded once: "frames", "profiles") in float32 and bfloat16, one process with all cores. The
figure is scored frames/s of `mmhri.perception.train.train` itself (the epoch's record: batch
building, forward, backward, AdamW), over `--steps` steps after one warm-up epoch.

    python benchmarks/train.py --data DATASET [--split random_val] [--steps 20]
"""

from __future__ import annotations

import argparse
import json
import os
import socket
import tempfile
from pathlib import Path

import torch
from torch.multiprocessing.spawn import start_processes

from mmhri.perception.train import TrainConfig, train


def _config(steps: int, cpu_bf16: bool = False) -> TrainConfig:
    return TrainConfig(epochs=2, max_steps_per_epoch=steps, seed=0, cpu_bf16=cpu_bf16)


def _frames_per_s(out: Path) -> float:
    return json.loads((out / "config.json").read_text())["train"]["history"][-1]["frames_per_s"]


def _process(rank: int, world: int, port: int, data: str, split: str, out: str, steps: int) -> None:
    os.environ.update(RANK=str(rank), WORLD_SIZE=str(world), LOCAL_RANK=str(rank))
    os.environ.update(MASTER_ADDR="127.0.0.1", MASTER_PORT=str(port))
    torch.set_num_threads(1)
    train(data, split, out, tc=_config(steps), device="cpu")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", required=True)
    ap.add_argument("--split", default="random_val")
    ap.add_argument("--steps", type=int, default=20)
    args = ap.parse_args()
    cores = len(os.sched_getaffinity(0))
    print(f"load average {' '.join(f'{x:.2f}' for x in os.getloadavg())} on {cores} cores")
    rates = {}
    with tempfile.TemporaryDirectory() as tmp:
        for name, threads in ((f"1 process, {cores} threads", cores), ("1 process, 1 thread", 1)):
            torch.set_num_threads(threads)
            out = Path(tmp) / f"t{threads}"
            train(args.data, args.split, out, tc=_config(args.steps), device="cpu")
            rates[name] = _frames_per_s(out)
        with socket.socket() as s:
            s.bind(("127.0.0.1", 0))
            port = s.getsockname()[1]
        out = Path(tmp) / "ddp"
        start_processes(
            _process,
            args=(cores, port, args.data, args.split, str(out), args.steps),
            nprocs=cores,
            start_method="spawn",
        )
        rates[f"DDP, {cores} processes x 1 thread"] = _frames_per_s(out)
        torch.set_num_threads(cores)
        for stream in ("window", "frames", "profiles"):
            for bf16 in (False, True) if stream != "window" else (True,):
                out = Path(tmp) / f"{stream}_{bf16}"
                tc = _config(args.steps, cpu_bf16=bf16)
                train(args.data, args.split, out, tc=tc, device="cpu", model_overrides={"rdt_stream": stream})
                kind = "bfloat16" if bf16 else "float32"
                rates[f"{stream} stream, {kind}, 1 process, {cores} threads"] = _frames_per_s(out)
    base = rates[f"1 process, {cores} threads"]
    for name, r in rates.items():
        print(f"  {name:48s} {r:7.1f} scored frames/s   {r / base:5.2f}x")
    print(f"load average {' '.join(f'{x:.2f}' for x in os.getloadavg())}")


if __name__ == "__main__":
    main()
