"""Demonstrations recorded as a LeRobot v3.0 dataset: read back by LeRobot's layout (info, tasks,
episodes, data rows by index range, video segments by timestamp), what openpi's ALOHA config needs."""

import json
import subprocess
import sys

import numpy as np
import pytest

pytest.importorskip("av")
pytest.importorskip("pyarrow")


@pytest.fixture(scope="module")
def demos(tmp_path_factory):
    out = tmp_path_factory.mktemp("demos") / "ds"
    cmd = [sys.executable, "-m", "mmhri.cli", "demos", "record", "-o", str(out), "--scenes", "office"]
    res = subprocess.run([*cmd, "--episodes", "1", "--seed", "3"], capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, res.stderr
    return out, res.stderr


def test_recorded_demos_read_back_as_lerobot_v3(demos):
    import pyarrow.parquet as pq

    from mmhri.data.lerobot import LeRobotReader
    from mmhri.policy.protocol import IMAGE_KEYS
    from mmhri.robot.env import CONTROL_HZ

    root, log = demos
    assert "deliveries 1, retrievals 1" in log  # the expert completed the task it demonstrates
    r = LeRobotReader(root)
    info = r.info
    assert info["codebase_version"] == "v3.0" and info["fps"] == CONTROL_HZ and info["total_episodes"] == 1
    n = info["total_frames"]
    assert n == len(r.data) == int(r.episodes["length"].iloc[0]) > 200
    ep = r.episode(0)
    assert (ep["frame_index"].to_numpy() == np.arange(n)).all() and (ep["index"].to_numpy() == np.arange(n)).all()
    np.testing.assert_allclose(ep["timestamp"].to_numpy(), np.arange(n) / CONTROL_HZ, atol=1e-5)
    schema = pq.read_schema(root / "data/chunk-000/file-000.parquet")
    assert str(schema.field("observation.state").type) == "fixed_size_list<element: float>[14]"
    state, action = np.stack(ep["observation.state"].to_numpy()), np.stack(ep["action"].to_numpy())
    assert state.shape == action.shape == (n, 14) and np.isfinite(state).all()
    assert np.abs(np.diff(state, axis=0)).max() > 0.001  # the arms moved
    # the prompt of every frame is the instruction of that moment: deliver, then retrieve, pause when close
    texts = [r.task(int(i)) for i in ep["task_index"]]
    stages = ep["instruction.stage"].to_numpy()
    assert any(t.startswith("Pick up") for t in texts) and set(stages) >= {0, 1, 3}
    may_act = ep["instruction.may_act"].to_numpy().astype(bool)
    assert not may_act[stages == 4].any()  # a pause instruction never lets the robot act
    for key in IMAGE_KEYS:
        frames = r.video_frames(0, f"observation.images.{key}")
        assert frames.shape == (n, 224, 224, 3) and frames.std() > 10
    stats = json.loads((root / "meta/stats.json").read_text())
    assert stats["observation.state"]["count"] == [n] and len(stats["action"]["mean"]) == 14
    assert not any(p.name.startswith(".") for p in root.parent.iterdir())  # no partial directory left


def test_recorded_demos_have_what_openpi_aloha_finetuning_reads(demos):
    from mmhri.data.lerobot import LeRobotReader
    from mmhri.policy.openpi_finetune import ACTION_HORIZON, check_for_openpi

    r = LeRobotReader(demos[0])
    lengths = r.episodes["length"].astype(int).tolist()
    assert check_for_openpi(r.info, lengths, list(r.tasks.index)) == []
    broken = json.loads(json.dumps(r.info))
    del broken["features"]["observation.images.cam_left_wrist"]
    broken["features"]["action"]["shape"] = [7]
    problems = check_for_openpi(broken, [ACTION_HORIZON - 1], ["deliver"])
    assert len(problems) == 3 and "no feature observation.images.cam_left_wrist" in problems


def test_record_refuses_to_overwrite(demos, tmp_path):
    res = subprocess.run(
        [sys.executable, "-m", "mmhri.cli", "demos", "record", "-o", str(demos[0]), "--episodes", "1"],
        capture_output=True,
        text=True,
    )
    assert res.returncode == 2 and "not an empty directory" in res.stderr


def test_a_recorded_dataset_becomes_policy_samples(demos):
    """What `mmhri policy train` learns from: every k-th frame's cameras (pooled), state, prompt,
    and the chunk of the next 20 actions of its episode."""
    from mmhri.data.lerobot import LeRobotReader
    from mmhri.policy.learned import pool_images
    from mmhri.policy.learned_train import demo_samples

    root = demos[0]
    r = LeRobotReader(root)
    ep = r.episode(0)
    action = np.stack(list(ep["action"]))
    s = demo_samples(root, stride=5)
    n = len(ep)
    assert len(s) == (n + 4) // 5 and s.images.shape == (len(s), 3, 3, 56, 56) and s.chunk.shape == (len(s), 20, 14)
    i = 7  # frame 35
    np.testing.assert_array_equal(s.chunk[i], action[35:55])
    np.testing.assert_array_equal(s.state[i], np.stack(list(ep["observation.state"]))[35])
    assert s.prompts[s.prompt_index[i]] == r.task(int(ep["task_index"].iloc[35]))
    high = r.video_frames(0, "observation.images.cam_high")[35]
    np.testing.assert_array_equal(s.images[i, 0], pool_images(high.transpose(2, 0, 1), 4))
    np.testing.assert_array_equal(s.chunk[-1, -1], action[-1])  # the end of an episode holds its last action
