"""The served decision's operating point, chosen on validation worlds.

The network decides a frame's class from its logits: static unless the active logit is at least 0,
else the action with the largest logit (`drp.predicted_class`). Cross-entropy makes those logits
posteriors under the training worlds' class frequencies and losses, so the argmax minimises the
frames a network gets wrong there; it does not balance the classes' recalls, and in worlds it never
saw (a lossy curtain, an unseen room) one class's logit drifts against another's. Offsets added to
the logits (`DRPConfig.active_offset`, `action_offsets`; the network unchanged) move the decision
between the classes: logit adjustment (Menon et al., ICLR 2021, "Long-tail learning via logit
adjustment"), the offsets fitted on a validation split of held-out worlds instead of read off the
class priors.

The rule (`fit_offsets`): the offsets that maximise the mean of the classes' recalls on the split
(static's recall is 1 − FPR), subject to an FPR no higher than `max_fpr` (`calibrate_checkpoint`'s
default: the network's own FPR on that split, so the offsets never buy recall with false
activations). Coordinate ascent over a grid of `STEP`, from zero; a tie keeps the smaller offset.
Only differences between the action logits move an argmax, so the last action's offset stays 0.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import replace
from pathlib import Path

import numpy as np
import torch

from mmhri.data.format import Dataset
from mmhri.errors import MmhriError
from mmhri.perception.checkpoint import CONFIG, check_dataset_fits, load_checkpoint, save_checkpoint
from mmhri.perception.drp import class_of
from mmhri.perception.evaluate import predict_split
from mmhri.perception.metrics import classification

STEP = 0.05  # the grid of each offset (logit units)
SPAN = 3.0  # each offset within ±SPAN
MAX_SWEEPS = 20  # coordinate-ascent passes over the offsets (it stops when a pass changes none)


def decide(
    active_logit: np.ndarray | None,
    action_logits: np.ndarray,
    static_class: int | None,
    active_offset: float = 0.0,
    action_offsets: np.ndarray | None = None,
) -> np.ndarray:
    """Class per frame [N] from the network's logits (`active_logit` [N], `action_logits` [N, A])
    with offsets: the served rule (`drp.class_of`)."""
    logits = action_logits if action_offsets is None else action_logits + np.asarray(action_offsets)
    active = None if active_logit is None else torch.from_numpy(np.asarray(active_logit + active_offset))
    return class_of(active, torch.from_numpy(np.asarray(logits)), static_class).numpy()


def class_recalls(true: np.ndarray, pred: np.ndarray, n_classes: int) -> np.ndarray:
    """Each class's recall [n_classes] (NaN for a class the frames do not hold)."""
    return np.asarray([(pred[true == c] == c).mean() if (true == c).any() else np.nan for c in range(n_classes)])


def fit_offsets(
    true: np.ndarray,
    active_logit: np.ndarray | None,
    action_logits: np.ndarray,
    static_class: int | None,
    max_fpr: float | None = None,
) -> tuple[float, np.ndarray]:
    """The rule of the module's docstring: (active offset, action offsets [A]) for the frames'
    true classes `true` [N] and the network's logits. One clear error where no offsets keep the
    FPR at `max_fpr` or under."""
    n_actions = action_logits.shape[-1]
    n_classes = n_actions + (0 if static_class is None else 1)
    if not np.isin(np.unique(true), np.arange(n_classes)).all():
        raise MmhriError(f"calibration: true classes outside 0..{n_classes - 1}")
    grid = np.round(np.arange(-SPAN, SPAN + STEP / 2, STEP), 6)
    grid = grid[np.argsort(np.abs(grid), kind="stable")]  # the smallest offset first: ties keep it
    has_active = static_class is not None and active_logit is not None
    offsets = np.zeros(n_actions + 1)  # [active, actions...]; the last action's stays 0
    free = ([0] if has_active else []) + list(range(1, n_actions))

    def score(o: np.ndarray) -> float:
        pred = decide(active_logit, action_logits, static_class, o[0], o[1:])
        if max_fpr is not None and static_class is not None:
            static = true == static_class
            if static.any() and (pred[static] != static_class).mean() > max_fpr + 1e-12:
                return -np.inf
        return float(np.nanmean(class_recalls(true, pred, n_classes)))

    best = score(offsets)
    for _ in range(MAX_SWEEPS):
        moved = False
        for i in free:
            trial = offsets.copy()
            values = []
            for v in grid:
                trial[i] = v
                values.append(score(trial))
            j = int(np.argmax(values))  # the first maximum: the smallest offset among equals
            if values[j] > best + 1e-12:
                offsets[i], best, moved = grid[j], values[j], True
        if not moved:
            break
    if not np.isfinite(best):
        raise MmhriError(f"calibration: no offsets within ±{SPAN} keep the FPR at {max_fpr:.3f} or under")
    return float(offsets[0]), offsets[1:]


def check_calibration(checkpoint: Path, data_dir: Path, split: str, out_dir: Path):
    """One clear error where `calibrate_checkpoint` cannot run (an unreadable checkpoint, a dataset
    it cannot score, an empty split, an `out_dir` holding any checkpoint, `checkpoint` itself
    included); else (model, meta, dataset)."""
    out_dir = Path(out_dir)
    if (out_dir / CONFIG).exists():  # the checkpoint itself included: what it was is kept
        raise MmhriError(f"{out_dir}: already holds a checkpoint; write the calibrated one to another -o")
    model, meta = load_checkpoint(checkpoint)
    ds = Dataset(data_dir)
    check_dataset_fits(meta, ds)
    if not ds.episodes(split):
        raise MmhriError(f"{ds.root}: split {split} has no episodes")
    return model, meta, ds


def calibrate_checkpoint(
    checkpoint: Path,
    data_dir: Path,
    split: str,
    out_dir: Path,
    max_fpr: float | None = None,
    on_episode: Callable[[], None] | None = None,
) -> dict:
    """`checkpoint` with the served decision's offsets fitted on `split` of `data_dir`
    (`fit_offsets`; `max_fpr` None: the network's own FPR there), written to `out_dir`: the same
    weights and tracks, `calibration` recording the rule, the split and its metrics without and
    with the offsets. Returns that record."""
    model, meta, ds = check_calibration(checkpoint, data_dir, split, out_dir)
    cfg = model.cfg
    p = predict_split(model, ds, split, on_episode=on_episode)
    active, logits, static = p.get("active_logit_net"), p["action_logits_net"], cfg.static_class

    def scores(pred: np.ndarray) -> dict:
        return {k: round(v, 4) for k, v in classification(p["true"], pred, static).items()}

    before = scores(decide(active, logits, static))
    limit = max_fpr if max_fpr is not None else before.get("FPR")
    active_offset, action_offsets = fit_offsets(p["true"], active, logits, static, limit)
    after = scores(decide(active, logits, static, active_offset, action_offsets))
    model.cfg = replace(cfg, active_offset=active_offset, action_offsets=tuple(float(x) for x in action_offsets))
    record = {
        "dataset": ds.root.name,
        "split": split,
        "rule": "max mean class recall, FPR <= max_fpr",
        "max_fpr": None if limit is None else round(float(limit), 4),
        "active_offset": round(active_offset, 4),
        "action_offsets": [round(float(x), 4) for x in action_offsets],
        "network": before,
        "calibrated": after,
    }
    save_checkpoint(out_dir, model, {**{k: v for k, v in meta.items() if k != "model"}, "calibration": record})
    return record
