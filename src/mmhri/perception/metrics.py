"""Metrics of the human state (definitions in docs/metrics.md).

Inputs per frame: true and predicted class (4 classes, 0 = static), and optionally true and
predicted root [F, 3] and root-normalised pose [F, J, 3] in metres, and the episode each frame
belongs to (frame-to-frame quantities never cross episodes).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from mmhri.errors import MmhriError


def classification(true: np.ndarray, pred: np.ndarray, static_class: int | None = 0) -> dict[str, float]:
    true, pred = np.asarray(true), np.asarray(pred)
    out = {"ACC": float((true == pred).mean()) if true.size else float("nan")}
    for k in np.unique(true):  # per-class recall, keyed by class index
        out[f"recall_{int(k)}"] = float((pred[true == k] == k).mean())
    if static_class is None:
        return out
    t_static, p_static = true == static_class, pred == static_class
    out["FPR"] = float((~p_static[t_static]).mean()) if t_static.any() else float("nan")
    tp = float((t_static & p_static).sum())
    precision = tp / max(p_static.sum(), 1)
    recall = tp / max(t_static.sum(), 1)
    out["Static-F1"] = 2 * precision * recall / (precision + recall) if precision + recall > 0 else 0.0
    return out


BOUNDARY_COLLAR_FRAMES = 2  # 200 ms at 10 frames/s: the collar of sound-event detection's evaluation


def boundary_collar(true: np.ndarray, episode: np.ndarray, frames: int = BOUNDARY_COLLAR_FRAMES) -> np.ndarray:
    """Frames near a label change [F] bool: the `frames` last frames before each change of the
    true class within an episode and the `frames` first after it. The `_collar` metrics leave them
    out: where an action starts or ends is a matter of a frame or two (when does a lifted hand
    become a wave?), and a causal model sees the motion leave its window late."""
    true, episode = np.asarray(true), np.asarray(episode)
    change = np.flatnonzero((true[1:] != true[:-1]) & (episode[1:] == episode[:-1])) + 1  # first frame after
    near = np.zeros(true.size, bool)
    for offset in range(-frames, frames):
        i = change + offset
        inside = (i >= 0) & (i < true.size)
        i, c = i[inside], change[inside]
        near[i[episode[i] == episode[c]]] = True
    return near


class ConfirmRule(NamedTuple):
    """The stage tracker's rule for a gesture (`reasoning.stage.TrackerConfig`: the command line
    passes the served one): the gesture is the predicted class, with p_active >= `min_p_active`,
    in `k` of the last `n` frames."""

    k: int
    n: int
    min_p_active: float


def confirmed_frames(
    pred: np.ndarray, p_active: np.ndarray, episode: np.ndarray, gesture: int, rule: ConfirmRule
) -> np.ndarray:
    """Frames [F] bool at which `rule` confirms `gesture`, counting only the episode's own frames
    (the tracker starts afresh each session). Equals the tracker's own count, frame by frame (tested)."""
    pred, episode = np.asarray(pred), np.asarray(episode)
    votes = np.cumsum((pred == gesture) & (np.asarray(p_active) >= rule.min_p_active))
    frame = np.arange(pred.size)
    starts = np.flatnonzero(np.r_[True, episode[1:] != episode[:-1]])
    first = starts[np.searchsorted(starts, frame, side="right") - 1]
    before = np.maximum(frame - rule.n, first - 1)  # the last frame not in the window
    return votes - np.where(before >= 0, votes[np.maximum(before, 0)], 0) >= rule.k


def gesture_confirmations(
    true: np.ndarray,
    pred: np.ndarray,
    p_active: np.ndarray,
    episode: np.ndarray,
    gesture: int,
    rule: ConfirmRule,
    frame_rate_hz: float,
) -> dict[str, float]:
    """What the stage tracker's `rule` makes of a gesture: `confirmed`, the share of the gesture's
    true segments it confirms while they last; `confirm_s`, the median time from a segment's first
    frame to its confirmation; `false_per_min`, confirmations that begin outside the gesture's
    segments (and more than `BOUNDARY_COLLAR_FRAMES` after one ends) per minute of the other
    frames. What starts a delivery is a confirmed azimuth wave, not a frame."""
    true, episode = np.asarray(true), np.asarray(episode)
    confirmed = confirmed_frames(pred, p_active, episode, gesture, rule)
    new_run = np.r_[True, (true[1:] != true[:-1]) | (episode[1:] != episode[:-1])]
    run_start = np.flatnonzero(new_run)
    run_end = np.r_[run_start[1:], true.size]  # exclusive
    ours = true == gesture  # its frames, and the collar after each of its segments
    hits, delays_s = 0, []
    for a, b in zip(run_start, run_end, strict=True):
        if true[a] != gesture:
            continue
        tail = np.arange(b, min(b + BOUNDARY_COLLAR_FRAMES, true.size))
        ours[tail[episode[tail] == episode[a]]] = True
        on = np.flatnonzero(confirmed[a:b])
        if on.size:
            hits += 1
            delays_s.append(on[0] / frame_rate_hz)
    segments = int((true[run_start] == gesture).sum())
    rises = np.flatnonzero(confirmed & ~np.r_[False, confirmed[:-1] & (episode[1:] == episode[:-1])])
    other_min = float((true != gesture).sum()) / frame_rate_hz / 60
    return {
        "confirmed": hits / segments if segments else float("nan"),
        "confirm_s": float(np.median(delays_s)) if delays_s else float("nan"),
        "false_per_min": float((~ours[rises]).sum()) / other_min if other_min > 0 else float("nan"),
    }


# ground-range bins of `by_ground_range`: inside the served 1.2 m safety distance (the robot pauses
# whatever the person does), the bulk of a room, and the last half metre before the DSP's default
# 5.0 m range window ends
GROUND_RANGE_EDGES_M = (0.0, 1.2, 2.0, 3.0, 4.0, 4.5, np.inf)


def by_ground_range(
    true: np.ndarray,
    pred: np.ndarray,
    root_true_m: np.ndarray,
    static_class: int | None,
    edges_m: tuple[float, ...] = GROUND_RANGE_EDGES_M,
) -> list[dict[str, float]]:
    """`classification` of the frames in each bin of the person's true ground range (metres from
    the radar on the floor plane): rows with `lo_m`, `hi_m`, `frames`, `share`; bins without a frame left out."""
    true, pred = np.asarray(true), np.asarray(pred)
    ground_m = np.linalg.norm(np.asarray(root_true_m)[:, :2], axis=-1)
    rows = []
    for lo, hi in zip(edges_m[:-1], edges_m[1:], strict=True):
        m = (ground_m >= lo) & (ground_m < hi)
        if m.any():
            row = {"lo_m": float(lo), "hi_m": float(hi), "frames": int(m.sum()), "share": float(m.mean())}
            rows.append(row | classification(true[m], pred[m], static_class))
    return rows


def per_subject(
    true: np.ndarray, pred: np.ndarray, subject: np.ndarray, episode: np.ndarray, static_class: int | None
) -> list[dict]:
    """`classification` of each person's frames (`subject`: the person of each frame, as the
    dataset's manifest names them): rows with `subject`, `episodes`, `frames`, `share`, by name.
    A split's people are few (the paper's ten), so one person's habits can move a split's recall
    by points; this is where to see it."""
    true, pred, subject, episode = map(np.asarray, (true, pred, subject, episode))
    rows = []
    for name in sorted(set(subject.tolist())):
        m = subject == name
        row = {"subject": str(name), "episodes": len(np.unique(episode[m])), "frames": int(m.sum())}
        rows.append(row | {"share": float(m.mean())} | classification(true[m], pred[m], static_class))
    return rows


def pose_errors(root_true, root_pred, pose_true, pose_pred, episode: np.ndarray) -> dict[str, float]:
    """MPJPE and TE in cm; jitter in cm per frame (absolute joints = root + pose)."""
    mpjpe = np.linalg.norm(pose_pred - pose_true, axis=-1).mean() * 100
    te = np.linalg.norm(root_pred - root_true, axis=-1).mean() * 100
    joints_true = pose_true + root_true[:, None]
    joints_pred = pose_pred + root_pred[:, None]
    same = episode[1:] == episode[:-1]
    d_true = np.diff(joints_true, axis=0)[same]
    d_pred = np.diff(joints_pred, axis=0)[same]
    jitter = np.linalg.norm(d_pred - d_true, axis=-1).mean() * 100 if same.any() else float("nan")
    return {"MPJPE_cm": float(mpjpe), "TE_cm": float(te), "jitter_cm": float(jitter)}


# which way each metric of an evaluation improves, for choosing an epoch on a validation split
# (`mmhri train --keep-best`): a recall is `recall_<class index>`, a `_collar` metric goes as its own
HIGHER_IS_BETTER = ("ACC", "Static-F1", "root_within_2sigma")
LOWER_IS_BETTER = ("FPR", "MPJPE_cm", "TE_cm", "TE_net_cm", "jitter_cm")
POSE_METRICS = ("MPJPE_cm", "TE_cm", "TE_net_cm", "jitter_cm", "root_within_2sigma")  # need pose labels


def lower_is_better(metric: str) -> bool | None:
    """True / False for a metric that improves downwards / upwards; None for a name that is not one."""
    name = metric.removesuffix("_collar")
    if name in LOWER_IS_BETTER:
        return True
    if name in HIGHER_IS_BETTER or (name.startswith("recall_") and name[len("recall_") :].isdigit()):
        return False
    return None


def metric_direction(metric: str) -> bool:
    """`lower_is_better`, with one clear error for a name that is not a metric of an evaluation."""
    lower = lower_is_better(metric)
    if lower is None:
        raise MmhriError(
            f"--keep-best {metric}: not a metric of an evaluation (ACC, FPR, recall_<class index>, Static-F1, "
            f"{', '.join(POSE_METRICS)}, or one of them with _collar)"
        )
    return lower


def confusion(true: np.ndarray, pred: np.ndarray, n_classes: int) -> np.ndarray:
    m = np.zeros((n_classes, n_classes), np.int64)
    np.add.at(m, (np.asarray(true), np.asarray(pred)), 1)
    return m
