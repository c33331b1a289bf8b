"""Table I's PT + AGCN as one checkpoint: `mmhri train --method pt-agcn` and `mmhri evaluate`.

Two stages, as in the paper's baseline: a Point Transformer that regresses the skeleton frame by
frame from the point cloud (the DRP model `rpc-pose`), then the AGCN that classifies the action
from the 20-frame window of those predicted skeletons. The checkpoint directory holds both:

    DIR/config.json, DIR/model.safetensors   the AGCN (kind "pt-agcn", classes, window, frame rate)
    DIR/pose/                                the pose stage, a DRP checkpoint of its own

Training is resumable in its first stage (per epoch, as every DRP model); the second is short.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from mmhri.data.format import Dataset
from mmhri.dsp.rdt import RDT_FRAMES
from mmhri.errors import MmhriError
from mmhri.perception.baselines import AGCN
from mmhri.perception.checkpoint import load_checkpoint, load_module_checkpoint, save_module_checkpoint
from mmhri.perception.data import SplitTensors
from mmhri.perception.drp import DRPModel
from mmhri.perception.evaluate import predict_split

KIND = "pt-agcn"
POSE_DIR = "pose"


def predicted_joints(pose_model: DRPModel, ds: Dataset, split: str, episode_ids: list[str] | None = None):
    """The pose stage over whole episodes: absolute joints [frames, J, 3] and its predictions."""
    p = predict_split(pose_model, ds, split, episode_ids)
    return torch.from_numpy(p["root_pred"][:, None] + p["pose_pred"]).float(), p


def require_pose(ds: Dataset, split: str) -> None:
    """One line when an episode of `split` has no pose labels (before any work is shown)."""
    for ep in ds.episodes(split):
        if "joints_m" not in ds.load(ep, keys=("joints_m",)):
            raise MmhriError(f"{ds.root}: PT + AGCN needs pose labels (joints_m) in every episode of {split}")


def train_pt_agcn(data_dir: str | Path, split: str, out_dir: str | Path, tc, log=lambda s: None) -> Path:
    """Both stages on `split`; each continues from its last finished epoch if stopped part-way."""
    from mmhri.perception.bench import train_window_classifier
    from mmhri.perception.train import train_resumable

    ds = Dataset(data_dir)
    require_pose(ds, split)
    data = SplitTensors(ds, split, need_rd=False)
    out = Path(out_dir)
    pose_dir = out / POSE_DIR
    train_resumable(ds.root, split, pose_dir, "rpc-pose", tc)
    pose_model, pose_meta = load_checkpoint(pose_dir)
    joints, _ = predicted_joints(pose_model, ds, split)
    torch.manual_seed(tc.seed)
    state = out / "agcn_train_state.pt"  # the second stage continues after its last finished epoch too
    net = train_window_classifier("agcn", AGCN(len(ds.classes)), data, tc, joints=joints, log=log, state_path=state)
    meta = {
        "kind": KIND,
        "method": KIND,
        "classes": ds.classes,
        "pose": POSE_DIR,
        "input": {**pose_meta.get("input", {}), "window_frames": RDT_FRAMES},
        "dataset": ds.root.name,
        "split": split,
        "train": dict(tc.__dict__),
    }
    path = save_module_checkpoint(out, net, meta)
    state.unlink(missing_ok=True)
    return path


def load_pt_agcn(path: str | Path) -> tuple[DRPModel, torch.nn.Module, dict]:
    net, meta = load_module_checkpoint(path, KIND, lambda m: AGCN(len(m["classes"])))
    pose_model, _ = load_checkpoint(Path(path) / meta["pose"])
    return pose_model, net, meta


def predict_pt_agcn(
    pose_model: DRPModel, net: torch.nn.Module, ds: Dataset, split: str, episode_ids: list[str] | None = None
) -> dict[str, np.ndarray]:
    """Per-frame class predictions and truths, with the pose stage's root and pose predictions."""
    from mmhri.perception.bench import predict_windows

    joints, p = predicted_joints(pose_model, ds, split, episode_ids)
    data = SplitTensors(ds, split, need_rd=False, episode_ids=episode_ids)
    return {**p, "pred": predict_windows("agcn", net, data, joints)}
