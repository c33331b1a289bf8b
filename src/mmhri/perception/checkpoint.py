"""Checkpoints: `model.safetensors` (weights, no pickle) + `config.json` (model config, classes,
training record). The optimizer state for resuming lives beside them in `train_state.pt`."""

from __future__ import annotations

import json
import math
import os
from collections.abc import Callable
from dataclasses import asdict, replace
from pathlib import Path

import torch
from safetensors.torch import load_file, save_file

from mmhri.errors import MmhriError
from mmhri.perception.drp import DRPConfig, DRPModel

WEIGHTS, CONFIG, TRAIN_STATE = "model.safetensors", "config.json", "train_state.pt"


def save_checkpoint(out_dir: Path, model: DRPModel, meta: dict) -> None:
    out_dir.mkdir(parents=True, exist_ok=True)
    tmp = out_dir / (WEIGHTS + ".tmp")
    save_file({k: v.detach().cpu().contiguous() for k, v in model.state_dict().items()}, str(tmp))
    os.replace(tmp, out_dir / WEIGHTS)
    tmp_cfg = out_dir / (CONFIG + ".tmp")  # a reader never sees a half-written config
    tmp_cfg.write_text(json.dumps({"model": model.cfg.as_dict(), **meta}, indent=1))
    os.replace(tmp_cfg, out_dir / CONFIG)


# the networks that start fresh when a warm start changes the field that shapes them
FRESH_WHEN_CHANGED = {
    "rdt_stream": ("rt.", "dt.", "rt_time.", "dt_time."),  # the RDT stream's networks
    "root_points": ("root_head.", "sigma_head."),  # the root's heads: their input and the offset's frame
    "root_attention": ("root_head.", "sigma_head."),  # the root's heads: the anchor they offset from
    "pose_prior": ("pose_head.2.",),  # the pose head's last layer: a residual (zero) on the prior, or the whole pose
    "pose_prototypes": ("pose_head.2.", "pose_choice."),  # the residual and the choice, on other prototypes
}
# networks a warm start that adds them begins as a copy of another: the root's own attention starts
# as the point attention it departs from
START_AS = {"root_where.": "where.", "root_embed.": "rpc.embed.", "root_block.": "rpc.block1."}
# layers whose input a warm start that turns the field on widens by new trailing inputs: they keep
# their weights, the new inputs start at zero weight (the model starts as the checkpoint was)
WIDENED_WHEN_ADDED = {"root_range": ("root_head.0.weight", "sigma_head.weight")}
# what a model config written before a field existed was trained with (before localisation, the
# frame-wise RDT streams, the bounded memory, the person-centred pose pooling, the radial pose frame)
LEGACY_MODEL_FIELDS = {
    "locate": False,
    "rdt_stream": "window",
    "memory": "paper",
    "pose_points": False,
    "pose_frame": "radar",
    "root_points": False,
    "root_attention": False,
    "root_features": False,
    "root_range": False,
    "root_track": False,
    "point_rank_db_per_decade": 0.0,
    "pose_prior": False,
    "pose_prototypes": 0,
    "pose_track": False,
}
# the same fields as a model made now has them (what a rerun must find in a checkpoint it continues)
NEW_MODEL_FIELDS = {k: getattr(DRPConfig, k) for k in LEGACY_MODEL_FIELDS}


def load_checkpoint(path: str | Path, warm_start: bool = False, overrides: dict | None = None) -> tuple[DRPModel, dict]:
    """A model ready for inference (eval mode) and the checkpoint's config record.

    `warm_start` (fine-tuning): tensors whose name or shape no longer match this mmHRI's model
    (a changed head) start fresh instead of being an error; the record lists them. `overrides`
    (warm start only): model-config fields to change, e.g. {"rdt_stream": "frames"} — a changed
    RDT stream starts its networks (`rt`, `dt`, `rt_time`, `dt_time`) fresh, a changed `root_points`
    or `root_attention` the root's heads (`FRESH_WHEN_CHANGED`); an added root attention starts as
    a copy of the point attention (`START_AS`); an added RT range widens the root's heads with
    inputs of zero weight (`WIDENED_WHEN_ADDED`)."""
    if overrides and not warm_start:
        raise ValueError("load_checkpoint: config overrides need warm_start (the weights are for the saved config)")
    path = Path(path)
    try:
        meta = json.loads((path / CONFIG).read_text())
    except FileNotFoundError:
        raise MmhriError(f"{path}: not a checkpoint (no {CONFIG})") from None
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        raise MmhriError(f"{path / CONFIG}: corrupt ({e})") from None
    if not isinstance(meta, dict) or not isinstance(meta.get("model"), dict):
        raise MmhriError(f"{path / CONFIG}: not a checkpoint config (no 'model' table)")
    try:
        cfg = DRPConfig(**{**LEGACY_MODEL_FIELDS, **meta["model"]})
        widened = tuple(
            name
            for field, names in WIDENED_WHEN_ADDED.items()
            if (overrides or {}).get(field, getattr(cfg, field)) and not getattr(cfg, field)
            for name in names
        )
        fresh = tuple(
            prefix
            for field, prefixes in FRESH_WHEN_CHANGED.items()
            if (overrides or {}).get(field, getattr(cfg, field)) != getattr(cfg, field)
            for prefix in prefixes
        )
    except (KeyError, TypeError, ValueError, RuntimeError) as e:
        raise MmhriError(f"{path / CONFIG}: model config does not match this mmHRI ({e})") from None
    try:
        cfg = replace(cfg, **(overrides or {}))
        model = DRPModel(cfg)
    except (KeyError, TypeError, ValueError, RuntimeError) as e:
        if not overrides:
            raise MmhriError(f"{path / CONFIG}: model config does not match this mmHRI ({e})") from None
        changed = ", ".join(f"{k} = {v!r}" for k, v in overrides.items() if getattr(cfg, k, None) != v)
        raise MmhriError(f"{path}: cannot be changed to {changed} ({e})") from None
    try:
        state = load_file(str(path / WEIGHTS))
    except FileNotFoundError:
        raise MmhriError(f"{path}: no {WEIGHTS}") from None
    except Exception as e:  # noqa: BLE001 - safetensors raises its own error type for truncated or corrupt files
        raise MmhriError(
            f"{path / WEIGHTS}: corrupt or truncated weights ({str(e).splitlines()[0] if str(e) else type(e).__name__})"
        ) from None
    missing, unexpected = set(model.state_dict()) - set(state), set(state) - set(model.state_dict())
    if warm_start:
        own = model.state_dict()
        keep = {
            k: v
            for k, v in state.items()
            if k in own and own[k].shape == v.shape and not (fresh and k.startswith(fresh))
        }
        for k in widened:
            old, new = state.get(k), own[k]
            if old is not None and old.ndim == 2 and old.shape[0] == new.shape[0] and old.shape[1] < new.shape[1]:
                keep[k] = torch.cat([old, old.new_zeros(old.shape[0], new.shape[1] - old.shape[1])], dim=1)
        for new, source in START_AS.items():
            for k in own:
                if k.startswith(new) and k not in state and k not in keep:
                    src = source + k[len(new) :]
                    if src in state and state[src].shape == own[k].shape:
                        keep[k] = state[src]
        model.load_state_dict(keep, strict=False)
        meta["warm_start_fresh"] = sorted(set(own) - set(keep))
        model.eval()
        return model, meta
    if missing or unexpected:
        raise MmhriError(
            f"{path}: weights do not match the model config ({len(missing)} missing, {len(unexpected)} unexpected "
            "tensors)"
        )
    try:
        model.load_state_dict(state)
    except RuntimeError as e:
        raise MmhriError(
            f"{path}: weights do not match the model config "
            f"({str(e).splitlines()[1].strip() if len(str(e).splitlines()) > 1 else e})"
        ) from None
    model.eval()
    return model, meta


def training_recipe(record: dict | None) -> dict | None:
    """A checkpoint's training (or track) record without its per-epoch history, its last
    validation kept; None for no record."""
    if not isinstance(record, dict):
        return None
    last = (record.get("history") or [{}])[-1]
    return {
        **{k: v for k, v in record.items() if k != "history"},
        **({"val": last["val"]} if isinstance(last, dict) and "val" in last else {}),
    }


def lineage_of(meta: dict, name: str) -> list[dict]:
    """The recipes behind a fine-tune that starts from the checkpoint `name` with record `meta`,
    oldest first: that checkpoint's own lineage, then that checkpoint (its dataset and split, the
    network's training recipe and last validation, the track's recipe; no per-epoch history), so a
    model grown in steps describes itself."""
    step = {
        "checkpoint": name,
        "dataset": meta.get("dataset"),
        "split": meta.get("split"),
        "train": training_recipe(meta.get("train")),
        "track": training_recipe(meta.get("track")),
    }
    return [*meta.get("lineage", []), {k: v for k, v in step.items() if v is not None}]


def shipped_checkpoint() -> Path:
    """The default DRP + MSSM checkpoint inside the package."""
    from importlib import resources

    return Path(str(resources.files("mmhri.perception").joinpath("checkpoints", "drp_mssm")))


# ------------------------------------------------------------------------- input spec
def radar_profile_spec(cfg) -> dict:
    """The numbers of a radar profile that a model's inputs depend on (`RadarConfig`)."""
    return {
        "n_tx": cfg.n_tx,
        "n_rx": cfg.n_rx,
        "n_samples": cfg.n_samples,
        "n_loops": cfg.n_loops,
        "sample_rate_hz": round(cfg.profile.sample_rate_hz, 3),
        "slope_hz_per_s": round(cfg.profile.slope_hz_per_s, 3),
        "chirp_period_s": round(cfg.chirp_period_s, 12),
        "frame_period_s": round(cfg.frame_period_s, 9),
        "range_resolution_m": round(cfg.range_resolution_m, 9),
        "velocity_resolution_mps": round(cfg.velocity_resolution_mps, 9),
    }


def input_spec(ds_manifest: dict, model_cfg) -> dict:
    """What a model was trained on: windows, point stack, Doppler pooling, DSP options and the
    radar profile (None for point-cloud datasets without a .cfg)."""
    from mmhri.data.format import manifest_frame_rate_hz
    from mmhri.dsp.pointcloud import POINT_STACK_FRAMES
    from mmhri.radar.cfg import parse_cfg_text

    cfg_text = ds_manifest.get("radar_cfg") or ""
    return {
        "rdt_frames": model_cfg.rdt_frames,
        "point_stack": POINT_STACK_FRAMES,
        "doppler_pool": model_cfg.doppler_pool,
        "max_points": model_cfg.max_points,
        "frame_rate_hz": manifest_frame_rate_hz(ds_manifest),
        "dsp": ds_manifest.get("dsp", {}),
        "radar_profile": radar_profile_spec(parse_cfg_text(cfg_text)) if cfg_text else None,
    }


def dsp_options_of(meta: dict) -> dict:
    """The DSP options a checkpoint record's training data was made with (`input_spec`'s "dsp";
    empty for a checkpoint without them: the defaults)."""
    spec = (meta.get("input") if isinstance(meta, dict) else None) or {}
    return dict(spec.get("dsp") or {})


def trained_dsp_options(path: str | Path) -> dict:
    """`dsp_options_of` the checkpoint at `path`, read from its config alone (no weights loaded).
    An unreadable checkpoint: `load_checkpoint`'s one-line error."""
    try:
        meta = json.loads((Path(path) / CONFIG).read_text())
    except (OSError, ValueError):
        load_checkpoint(path)  # raises its one-line error
        raise
    return dsp_options_of(meta)


def checkpoint_kind(path: str | Path) -> str | None:
    """The `kind` a small-module checkpoint's config.json declares (None: a DRP checkpoint or none)."""
    try:
        kind = json.loads((Path(path) / CONFIG).read_text()).get("kind")
    except (OSError, ValueError, AttributeError):
        return None
    return kind if isinstance(kind, str) else None


def save_module_checkpoint(out_dir: str | Path, net: torch.nn.Module, meta: dict) -> Path:
    """A baseline network (`meta["kind"]` says which) as `model.safetensors` + `config.json`.
    `save_model`: tolerates tensors shared between layers (the AGCN's adjacency)."""
    from safetensors.torch import save_model

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    save_model(net, str(out / WEIGHTS))
    tmp = out / (CONFIG + ".tmp")
    tmp.write_text(json.dumps(meta, indent=1))
    os.replace(tmp, out / CONFIG)
    return out


def load_module_checkpoint(
    path: str | Path, kind: str, build: Callable[[dict], torch.nn.Module]
) -> tuple[torch.nn.Module, dict]:
    """The network `build(meta)` with the weights of a checkpoint of `kind`, in eval mode."""
    from safetensors.torch import load_model

    path = Path(path)
    try:
        meta = json.loads((path / CONFIG).read_text())
        if not isinstance(meta, dict) or meta.get("kind") != kind:
            raise MmhriError(f"{path}: not a {kind} checkpoint")
        net = build(meta)
        load_model(net, str(path / WEIGHTS))
    except (OSError, ValueError, KeyError, RuntimeError) as e:
        raise MmhriError(f"{path}: not a readable {kind} checkpoint ({str(e).splitlines()[0]})") from None
    return net.eval(), meta


def check_frame_rate(meta: dict, dataset) -> None:
    """Refuse (one line) a dataset recorded at another frame rate than the checkpoint was trained
    at: its windows (2 s of RD maps, 4 point clouds, the memory) would span other durations."""
    trained = meta.get("input", {}).get("frame_rate_hz")
    got = dataset.frame_rate_hz
    if trained and got and abs(got - trained) > 0.01 * trained:
        hint = (
            f" (re-import with --stride {round(got / trained)})" if got > trained and round(got / trained) > 1 else ""
        )
        raise MmhriError(
            f"{dataset.root}: {got:g} frames/s, but the checkpoint was trained at {trained:g} frames/s{hint}"
        )


def _generate_hint(key: str, value) -> str:
    """The `mmhri data generate` option that makes data with a DSP option's value, where it has one."""
    return f": mmhri data generate ... --{key.replace('_', '-')} {value:g}" if key == "threshold_db" else ""


def check_dsp_options(meta: dict, dataset) -> None:
    """Refuse (one line) a dataset whose point clouds or RD maps were made with other DSP options
    than the checkpoint was trained on (`dsp.pipeline.DSP_OPTIONS`): e.g. another energy threshold
    gives the model clouds of another density. Either side unrecorded (imported point clouds, older
    checkpoints): no check."""
    trained, got = dsp_options_of(meta), dataset.manifest.get("dsp") or {}
    for key in sorted(set(trained) & set(got)):
        if trained[key] != got[key]:
            raise MmhriError(
                f"{dataset.root}: made with the DSP option {key} = {got[key]!r}, but the checkpoint was trained on "
                f"{trained[key]!r} (make the data as it was trained{_generate_hint(key, trained[key])}, or fine-tune "
                "the checkpoint on this data: mmhri train --init)"
            )


def check_dataset_fits(meta: dict, dataset) -> None:
    """Refuse (one line) a dataset a checkpoint cannot be scored on: other classes, another frame
    rate (`check_frame_rate`) or other DSP options (`check_dsp_options`)."""
    if dataset.classes != meta["classes"]:
        raise MmhriError(f"{dataset.root}: classes {dataset.classes} differ from the checkpoint's {meta['classes']}")
    check_frame_rate(meta, dataset)
    check_dsp_options(meta, dataset)


def check_radar_profile(meta: dict, cfg, source: str = "checkpoint") -> None:
    """Refuse (one line) a radar profile the checkpoint was not trained for."""
    trained = (meta.get("input") or {}).get("radar_profile")
    if not trained:
        return  # an older checkpoint, or one trained on point clouds without a profile
    now = radar_profile_spec(cfg)
    for key, value in trained.items():
        if key in now and not math.isclose(float(now[key]), float(value), rel_tol=1e-6, abs_tol=1e-12):
            raise MmhriError(
                f"{source} was trained for another radar profile: {key} {value} there, {now[key]} in this radar's .cfg "
                "(train or fine-tune a model on data of this profile)"
            )


def check_same_training(ck: Path, tc, extendable: bool = False, model: dict | None = None) -> None:
    """One clear error when `ck` was trained with other settings than `tc` (a `TrainConfig`):
    never reused or continued silently. `extendable`: a model that continues to more epochs (DRP)
    may differ in `epochs`. `model`: model-config fields it must have too (e.g. {"memory":
    "bounded"}; a field the checkpoint predates reads as in `LEGACY_MODEL_FIELDS`)."""
    if not (ck / CONFIG).exists():
        return
    meta = json.loads((ck / CONFIG).read_text())
    old = meta.get("train", {})  # the `TrainConfig` fields and progress, finished or part-way
    want = asdict(tc)
    # a field the checkpoint predates reads as its default (it was trained without it)
    was = {**asdict(type(tc)()), **old} if old else {}
    diff = {k: (was[k], v) for k, v in want.items() if k in was and was[k] != v and not (extendable and k == "epochs")}
    if diff:
        said = ", ".join(f"{k} {a} (now {b})" for k, (a, b) in diff.items())
        raise MmhriError(f"{ck}: trained with other settings ({said}); rerun with them or use another -o")
    done = {**LEGACY_MODEL_FIELDS, **meta.get("model", {})}
    diff = {k: (done.get(k), v) for k, v in (model or {}).items() if done.get(k) != v}
    if diff:
        said = ", ".join(f"{k} {a} (now {b})" for k, (a, b) in diff.items())
        raise MmhriError(f"{ck}: trained with another model ({said}); rerun with it or use another -o")
