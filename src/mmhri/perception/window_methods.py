"""Table I's window classifiers as checkpoints: `mmhri train --method radhar|waveman` and
`mmhri evaluate` on any dataset and split.

A window classifier labels each frame from the window ending at it (`RDT_FRAMES` frames):
RadHAR's network from voxelised point clouds, the WaveMan-style network from the Range-Time view.
Its checkpoint is `model.safetensors` + `config.json` (kind "window-classifier": the method,
classes, the network's sizes, the window, the frame rate it was trained at).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from mmhri.data.format import Dataset
from mmhri.dsp.rdt import RDT_FRAMES
from mmhri.errors import MmhriError
from mmhri.perception.baselines import RadHARNet, WaveManNet
from mmhri.perception.checkpoint import load_module_checkpoint, save_module_checkpoint
from mmhri.perception.data import SplitTensors

KIND = "window-classifier"
WINDOW_METHODS = ("radhar", "waveman")


def _build(method: str, n_classes: int, doppler_channels: int) -> torch.nn.Module:
    if method == "radhar":
        return RadHARNet(n_classes)
    if method == "waveman":
        return WaveManNet(doppler_channels, n_classes)
    raise MmhriError(f"unknown window method {method!r} (known: {', '.join(WINDOW_METHODS)})")


def _tensors(ds: Dataset, split: str, method: str, episode_ids: list[str] | None = None) -> SplitTensors:
    return SplitTensors(ds, split, need_rd=method == "waveman", episode_ids=episode_ids)


def train_window_method(
    data_dir: str | Path, split: str, out_dir: str | Path, method: str, tc, log=lambda s: None
) -> Path:
    """Train `method` on `split` and write its checkpoint into `out_dir`; an interrupted run
    continues after its last finished epoch (`out_dir/train_state.pt`, removed when done)."""
    from mmhri.perception.bench import train_window_classifier

    ds = Dataset(data_dir)
    if method == "waveman" and not ds.manifest.get("range_m"):
        raise MmhriError(f"{data_dir}: the waveman method needs RD maps; this dataset has point clouds only")
    data = _tensors(ds, split, method)
    doppler = 0 if data.rd is None else data.rd.shape[-1] // 2
    torch.manual_seed(tc.seed)
    state = Path(out_dir) / "train_state.pt"
    state.parent.mkdir(parents=True, exist_ok=True)
    net = _build(method, len(ds.classes), doppler)
    net = train_window_classifier(method, net, data, tc, log=log, state_path=state)
    meta = {
        "kind": KIND,
        "method": method,
        "classes": ds.classes,
        "doppler_channels": doppler,
        "input": {"window_frames": RDT_FRAMES, "frame_rate_hz": ds.frame_rate_hz},
        "dataset": ds.root.name,
        "split": split,
        "train": dict(tc.__dict__),
    }
    out = save_module_checkpoint(out_dir, net, meta)
    state.unlink(missing_ok=True)
    return out


def load_window_method(path: str | Path) -> tuple[torch.nn.Module, dict]:
    return load_module_checkpoint(
        path, KIND, lambda m: _build(m["method"], len(m["classes"]), int(m["doppler_channels"]))
    )


def predict_window_method(
    net: torch.nn.Module,
    meta: dict,
    ds: Dataset,
    split: str,
    episode_ids: list[str] | None = None,
    data: SplitTensors | None = None,
) -> dict[str, np.ndarray]:
    """Per frame of the split's episodes: the true and the predicted class, the episode index and,
    where the split has it, the true root (what `evaluate.metrics_from_predictions`, its intervals
    and `metrics.by_ground_range` read; classes and frame rate
    checked by the caller, as for every checkpoint: `check_frame_rate`). `data`: the split's
    tensors when the caller has them already (with RD maps for the waveman method)."""
    from mmhri.perception.bench import predict_windows

    data = _tensors(ds, split, meta["method"], episode_ids) if data is None else data
    episode = np.concatenate([np.full(sl.stop - sl.start, e) for e, (_, sl) in enumerate(data.episode_slices())])
    out = {"true": data.action.numpy(), "pred": predict_windows(meta["method"], net, data), "episode": episode}
    if data.root is not None:
        out["root_true"] = data.root.numpy()
    return out
