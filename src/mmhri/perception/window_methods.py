"""Table I's window classifiers as checkpoints: `mmhri train --method radhar|waveman` and
`mmhri evaluate` on any dataset and split.

A window classifier labels each frame from the window ending at it (`RDT_FRAMES` frames):
RadHAR's network from voxelised point clouds, the WaveMan-style network from the Range-Time view.
Its checkpoint is `model.safetensors` + `config.json` (kind "window-classifier": the method,
classes, the network's sizes, the window, the frame rate it was trained at).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import torch

from mmhri.data.format import Dataset
from mmhri.dsp.rdt import RDT_FRAMES
from mmhri.errors import MmhriError
from mmhri.perception.baselines import RadHARNet, WaveManNet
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


def train_window_method(data_dir: str | Path, split: str, out_dir: str | Path, method: str, tc) -> Path:
    """Train `method` on `split` and write its checkpoint into `out_dir`."""
    from safetensors.torch import save_model

    from mmhri.perception.bench import train_window_classifier

    ds = Dataset(data_dir)
    if method == "waveman" and not ds.manifest.get("range_m"):
        raise MmhriError(f"{data_dir}: the waveman method needs RD maps; this dataset has point clouds only")
    data = _tensors(ds, split, method)
    doppler = 0 if data.rd is None else data.rd.shape[-1] // 2
    torch.manual_seed(tc.seed)
    net = train_window_classifier(method, _build(method, len(ds.classes), doppler), data, tc, log=lambda s: None)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    save_model(net, str(out / "model.safetensors"))
    meta = {
        "kind": KIND,
        "method": method,
        "classes": ds.classes,
        "doppler_channels": doppler,
        "window_frames": RDT_FRAMES,
        "frame_rate_hz": ds.frame_rate_hz,
        "dataset": ds.root.name,
        "split": split,
        "train": dict(tc.__dict__),
    }
    (out / "config.json").write_text(json.dumps(meta, indent=1))
    return out


def is_window_checkpoint(path: str | Path) -> bool:
    try:
        return json.loads((Path(path) / "config.json").read_text()).get("kind") == KIND
    except (OSError, ValueError, AttributeError):
        return False


def load_window_method(path: str | Path) -> tuple[torch.nn.Module, dict]:
    from safetensors.torch import load_model

    path = Path(path)
    try:
        meta = json.loads((path / "config.json").read_text())
        net = _build(meta["method"], len(meta["classes"]), int(meta["doppler_channels"]))
        load_model(net, str(path / "model.safetensors"))
    except (OSError, ValueError, KeyError, RuntimeError) as e:
        raise MmhriError(f"{path}: not a readable window-classifier checkpoint ({str(e).splitlines()[0]})") from None
    return net.eval(), meta


def predict_window_method(
    net: torch.nn.Module, meta: dict, ds: Dataset, split: str, episode_ids: list[str] | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """(true, predicted) class per frame of the split's episodes."""
    from mmhri.perception.bench import predict_windows

    if ds.classes != meta["classes"]:
        raise MmhriError(f"{ds.root}: classes {ds.classes} differ from the checkpoint's {meta['classes']}")
    rate = ds.frame_rate_hz
    if meta.get("frame_rate_hz") and rate and abs(rate - meta["frame_rate_hz"]) > 1e-6:
        raise MmhriError(
            f"{ds.root}: {rate:g} frames/s, the checkpoint was trained at {meta['frame_rate_hz']:g} "
            "(its windows would span another time)"
        )
    data = _tensors(ds, split, meta["method"], episode_ids)
    return data.action.numpy(), predict_windows(meta["method"], net, data)
