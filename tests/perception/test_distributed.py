"""Training on several processes (DDP, gloo on the CPU) takes the steps one process takes on the
whole batch, and `mmhri train` runs under torchrun."""

import json
import os
import socket
import subprocess
import sys

import pytest
import torch
from torch.multiprocessing.spawn import start_processes

from mmhri.perception.train import TrainConfig

TC = TrainConfig(epochs=1, batch_frames=16, clip_len=4, scored_frames=2, lr=1e-3, max_steps_per_epoch=3, seed=0)


def _tiny(**kw):
    from .conftest import tiny_config

    return tiny_config(head_dropout=0.0, **kw)


def _run(rank, world, port, data, out, use_rdt):
    """One process of a DDP run (or the only one), the tiny model without dropout."""
    from mmhri.perception import train as train_mod

    os.environ.update(RANK=str(rank), WORLD_SIZE=str(world), LOCAL_RANK=str(rank))
    os.environ.update(MASTER_ADDR="127.0.0.1", MASTER_PORT=str(port))
    torch.set_num_threads(1)
    train_mod.model_config_for = lambda ds, method, split: _tiny(use_rdt=use_rdt)
    train_mod.train(data, "train", out, tc=TC, device="cpu")


def _free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _distance(a, b, keys):
    return float(torch.sqrt(sum(((a[k] - b[k]) ** 2).sum() for k in keys)))


@pytest.mark.parametrize("use_rdt", [False, True], ids=["points", "points+rdt"])
def test_two_gloo_processes_take_the_steps_of_one(tiny_dataset, tmp_path, use_rdt):
    from safetensors.torch import load_file

    from mmhri.perception.drp import DRPModel

    _run(0, 1, 0, tiny_dataset, tmp_path / "one", use_rdt)
    start_processes(
        _run,
        args=(2, _free_port(), tiny_dataset, tmp_path / "two", use_rdt),
        nprocs=2,
        start_method="spawn",
    )
    hist = json.loads((tmp_path / "two" / "config.json").read_text())["train"]["history"]
    assert hist[0]["processes"] == 2 and hist[0]["steps"] == 3
    torch.manual_seed(0)  # the initial weights both runs started from (train seeds torch with tc.seed)
    init = DRPModel(_tiny(use_rdt=use_rdt)).state_dict()
    a, b = (load_file(str(tmp_path / run / "model.safetensors")) for run in ("one", "two"))
    keys = [k for k in a if a[k].is_floating_point() and k != "root_head.bias" and "running" not in k]
    moved, apart = _distance(a, init, keys), _distance(a, b, keys)
    print(f"use_rdt={use_rdt}: moved {moved:.4f}, apart {apart:.4f} ({apart / moved:.3f})")
    assert moved > 0.01
    assert apart < 0.02 * moved  # the stated tolerance: 2 % of the distance the steps moved the weights


def test_cli_train_under_torchrun(tiny_dataset, tmp_path):
    out = tmp_path / "ck"
    launch = [sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc-per-node", "2", "-m"]
    args = ["mmhri.cli", "train", "--data", str(tiny_dataset), "--split", "train", "-o", str(out), "--epochs", "1"]
    args += ["--max-steps", "2", "--batch", "16", "--method", "rpc-mssm", "--device", "cpu"]
    res = subprocess.run(
        [*launch, *args], capture_output=True, text=True, timeout=600, env={**os.environ, "OMP_NUM_THREADS": "1"}
    )
    assert res.returncode == 0, res.stderr[-3000:]
    hist = json.loads((out / "config.json").read_text())["train"]["history"]
    assert hist[0]["processes"] == 2 and hist[0]["device"] == "cpu" and hist[0]["steps"] == 2
