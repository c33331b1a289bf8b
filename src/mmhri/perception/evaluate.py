"""Evaluation of a checkpoint on a split: whole episodes, frame by frame in order (the MSSM state
and the served root's track or hold run through each episode as they would on a robot)."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np
import torch

from mmhri.data.format import Dataset
from mmhri.errors import MmhriError
from mmhri.labels import ACTIONS, AZIMUTH_WAVE, RADIAL_WAVE, static_class
from mmhri.perception.data import SplitTensors, has_roots
from mmhri.perception.drp import DRPModel, class_of, class_probabilities, decision_logits
from mmhri.perception.metrics import (
    ConfirmRule,
    boundary_collar,
    by_ground_range,
    classification,
    confusion,
    gesture_confirmations,
    per_subject,
    pose_errors,
)
from mmhri.perception.pose_track import points_seen
from mmhri.perception.root_hold import hold_roots
from mmhri.perception.root_track import frame_evidence

CHUNK = 100  # frames per forward pass; the MSSM state is carried between chunks


@torch.no_grad()
def predict_split(
    model: DRPModel,
    ds: Dataset,
    split: str,
    episode_ids: list[str] | None = None,
    on_episode: Callable[[], None] | None = None,
) -> dict[str, np.ndarray]:
    """Per-frame predictions and truths over the split's episodes (or `episode_ids` of it): the
    class and each class's probability (`p_class`), p_active (both as served: `decision_logits`;
    the network's own `p_class_net`, `action_logits_net`, `active_logit_net`), the served root and σ (and the
    network's, `root_net`, `sigma_net`), the served pose (and with a pose track the network's,
    `pose_net`), the episode index, and the truths. A model with a root track also gives what a
    pose track reads of each frame (`pose_track.points_seen`: `pose_cues`, `pose_near`, float16, and
    `pose_near_mask`)."""
    cfg = model.cfg
    was_training = model.training
    model.eval()
    data = SplitTensors.for_model(ds, split, cfg, episode_ids)
    out = {k: [] for k in ("true", "pred", "p_class", "p_active", "root_pred", "root_sigma", "pose_pred", "episode")}
    out.update(evidence=[], root_track=[], sigma_track=[], pose_cues=[], pose_near=[], pose_near_mask=[], pose_net=[])
    out.update(p_class_net=[], action_logits_net=[], active_logit_net=[])
    tracker = model.track
    for e, (_, sl) in enumerate(data.episode_slices()):
        h = track = pose_h = None
        for lo in range(sl.start, sl.stop, CHUNK):
            frames = torch.arange(lo, min(lo + CHUNK, sl.stop))[None]
            inputs, _ = data.batch(frames)
            o = model(inputs, h0=h)
            h = o.get("h")
            served = decision_logits(o, cfg)  # the class as served; the tracks read the network's own logits
            p_class_net = class_probabilities(o, cfg)
            out["pred"].append(
                class_of(served.get("active_logit"), served["action_logits"], cfg.static_class)[0].numpy()
            )
            out["p_class"].append(class_probabilities(served, cfg)[0].numpy())  # [frames, classes]
            out["p_active"].append(
                torch.sigmoid(served["active_logit"])[0].numpy() if "active_logit" in o else np.ones(frames.shape[1])
            )
            out["p_class_net"].append(p_class_net[0].numpy())  # a pose track's input
            out["action_logits_net"].append(o["action_logits"][0].numpy())  # what `calibrate` offsets
            if "active_logit" in o:
                out["active_logit_net"].append(o["active_logit"][0].numpy())
            out["root_pred"].append(o["root_m"][0].numpy())
            if "root_sigma_m" in o:  # with what a track reads of each frame (`root_track.frame_evidence`)
                out["root_sigma"].append(o["root_sigma_m"][0].numpy())
                out["evidence"].append(frame_evidence(o)[0].numpy())
            if tracker is not None:
                track_root, track_sigma, track = tracker(o["root_m"], frame_evidence(o), track)
                out["root_track"].append(track_root[0].numpy())
                out["sigma_track"].append(track_sigma[0].numpy())
                if "pose_m" in o:  # with what a pose track reads of each frame's points (`pose_track.points_seen`)
                    seen = points_seen(inputs["points"], inputs["points_mask"], track_root)
                    out["pose_cues"].append(seen.cues[0].numpy())
                    out["pose_near"].append(seen.near[0].half().numpy())
                    out["pose_near_mask"].append(seen.near_mask[0].numpy())
                    if model.pose_track is not None:
                        out["pose_net"].append(o["pose_m"][0].numpy())
                        o["pose_m"], pose_h = model.pose_track.serve(o["pose_m"], p_class_net, seen, track_root, pose_h)
            if "pose_m" in o:
                out["pose_pred"].append(o["pose_m"][0].numpy())
            out["episode"].append(np.full(frames.shape[1], e))
        out["true"].append(data.action[sl].numpy())
        if on_episode:
            on_episode()
    model.train(was_training)
    res = {k: np.concatenate(v) for k, v in out.items() if v}
    if "root_sigma" in res:  # what the robot gets: the model's track (`root_track`), else the network's root held
        res["root_net"], res["sigma_net"] = res["root_pred"], res["root_sigma"]  # through frames it cannot place
        if "root_track" in res:
            res["root_pred"], res["root_sigma"] = res.pop("root_track"), res.pop("sigma_track")
        else:
            res["root_pred"], res["root_sigma"] = hold_roots(res["root_net"], res["sigma_net"], res["episode"])
    if data.root is not None and data.joints is not None:
        res["root_true"], res["pose_true"] = data.root.numpy(), (data.joints - data.root[:, None]).numpy()
    return res


def metrics_from_predictions(p: dict[str, np.ndarray], static_class: int | None) -> dict[str, float]:
    m = classification(p["true"], p["pred"], static_class)
    if "episode" in p:  # the same away from the label changes (`metrics.boundary_collar`)
        away = ~boundary_collar(p["true"], p["episode"])
        collar = classification(p["true"][away], p["pred"][away], static_class)
        m.update({f"{k}_collar": v for k, v in collar.items() if k != "Static-F1"})
    if "pose_true" in p and "pose_pred" in p:
        m.update(pose_errors(p["root_true"], p["root_pred"], p["pose_true"], p["pose_pred"], p["episode"]))
        if "root_sigma" in p:  # is σ honest? the share of frames whose root error is within 2σ
            err_m = np.linalg.norm(p["root_pred"] - p["root_true"], axis=-1)
            m["root_sigma_cm"] = float(p["root_sigma"].mean() * 100)
            m["root_within_2sigma"] = float((err_m <= 2 * p["root_sigma"]).mean())
        if "root_net" in p:  # the network's own per-frame root, before the hold
            m["TE_net_cm"] = float(np.linalg.norm(p["root_net"] - p["root_true"], axis=-1).mean() * 100)
    m["frames"] = int(p["true"].size)
    return {k: round(v, 4) if isinstance(v, float) else v for k, v in m.items()}


def gesture_metrics(p: dict[str, np.ndarray], classes: list[str], rule: ConfirmRule, frame_rate_hz: float) -> dict:
    """`metrics.gesture_confirmations` of each gesture the stage tracker acts on (the azimuth wave
    starts a delivery, the radial wave a retrieval) that the dataset's classes hold, keyed
    `<class>_confirmed`, `<class>_confirm_s`, `<class>_false_per_min`; from the served decisions
    (`pred`, `p_active`)."""
    out = {}
    for gesture in (ACTIONS[AZIMUTH_WAVE], ACTIONS[RADIAL_WAVE]):
        if gesture in classes and "p_active" in p and "episode" in p:
            c = classes.index(gesture)
            got = gesture_confirmations(p["true"], p["pred"], p["p_active"], p["episode"], c, rule, frame_rate_hz)
            out.update({f"{gesture}_{k}": round(v, 4) for k, v in got.items()})
    return out


def episode_intervals(
    p: dict[str, np.ndarray],
    static_class: int | None,
    resamples: int = 1000,
    level: float = 0.95,
    seed: int = 0,
) -> dict[str, tuple[float, float]]:
    """Percentile bootstrap intervals (`level`) of every metric of `metrics_from_predictions`,
    resampling whole episodes with replacement (`resamples` draws, seeded): an episode's frames
    are one person, room and script, so they are not independent, and resampling frames would
    understate the spread. Each draw renumbers its episodes (a repeated episode is a new one for
    the jitter). A metric undefined in a draw (a class that none of its episodes holds) is left
    out of that metric's interval only; scipy.stats.bootstrap takes a statistic of fixed shape
    and keeps no such draws apart, hence this loop."""
    episode = p["episode"]
    cuts = np.flatnonzero(np.diff(episode)) + 1
    slices = np.split(np.arange(episode.size), cuts)
    rng = np.random.default_rng(seed)
    draws: dict[str, list[float]] = {}
    for _ in range(resamples):
        pick = rng.integers(len(slices), size=len(slices))
        idx = np.concatenate([slices[i] for i in pick])
        sample = {k: v[idx] for k, v in p.items() if isinstance(v, np.ndarray) and v.shape[:1] == episode.shape}
        sample["episode"] = np.repeat(np.arange(pick.size), [slices[i].size for i in pick])
        for k, v in metrics_from_predictions(sample, static_class).items():
            if k != "frames":
                draws.setdefault(k, []).append(float(v))
    tail = 50 * (1 - level)
    return {
        k: (float(np.nanpercentile(v, tail)), float(np.nanpercentile(v, 100 - tail)))
        for k, v in draws.items()
        if np.isfinite(v).any()
    }


def evaluate_model(model: DRPModel, ds: Dataset, split: str) -> dict[str, float]:
    return metrics_from_predictions(predict_split(model, ds, split), model.cfg.static_class)


def check_by_range(ds: Dataset, split: str, episode_ids: list[str] | None = None) -> None:
    """One line, before anything is predicted, where `by_range` has no true root to bin frames by."""
    if not has_roots(ds, episode_ids or ds.episodes(split)):
        raise MmhriError(f"{ds.root}: --by-range bins frames by the person's true root; split {split} has none")


def check_by_subject(ds: Dataset, split: str, episode_ids: list[str] | None = None) -> None:
    """One line, before anything is predicted, where an episode records no person for `by_subject`."""
    missing = [ep for ep in episode_ids or ds.episodes(split) if not ds.meta(ep).get("subject")]
    if missing:
        raise MmhriError(
            f"{ds.root}: --by-subject needs each episode's person in the manifest; "
            f"{missing[0]} of split {split} has none"
        )


def evaluate_checkpoint(
    checkpoint: str | Path,
    ds: Dataset,
    split: str,
    episode_ids: list[str] | None = None,
    on_episode: Callable[[], None] | None = None,
    resamples: int = 0,
    confirm_rule: ConfirmRule | None = None,
    by_range: bool = False,
    by_subject: bool = False,
) -> tuple[dict, np.ndarray, dict]:
    """Any checkpoint `mmhri train` writes (a DRP model or a window classifier) on a split:
    (metrics, confusion [true class, predicted class] in frames, the checkpoint's metadata).
    With `resamples`, each metric's 95 % interval over episodes too (`episode_intervals`), as
    `<metric>_ci95` = [low, high], where the predictions keep their episodes.
    With `confirm_rule` (the stage tracker's) and a dataset frame rate, what the tracker makes of
    the served decisions too (`gesture_metrics`; no interval). With `by_range`, the classification
    in bins of the person's true ground range too (`metrics.by_ground_range`, as `by_ground_range`);
    with `by_subject`, per person (`metrics.per_subject`, as `by_subject`).
    Refuses other classes or another frame rate than the checkpoint was trained with."""
    from mmhri.perception import pt_agcn
    from mmhri.perception.checkpoint import check_dataset_fits, checkpoint_kind, load_checkpoint
    from mmhri.perception.window_methods import KIND as WINDOW_KIND
    from mmhri.perception.window_methods import load_window_method, predict_window_method

    if by_range:
        check_by_range(ds, split, episode_ids)
    if by_subject:
        check_by_subject(ds, split, episode_ids)
    kind = checkpoint_kind(checkpoint)
    window = kind == WINDOW_KIND
    if window:
        net, meta = load_window_method(checkpoint)
    elif kind == pt_agcn.KIND:
        model, net, meta = pt_agcn.load_pt_agcn(checkpoint)
    else:
        model, meta = load_checkpoint(checkpoint)
    check_dataset_fits(meta, ds)
    static = static_class(ds.classes)
    if window:  # a window classifier: the classification metrics only
        p = predict_window_method(net, meta, ds, split, episode_ids)
        m = metrics_from_predictions(p, static)
    elif kind == pt_agcn.KIND:  # the action from the predicted skeletons; the pose stage's errors
        p = pt_agcn.predict_pt_agcn(model, net, ds, split, episode_ids)
        m = metrics_from_predictions(p, static)
    else:
        static = model.cfg.static_class
        p = predict_split(model, ds, split, episode_ids, on_episode=on_episode)
        m = metrics_from_predictions(p, static)
    if "episode" in p:  # what an interval over episodes rests on
        m["episodes"] = len(np.unique(p["episode"]))
    if confirm_rule is not None and ds.frame_rate_hz:
        m.update(gesture_metrics(p, ds.classes, confirm_rule, ds.frame_rate_hz))
    ci = episode_intervals(p, static, resamples) if resamples and "episode" in p else {}
    result: dict = {**m, **{f"{k}_ci95": list(v) for k, v in ci.items()}}
    if by_range and "root_true" in p:
        result["by_ground_range"] = by_ground_range(p["true"], p["pred"], p["root_true"], static)
    if by_subject and "episode" in p:
        names = np.array([ds.meta(ep)["subject"] for ep in episode_ids or ds.episodes(split)])
        result["by_subject"] = per_subject(p["true"], p["pred"], names[p["episode"]], p["episode"], static)
    return result, confusion(p["true"], p["pred"], len(ds.classes)), meta
