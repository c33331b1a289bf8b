"""Training: multi-task losses on clips of consecutive frames, AdamW, seeded, resumable.

Losses per frame: BCE for active (any class but static), cross-entropy for the action on active
frames, smooth-L1 for the root and the root-normalised pose (in decimetres, so a 5 cm error
weighs like a small classification error). Without pose labels the position losses are dropped.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F

from mmhri.data.format import Dataset
from mmhri.errors import MmhriError
from mmhri.perception.checkpoint import TRAIN_STATE, load_checkpoint, save_checkpoint
from mmhri.perception.data import SplitTensors
from mmhri.perception.drp import DRPConfig, DRPModel

METHODS = {
    "drp-mssm": {},
    "drp-fusion": {"use_mssm": False},
    "rpc-mssm": {"use_rdt": False},
    "rpc-pose": {"use_rdt": False, "use_mssm": False},  # per-frame pose from the point cloud (PT + AGCN's first stage)
}


@dataclass(frozen=True)
class TrainConfig:
    epochs: int = 10
    batch_frames: int = 64
    clip_len: int = 2  # 32 clips of 2 frames per batch: diverse batches train much faster than 8 x 8 (docs/results.md)
    lr: float = 1e-4
    weight_decay: float = 1e-2
    seed: int = 0
    position_weight: float = 1.0
    max_steps_per_epoch: int | None = None


def model_config_for(ds: Dataset, method: str, split: str) -> DRPConfig:
    if method not in METHODS:
        raise MmhriError(f"unknown method {method!r} (known: {', '.join(METHODS)})")
    classes = ds.classes
    static = classes.index("static") if "static" in classes else None
    range_bins = len(ds.manifest["range_m"]) if ds.manifest.get("range_m") else 0
    doppler = len(ds.manifest["velocity_mps"]) if ds.manifest.get("velocity_mps") else 0
    kw = dict(METHODS[method])
    if not range_bins:
        kw["use_rdt"] = False
    first = ds.load(ds.episodes(split)[0], ("joints_m", "points"))
    return DRPConfig(range_bins=max(range_bins, 1), doppler_bins=max(doppler // 2, 1), n_classes=len(classes), static_class=static,
                     with_pose="joints_m" in first, max_points=min(256, 4 * first["points"].shape[1]), **kw)


def losses(out: dict, targets: dict, cfg: DRPConfig, position_weight: float) -> dict[str, torch.Tensor]:
    action = targets["action"]
    parts = {}
    if cfg.static_class is not None:
        active = action != cfg.static_class
        parts["active"] = F.binary_cross_entropy_with_logits(out["active_logit"], active.float())
        if active.any():
            idx = action[active]
            idx = idx - (idx > cfg.static_class).long()  # class -> index among non-static classes
            parts["action"] = F.cross_entropy(out["action_logits"][active], idx)
    else:
        parts["action"] = F.cross_entropy(out["action_logits"].flatten(0, 1), action.flatten())
    if "root_m" in targets and cfg.with_pose:
        parts["root"] = position_weight * F.smooth_l1_loss(out["root_m"] * 10, targets["root_m"] * 10, beta=0.5)
        parts["pose"] = position_weight * F.smooth_l1_loss(out["pose_m"] * 10, targets["pose_m"] * 10, beta=0.5)
    return parts


def train(data_dir: str | Path, split: str, out_dir: str | Path, method: str = "drp-mssm", tc: TrainConfig = TrainConfig(), resume: bool = False,
          on_step: Callable[[int, int, dict], None] | None = None, val_split: str | None = None, init: str | Path | None = None) -> Path:
    """Train `method` on `split` of a dataset into the checkpoint directory `out_dir`.

    `init`: start from the weights of that checkpoint (fine-tuning; its model config is kept).
    """
    ds = Dataset(data_dir)
    out_dir = Path(out_dir)
    torch.manual_seed(tc.seed)
    rng = np.random.default_rng(tc.seed)
    if resume:
        model, meta = load_checkpoint(out_dir)
        model.train()
        cfg = model.cfg
        state = torch.load(out_dir / TRAIN_STATE, weights_only=False)
        start_epoch = meta["train"]["epochs_done"]
        history = meta["train"]["history"]
        rng.bit_generator.state = state["rng"]
        torch.set_rng_state(state["torch_rng"])
    elif init is not None:
        model, init_meta = load_checkpoint(init)
        model.train()
        cfg = model.cfg
        method = init_meta.get("method", method)
        start_epoch, history, state = 0, [], None
    else:
        cfg = model_config_for(ds, method, split)
        model = DRPModel(cfg)
        start_epoch, history, state = 0, [], None
    data = SplitTensors(ds, split, cfg.max_points, need_rd=cfg.use_rdt, doppler_pool=cfg.doppler_pool)
    if not resume and init is None and data.root is not None:
        with torch.no_grad():  # start the root head at the mean position of the training people
            model.root_head.bias.copy_(data.root.mean(0))
    opt = torch.optim.AdamW(model.parameters(), lr=tc.lr, weight_decay=tc.weight_decay)
    if state is not None:
        opt.load_state_dict(state["optimizer"])
    clips_per_batch = max(1, tc.batch_frames // tc.clip_len)
    starts_all = data.clip_starts(tc.clip_len)
    for epoch in range(start_epoch, tc.epochs):
        model.train()
        phase = int(rng.integers(tc.clip_len))
        starts = starts_all[(starts_all + phase) % tc.clip_len == 0]
        starts = rng.permutation(starts)
        n_steps = len(starts) // clips_per_batch
        if tc.max_steps_per_epoch:
            n_steps = min(n_steps, tc.max_steps_per_epoch)
        run: dict[str, float] = {}
        t0 = time.perf_counter()
        for step in range(n_steps):
            s = torch.as_tensor(starts[step * clips_per_batch : (step + 1) * clips_per_batch])
            inputs, targets = data.batch(s[:, None] + torch.arange(tc.clip_len))
            out = model(inputs)
            parts = losses(out, targets, cfg, tc.position_weight)
            loss = sum(parts.values())
            opt.zero_grad(set_to_none=True)
            loss.backward()
            torch.nn.utils.clip_grad_norm_(model.parameters(), 5.0)
            opt.step()
            for k, v in parts.items():
                run[k] = 0.9 * run.get(k, float(v.detach())) + 0.1 * float(v.detach())
            if on_step:
                on_step(epoch, step, {**run, "n_steps": n_steps})
        record = {"epoch": epoch + 1, "steps": n_steps, "seconds": round(time.perf_counter() - t0, 1), "frames_per_s": round(n_steps * clips_per_batch * tc.clip_len / max(time.perf_counter() - t0, 1e-9), 1), **{k: round(v, 4) for k, v in run.items()}}
        if val_split:
            from mmhri.perception.evaluate import evaluate_model

            record["val"] = evaluate_model(model, ds, val_split)
            model.train()
        history.append(record)
        meta = {"classes": ds.classes, "joints": ds.manifest.get("joints", []), "method": method if not resume else meta["method"], "dataset": str(ds.root), "split": split,
                "train": {**asdict(tc), "epochs_done": epoch + 1, "history": history, **({"init": str(init)} if init is not None else {})}}
        save_checkpoint(out_dir, model, meta)
        torch.save({"optimizer": opt.state_dict(), "rng": rng.bit_generator.state, "torch_rng": torch.get_rng_state()}, out_dir / TRAIN_STATE)
    return out_dir

