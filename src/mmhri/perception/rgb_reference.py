"""The RGB reference: a camera skeleton and the AGCN action classifier of Table I's RGB row.

What the paper compares the radar with: a camera beside the radar detects the person's 2D/3D
skeleton (here: the true joints plus `CAMERA_NOISE_M` Gaussian detection noise, and nothing
where a curtain or an attenuating box hides the person), and an AGCN classifies the action from
the last `RDT_FRAMES` skeletons. The trials' RGB mode streams it (`CameraReference`); it never
sees the true action. The classifier is trained on camera skeletons of the clear office
(`train_rgb_reference`; `mmhri train --method rgb-agcn`) and ships beside the radar model.
"""

from __future__ import annotations

from collections import deque
from pathlib import Path

import numpy as np
import torch

from mmhri.data.format import Dataset
from mmhri.dsp.rdt import RDT_FRAMES
from mmhri.errors import MmhriError
from mmhri.labels import static_class
from mmhri.perception.baselines import AGCN, CAMERA_NOISE_M, camera_joints
from mmhri.perception.checkpoint import load_module_checkpoint, save_module_checkpoint
from mmhri.perception.state import HumanState

KIND = "rgb-agcn"


def shipped_rgb_reference() -> Path:
    return Path(__file__).parent / "checkpoints" / "rgb_agcn"


def train_rgb_reference(data_dir: str | Path, split: str, out_dir: str | Path, tc) -> Path:
    """Train the AGCN on camera skeletons of the frames of `split` a camera sees; write
    `model.safetensors` + `config.json` into `out_dir`."""
    from mmhri.perception.bench import _visible_frames, train_window_classifier
    from mmhri.perception.data import SplitTensors

    ds = Dataset(data_dir)
    data = SplitTensors(ds, split, need_rd=False)
    visible = _visible_frames(ds, data)
    if not visible.any():
        raise MmhriError(f"{data_dir}: no frame of {split} is visible to a camera (every scene has a curtain)")
    joints, _ = camera_joints(data, visible, tc.seed)
    torch.manual_seed(tc.seed)
    net = train_window_classifier("agcn", AGCN(len(ds.classes)), data, tc, joints=joints, usable=visible)
    meta = {
        "kind": KIND,
        "classes": ds.classes,
        "window_frames": RDT_FRAMES,
        "noise_m": CAMERA_NOISE_M,
        "dataset": ds.root.name,
        "split": split,
        "frames": int(visible.sum()),
        "train": dict(tc.__dict__),
    }
    return save_module_checkpoint(out_dir, net, meta)


def load_rgb_reference(path: str | Path | None = None) -> tuple[torch.nn.Module, dict]:
    return load_module_checkpoint(
        path if path is not None else shipped_rgb_reference(), KIND, lambda m: AGCN(len(m["classes"]))
    )


class CameraReference:
    """Streaming RGB reference: one camera skeleton per radar frame -> a human state."""

    def __init__(self, net: torch.nn.Module | None = None, meta: dict | None = None):
        if net is None or meta is None:
            net, meta = load_rgb_reference()
        self.net, self.meta = net, meta
        self.static = static_class(meta["classes"])
        self.length = int(meta["window_frames"])
        self.window: deque[np.ndarray] = deque(maxlen=self.length)

    def reset(self) -> None:
        self.window.clear()

    @torch.no_grad()
    def step(self, truth: HumanState, visible: bool, rng: np.random.Generator) -> HumanState:
        """The camera's state for the person whose true joints are in `truth` (only joints and
        the root are read from it; the action comes from the classifier)."""
        if not visible:
            self.window.clear()  # the tracker loses the person
            return HumanState.invalid(truth.timestamp_s, "person not visible to the camera")
        noise_m = float(self.meta["noise_m"])
        joints = truth.joints_m + rng.normal(0, noise_m, truth.joints_m.shape).astype(np.float32)
        root = truth.root_m + rng.normal(0, noise_m, 3).astype(np.float32)
        self.window.append(joints)
        frames = list(self.window)
        frames = [frames[0]] * (self.length - len(frames)) + frames  # padded as the training windows
        w = torch.from_numpy(np.stack(frames))[None]  # [1, T, J, 3]
        p = torch.softmax(self.net(w - w[:, -1:, :1]), dim=-1)[0].numpy()
        if self.static is None:
            p_active, p_action = 1.0, p
        else:
            p_active = float(1.0 - p[self.static])
            rest = np.delete(p, self.static)
            p_action = rest / max(float(rest.sum()), 1e-9)
        return HumanState(truth.timestamp_s, p_active, p_action.astype(np.float32), root, joints, True, 0)
