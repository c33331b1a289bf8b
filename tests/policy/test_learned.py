"""The learned visuomotor policy: what it sees, that it learns, that it is resumable, and what the
shipped one does in the closed loop (a delivery completed, pauses held)."""

import json
import subprocess
import sys

import numpy as np
import pytest
import torch

from mmhri.policy.learned import (
    SHIPPED,
    LearnedPolicy,
    LearnedPolicyConfig,
    load_policy_net,
    pool_images,
    tokens,
)
from mmhri.policy.learned_train import Samples, TrainOptions, chunks_of_episode, new_net, train, validation_loss
from mmhri.policy.protocol import IMAGE_KEYS, fake_observation

TINY = LearnedPolicyConfig(conv_width=8, keypoints=4, hidden=64, text_dim=16, text_buckets=256)
PROMPTS = ["Pick up the water bottle with the left arm.", "Stop all motion now and hold both arms still."]


def toy_samples(n: int = 384, seed: int = 0) -> Samples:
    """A bright square's column in the first camera and the prompt decide the target: move joint 0
    toward the square unless told to stop."""
    rng = np.random.default_rng(seed)
    images = np.zeros((n, 3, 3, 56, 56), np.uint8)
    col = rng.integers(4, 52, n)
    for i, c in enumerate(col):
        images[i, 0, :, 24:32, c - 4 : c + 4] = 250
    state = rng.normal(0, 0.3, (n, 14)).astype(np.float32)
    prompt = rng.integers(0, 2, n)
    chunk = np.repeat(state[:, None], 20, 1)
    go = prompt == 0
    chunk[go, :, 0] += ((col[go] - 28) / 28.0)[:, None] * np.linspace(0.05, 1.0, 20)[None]
    return Samples(images, state, prompt, PROMPTS, chunk.astype(np.float32), np.arange(n) // 16)


def test_tokens_are_stable_and_separate_sides_and_stages():
    assert tokens("Push the box to the left side.", 4096) == tokens("push the box to the LEFT side .", 4096)
    left, right = set(tokens("to the left side", 4096)), set(tokens("to the right side", 4096))
    assert left != right and all(1 <= t < 4096 for t in left | right)
    # the ids are CRC32-based, not Python's salted hash: the same in another process
    code = "from mmhri.policy.learned import tokens; print(tokens('Stop all motion now', 4096))"
    other = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert other.strip() == str(tokens("Stop all motion now", 4096))


def test_pool_images_is_an_area_mean():
    img = np.arange(2 * 3 * 8 * 8, dtype=np.uint8).reshape(2, 3, 8, 8)
    out = pool_images(img, 4)
    assert out.shape == (2, 3, 2, 2) and out.dtype == np.uint8
    assert out[1, 2, 1, 0] == np.round(img[1, 2, 4:8, 0:4].astype(float).mean())


def test_chunks_of_an_episode_are_the_next_actions_then_the_last_held():
    a = np.arange(5 * 14, dtype=np.float32).reshape(5, 14)
    c = chunks_of_episode(a, 3)
    assert c.shape == (5, 3, 14)
    np.testing.assert_array_equal(c[1], a[1:4])
    np.testing.assert_array_equal(c[4], np.repeat(a[4:5], 3, 0))


def test_a_tiny_training_run_lowers_the_held_out_loss_and_resumes_exactly(tmp_path):
    s = toy_samples()
    torch.manual_seed(0)
    net = new_net(s, TINY)
    rows = np.flatnonzero(np.isin(s.episode, [0, 1, 2]))
    before = validation_loss(net, s, rows)
    opts = TrainOptions(epochs=12, lr=3e-3, batch=16, seed=0, val_share=0.2)
    hist = train(net, s, tmp_path / "full", opts)["history"]
    assert len(hist) == 12 and hist[-1]["val_loss"] < 0.5 * before
    # it learnt what the image and the prompt say: the last step's joint-0 target follows the square
    # when told to go, and stays put when told to stop (held-out episodes)
    net.eval()
    with torch.no_grad():
        from mmhri.policy.learned_train import _batch

        images, state, ids, offsets, _ = _batch(net, s, rows, None)
        move = (net.actions(state, net(images, state, ids, offsets)) - state[:, None])[:, -1, 0].numpy()
    want = (s.chunk[rows] - s.state[rows][:, None])[:, -1, 0]
    go = s.prompt_index[rows] == 0
    assert np.corrcoef(move[go], want[go])[0, 1] > 0.8
    assert np.abs(move[~go]).mean() < 0.3 * np.abs(want[go]).mean()
    # interrupted after 2 epochs and resumed: the same weights as the uninterrupted run
    torch.manual_seed(0)
    train(new_net(s, TINY), s, tmp_path / "resumed", opts, until_epoch=3)
    resumed = new_net(s, TINY)  # its own initial weights: the resumed state replaces them
    train(resumed, s, tmp_path / "resumed", opts, resume=True)
    for (k, a), b in zip(net.state_dict().items(), resumed.state_dict().values(), strict=True):
        assert torch.allclose(a, b, atol=1e-6), k
    # the checkpoint loads back as the network that was trained
    loaded, meta = load_policy_net(tmp_path / "full")
    assert meta["kind"] == "learned_policy" and len(meta["history"]) == 12
    for a, b in zip(net.state_dict().values(), loaded.state_dict().values(), strict=True):
        assert torch.equal(a, b)


def test_the_policy_reads_only_cameras_state_and_prompt():
    policy = LearnedPolicy()
    obs = fake_observation(PROMPTS[0])
    obs["state"] = np.linspace(-0.5, 0.5, 14).astype(np.float32)
    plain = policy.infer(obs)["actions"]
    assert plain.shape == (20, 14) and plain.dtype == np.float32 and np.isfinite(plain).all()
    # privileged or structured keys change nothing: it never reads them
    rich = {**obs, "task": np.ones(8, np.float32), "instruction": {"stage": "pause", "may_act": False}}
    np.testing.assert_array_equal(policy.infer(rich)["actions"], plain)
    # what it does read matters: another prompt or another image gives another chunk
    other = policy.infer({**obs, "prompt": PROMPTS[1]})["actions"]
    assert np.abs(other - plain).max() > 1e-4
    images = {k: v.copy() for k, v in obs["images"].items()}
    images[IMAGE_KEYS[0]][:, 100:124, 100:124] = 200
    assert np.abs(policy.infer({**obs, "images": images})["actions"] - plain).max() > 1e-5
    with pytest.raises(Exception, match="needs observation"):
        policy.infer({"state": obs["state"], "prompt": PROMPTS[0]})


def test_trials_give_a_learned_policy_no_oracle():
    """The request a non-expert policy gets in the closed loop: cameras, state, prompt — no 'task'."""
    from mmhri.robot.trials import run_trial

    seen: list[set] = []

    class Spy:
        def reset(self):
            pass

        def infer(self, obs):
            seen.append(set(obs))
            assert obs["images"]["cam_high"].shape == (3, 224, 224)
            return {"actions": np.repeat(np.asarray(obs["state"], np.float32)[None], 20, 0)}

    log = run_trial("office", "gt", 5, policy=Spy())
    assert seen and all("task" not in keys and {"images", "state", "prompt"} <= keys for keys in seen)
    assert log.delivered_side is None  # a policy that holds still delivers nothing


@pytest.mark.slow
def test_the_shipped_policy_delivers_retrieves_and_pauses_in_simulation():
    from mmhri.reasoning.stage import TrackerConfig
    from mmhri.robot.table2 import trial_specs
    from mmhri.robot.trials import STILL_RADPS, run_trial_spec, score

    assert (SHIPPED / "model.safetensors").is_file()
    torch.set_num_threads(1)
    spec = trial_specs("office-curtain", 2, 7)[1]  # a person who steps close mid-delivery
    log = run_trial_spec(spec, "gt", policy=LearnedPolicy())
    sc = score(log, TrackerConfig())
    assert log.delivered_side == log.side and log.retrieved
    assert sc["Collision Avoidance"][1] is True  # paused while the person was close: arms still
    stage = np.asarray(log.stage)
    speed = np.asarray(log.joint_speed_radps)
    held = np.flatnonzero(stage[:-1] == "pause") + 1  # the frame after a pause instruction arrived
    assert held.size and speed[held].max() < STILL_RADPS


def test_policy_train_rejects_bad_input(tmp_path):
    cmd = [sys.executable, "-m", "mmhri.cli", "policy", "train", "--data", str(tmp_path), "-o", str(tmp_path / "o")]
    res = subprocess.run(cmd, capture_output=True, text=True)
    assert res.returncode == 2 and "not a LeRobot dataset" in res.stderr
    res = subprocess.run(
        [sys.executable, "-m", "mmhri.cli", "trials", "--policy", f"learned:{tmp_path}", "--episodes", "1"],
        capture_output=True,
        text=True,
    )
    assert res.returncode == 2 and "learned_policy checkpoint" in res.stderr
    assert json.loads((SHIPPED / "config.json").read_text())["kind"] == "learned_policy"
