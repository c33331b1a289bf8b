"""Episode bootstrap intervals of the evaluation metrics (`evaluate.episode_intervals`)."""

import numpy as np

from mmhri.perception.evaluate import episode_intervals, metrics_from_predictions

FRAMES = 20  # per episode
JOINTS = 8


def predictions(correct_per_episode: list[float], seed: int = 0, root_error_m: float = 0.1) -> dict[str, np.ndarray]:
    """Episodes of `FRAMES` frames, alternating static and azimuth wave halves; in episode e the
    first `correct_per_episode[e]` share of the frames is classified right, the rest wrong. Roots
    `root_error_m` off along x; poses exact."""
    rng = np.random.default_rng(seed)
    true, pred, episode = [], [], []
    for e, share in enumerate(correct_per_episode):
        t = np.repeat([0, 1], FRAMES // 2)
        ok = np.arange(FRAMES) < round(share * FRAMES)
        true.append(t)
        pred.append(np.where(ok, t, 1 - t))
        episode.append(np.full(FRAMES, e))
    n = FRAMES * len(correct_per_episode)
    root_true = rng.normal(size=(n, 3))
    pose = rng.normal(size=(n, JOINTS, 3))
    return {
        "true": np.concatenate(true),
        "pred": np.concatenate(pred),
        "episode": np.concatenate(episode),
        "root_true": root_true,
        "root_pred": root_true + [root_error_m, 0.0, 0.0],
        "pose_true": pose,
        "pose_pred": pose.copy(),
    }


def test_identical_episodes_give_a_point_interval_at_the_value():
    p = predictions([0.75] * 6)
    m = metrics_from_predictions(p, 0)
    ci = episode_intervals(p, 0, resamples=200)
    for k in ("ACC", "FPR", "recall_1", "TE_cm", "MPJPE_cm"):
        assert ci[k][0] == ci[k][1] == m[k], k
    assert m["TE_cm"] == 10.0 and m["MPJPE_cm"] == 0.0


def test_episodes_not_frames_are_resampled():
    """Half the episodes all right, half all wrong: ACC 0.5, and its interval is wide (resampling
    frames would give ±0.08 over these 160 frames; episodes, ±0.35)."""
    p = predictions([1.0, 0.0] * 4)
    ci = episode_intervals(p, 0, resamples=1000)
    lo, hi = ci["ACC"]
    assert lo <= 0.5 <= hi
    assert lo < 0.25 and hi > 0.75
    assert ci == episode_intervals(p, 0, resamples=1000)  # seeded


def test_the_interval_narrows_with_more_episodes():
    few = episode_intervals(predictions([1.0, 0.5, 0.0, 0.75]), 0, resamples=500)["ACC"]
    many = episode_intervals(predictions([1.0, 0.5, 0.0, 0.75] * 9), 0, resamples=500)["ACC"]
    assert many[1] - many[0] < 0.6 * (few[1] - few[0])


def test_a_repeated_episode_is_a_new_one_for_the_jitter():
    """One episode drawn many times over: a jitter counted across the seam between two copies
    would differ from the episode's own."""
    p = predictions([0.5])
    p["pose_pred"] = p["pose_pred"] + np.linspace(0, 0.05, FRAMES)[:, None, None]  # a drift: jitter > 0
    m = metrics_from_predictions(p, 0)
    lo, hi = episode_intervals(p, 0, resamples=50)["jitter_cm"]
    assert m["jitter_cm"] > 0 and lo == hi == m["jitter_cm"]


def test_a_class_some_draws_lack_is_scored_over_the_draws_that_hold_it():
    p = predictions([0.5, 1.0, 0.0, 0.5])
    radial = (p["episode"] == 0) & (p["true"] == 1)  # episode 0's wave frames become radial waves
    p["true"] = np.where(radial, 2, p["true"])
    p["pred"] = np.where(radial, 2, p["pred"])  # all classified right
    m = metrics_from_predictions(p, 0)
    ci = episode_intervals(p, 0, resamples=300)
    assert m["recall_2"] == 1.0 and ci["recall_2"] == (1.0, 1.0)
    assert ci["ACC"][0] < m["ACC"] < ci["ACC"][1]
