"""Weight averaging ("model soup", Wortsman et al., ICML 2022): fine-tunes of one checkpoint that
differ only in their seed (or recipe) sit in one basin of the loss, and the mean of their weights
is one network of the same size and step time that, in that paper's fine-tunes, scores about
like their ensemble, and takes out much of the seed-to-seed spread of a single fine-tune
(docs/results.md, session 29).

Only networks are averaged: a learned root or pose track is trained on one network's frozen
outputs, so it is trained again on the average (`mmhri train-track --init OUT`). Batch-norm
running statistics are averaged with the weights (no pass over data)."""

from __future__ import annotations

from pathlib import Path

import torch

from mmhri.errors import MmhriError
from mmhri.perception.checkpoint import CONFIG, load_checkpoint, save_checkpoint, training_recipe


def _union(values: list, sep: str) -> str:
    """The ingredients' datasets (sep ", ") or splits (sep "+": a union, as `--split` writes it),
    each named once in order: what the average has learned from."""
    parts = (part.strip() for v in values if v for part in str(v).split(sep.strip()))
    return sep.join(dict.fromkeys(parts))


def _start(meta: dict) -> tuple:
    """Where a fine-tune started: the checkpoint it names (`train.init`) and that one's lineage."""
    return (meta.get("train") or {}).get("init"), meta.get("lineage")


def average_checkpoints(paths: list[Path], out_dir: Path) -> Path:
    """The mean of the weights of `paths` (DRP checkpoints fine-tuned from one checkpoint, without
    tracks), written to `out_dir` as a checkpoint whose `train.average_of` lists the ingredients'
    recipes (each with its dataset and split; the checkpoint's own are the union of theirs). One
    clear error where they cannot be averaged; nothing is written then."""
    paths, out_dir = [Path(p) for p in paths], Path(out_dir)
    if len(paths) < 2:
        raise MmhriError("averaging needs two or more checkpoints")
    resolved = [p.resolve() for p in paths]
    if len(set(resolved)) < len(resolved):
        raise MmhriError("a checkpoint is given twice (each would count as two ingredients)")
    if (out_dir / CONFIG).exists():
        raise MmhriError(f"{out_dir}: already holds a checkpoint; write the average to another -o")
    models, metas = zip(*(load_checkpoint(p) for p in paths), strict=True)  # each: one line if unreadable
    first, start = paths[0], _start(metas[0])
    for p, model, meta in zip(paths, models, metas, strict=True):
        if model.track is not None or model.pose_track is not None:
            raise MmhriError(
                f"{p}: has a learned {'root' if model.track is not None else 'pose'} track, trained on its own "
                "network's outputs; average the networks (before mmhri train-track), then train the tracks on "
                "the average"
            )
        if model.cfg.active_offset or model.cfg.action_offsets:
            raise MmhriError(
                f"{p}: its served decision is calibrated (mmhri calibrate) for its own logits; average the "
                "networks before calibrating, then calibrate the average"
            )
        for what, mine, theirs in (
            ("model config", model.cfg.as_dict(), models[0].cfg.as_dict()),
            ("input spec", meta.get("input"), metas[0].get("input")),
            ("classes", meta.get("classes"), metas[0].get("classes")),
            ("joints", meta.get("joints"), metas[0].get("joints")),
        ):
            if mine != theirs:
                raise MmhriError(f"{p}: its {what} differs from {first}'s; only copies of one network average")
        if start[0] is None or _start(meta) != start:
            raise MmhriError(
                f"{p}: not fine-tuned from the checkpoint {first} was (train.init and lineage differ); "
                "weights average only within one fine-tune's basin"
            )
    states = [m.state_dict() for m in models]
    mean = {
        k: torch.stack([s[k] for s in states]).mean(0) if v.is_floating_point() else v for k, v in states[0].items()
    }  # integer buffers (batch-norm step counts) are the first's: inference does not read them
    model = models[0]
    model.load_state_dict(mean)
    meta = {k: v for k, v in metas[0].items() if k not in ("model", "train", "dataset", "split")}
    meta["dataset"] = _union([m.get("dataset") for m in metas], ", ")
    meta["split"] = _union([m.get("split") for m in metas], "+")
    meta["train"] = {
        "init": start[0],
        "average_of": [
            {
                "checkpoint": p.name,
                "dataset": m.get("dataset"),
                "split": m.get("split"),
                **(training_recipe(m.get("train")) or {}),
            }
            for p, m in zip(paths, metas, strict=True)
        ],
    }
    save_checkpoint(out_dir, model, meta)
    return out_dir
