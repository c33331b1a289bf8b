"""The RGB reference of the trials: the shipped AGCN on noisy camera skeletons, never the true action."""

import dataclasses

import numpy as np

from mmhri.perception.rgb_reference import CameraReference
from mmhri.robot.env import DeliveryEnv


def test_the_camera_classifies_simulated_people_from_skeletons_not_from_the_true_label():
    env = DeliveryEnv("office", render_radar=False, approach=False, subject=("S09", 9))
    obs, _ = env.reset(seed=5)
    cam, rng = CameraReference(), np.random.default_rng(0)
    true, seen = [], []
    while env.t_s < 25.0:
        obs, _, terminated, truncated, info = env.step(obs["state"])  # the robot holds still
        if "truth" in info:
            truth = info["truth"]
            # the label the camera is handed is scrambled: only the skeleton can tell it the action
            lie = dataclasses.replace(truth, p_active=1.0 - truth.p_active, p_action=truth.p_action[::-1].copy())
            true.append(truth.action)
            seen.append(cam.step(lie, True, rng).action)
        if terminated or truncated:
            break
    true, seen = np.array(true), np.array(seen)
    assert len(true) > 150 and len(set(true)) >= 3  # the person greets, waves, asks
    assert (seen == true).mean() > 0.8  # measured 0.9+ on held-out subjects (docs/results.md)
    hidden = cam.step(truth, False, rng)
    assert not hidden.valid and "not visible" in hidden.reason


def test_cli_trains_an_rgb_reference_that_loads(tiny_dataset, tmp_path):
    import subprocess
    import sys

    from mmhri.perception.rgb_reference import load_rgb_reference

    out = tmp_path / "rgb"
    cmd = [sys.executable, "-m", "mmhri.cli", "train", "--data", str(tiny_dataset), "--split", "train"]
    cmd += ["-o", str(out), "--method", "rgb-agcn", "--epochs", "1", "--max-steps", "2", "--batch", "16"]
    res = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr
    net, meta = load_rgb_reference(out)
    assert meta["kind"] == "rgb-agcn" and meta["window_frames"] == 20 and meta["frames"] == 160
