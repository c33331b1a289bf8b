"""The delivery environment, the scripted policy, and trial scoring."""

import gymnasium as gym
import numpy as np
import pytest

from mmhri.embodiment import ARMS, HOME, RobotArms, arm_base_m, arm_slice, solve_ik, tool_m
from mmhri.robot.env import DeliveryEnv
from mmhri.robot.scripted_expert import ScriptedDeliveryPolicy
from mmhri.robot.trials import SUBTASKS, TrialLog, run_trial, score, table


@pytest.mark.parametrize("target", [[0.1, 0.5, 0.8], [-0.1, 0.45, 0.85], [0.0, 0.6, 0.95]])
def test_ik_places_the_tool_where_asked(target):
    arms, radar = RobotArms(), np.array([0.0, 0.0, 1.1])
    for arm in ARMS:
        q = HOME[arm_slice(arm)].copy()
        q[:3] = solve_ik(arms, radar, arm, np.array(target))
        assert np.linalg.norm(tool_m(arms, radar, arm, q) - target) < 1e-6


def test_ik_out_of_reach_stretches_toward_the_target():
    arms, radar = RobotArms(), np.array([0.0, 0.0, 1.1])
    q = HOME[arm_slice("left")].copy()
    q[:3] = solve_ik(arms, radar, "left", np.array([0.6, 0.6, 0.8]))

    reach = arms.link_lengths_m[0] + arms.link_lengths_m[1] + arms.link_lengths_m[2]
    assert abs(np.linalg.norm(tool_m(arms, radar, "left", q) - arm_base_m(arms, radar, "left")) - reach) < 2e-3


def test_env_follows_the_gymnasium_api():
    env = DeliveryEnv("office", render_radar=False, approach=False)
    obs, info = env.reset(seed=3)
    assert env.observation_space.contains(obs) and info["side"] in ("left", "right")
    obs, _, term, trunc, info = env.step(env.action_space.sample())
    assert env.observation_space.contains(obs) and not term and not trunc
    images = env.images()
    assert set(images) == {"cam_high", "cam_left_wrist", "cam_right_wrist"}
    assert all(im.shape == (3, 224, 224) and im.dtype == np.uint8 for im in images.values())
    assert env.render().shape == (224, 224, 3)
    with pytest.raises(ValueError):
        env.step(np.full(14, np.nan))
    assert isinstance(env, gym.Env)


def test_radar_frames_arrive_every_fifth_step_with_the_arms_moving():
    env = DeliveryEnv("office", render_radar=True, approach=False)
    env.reset(seed=0)
    frames = []
    target = HOME.copy()
    target[arm_slice("right")][:3] += [0.5, 0.3, -0.4]
    for _ in range(10):
        _, _, _, _, info = env.step(target)
        if "radar_frame" in info:
            frames.append(info["radar_frame"])
    assert len(frames) == 2 and frames[0].shape == env.radar_cfg.frame_shape
    assert not np.allclose(env._arm_joints(0.0), env._arm_joints(0.18))  # the simulator sees the actual motion


def test_scripted_policy_delivers_and_retrieves_with_true_states():
    for seed in (0, 1):
        log = run_trial("office-curtain", "gt", seed, approach=seed == 0)
        s = score(log)
        assert log.grasp_arm == log.side and log.delivered_side == log.side and log.retrieved
        assert all(s[k] == (True, True) for k in SUBTASKS[:3])
        if seed == 0:
            assert s[SUBTASKS[3]] == (True, True)
            close = np.asarray(log.true_distance_m) < 1.2
            assert close.sum() >= 10 and (np.asarray(log.stage)[close][10:] == "pause").all()


def test_rgb_reference_never_acts_behind_the_curtain():
    log = run_trial("office-curtain", "rgb", 1, approach=False)
    assert set(log.stage) == {"pause"} and log.grasp_arm is None and log.trigger_s is None
    assert score(log)[SUBTASKS[0]] == (False, False)


def synthetic_log(**kw):
    t = np.arange(300) * 0.1
    log = TrialLog("radar", "left", True, (2.0, 4.5), (20.0, 22.5))
    log.t_s = list(t)
    log.stage = ["idle"] * 300
    log.task_stage = ["idle"] * 300
    log.true_distance_m = [2.5] * 300
    log.joint_speed_radps = [0.3] * 300
    for k, v in kw.items():
        setattr(log, k, v)
    return log


def test_scores_follow_their_definitions():
    early = synthetic_log(trigger_s=1.0, side_locked="left", grasp_arm="left")
    assert score(early)[SUBTASKS[0]] == (False, True)  # triggered before the greeting
    wrong = synthetic_log(trigger_s=3.0, side_locked="right", grasp_arm="right")
    assert score(wrong)[SUBTASKS[0]] == (False, False)
    good = synthetic_log(
        trigger_s=3.0, side_locked="left", grasp_arm="left", retrieve_s=21.0, retrieved=True, delivered_side="left"
    )
    s = score(good)
    assert s[SUBTASKS[0]] == (True, True) and s[SUBTASKS[2]] == (True, True) and s[SUBTASKS[1]] == (True, True)
    dist = [2.5] * 100 + [1.0] * 40 + [2.5] * 160
    stage = ["idle"] * 105 + ["pause"] * 35 + ["idle"] * 160
    speed = [0.3] * 110 + [0.0] * 30 + [0.3] * 160
    busy = ["deliver"] * 300
    ok = synthetic_log(true_distance_m=dist, stage=stage, joint_speed_radps=speed, task_stage=busy)
    assert score(ok)[SUBTASKS[3]] == (True, True)
    late = synthetic_log(true_distance_m=dist, stage=["idle"] * 125 + ["pause"] * 15 + ["idle"] * 160, task_stage=busy)
    assert score(late)[SUBTASKS[3]] == (False, False)
    idle = synthetic_log(true_distance_m=dist, stage=["idle"] * 300, joint_speed_radps=[0.0] * 300)
    assert score(idle)[SUBTASKS[3]] == (None, None)  # nothing would have moved: does not count
    tab = table({"radar": [score(good), score(early)], "gt": [score(good)]})
    assert tab[SUBTASKS[0]]["radar"]["PA"] == 50.0 and tab[SUBTASKS[0]]["MA"] == 100.0
    assert tab[SUBTASKS[3]]["radar"]["PA"] is None  # no trial stepped close


def test_scripted_policy_holds_still_when_it_may_not_act():
    env = DeliveryEnv("office", render_radar=False, approach=False)
    obs, _ = env.reset(seed=0)
    pol = ScriptedDeliveryPolicy.for_env(env)
    for ins in (
        {"stage": "pause", "may_act": False},
        {"stage": "deliver", "side": "left", "may_act": False},
        {"stage": "wait", "may_act": False},
    ):
        a = pol.infer({"state": obs["state"], "task": obs["task"], "instruction": ins})["actions"]
        assert a.shape == (20, 14) and np.allclose(a, obs["state"])
    a = pol.infer(
        {
            "state": obs["state"],
            "task": obs["task"],
            "instruction": {"stage": "deliver", "side": "left", "may_act": True},
        }
    )["actions"]
    assert not np.allclose(a[:, arm_slice("left")], obs["state"][arm_slice("left")]) and np.allclose(
        a[:, arm_slice("right")], obs["state"][arm_slice("right")]
    )


def test_the_table_oracle_round_trips_its_vector_and_refuses_a_bad_one():
    import pytest

    from mmhri.robot.task import TableOracle

    o = TableOracle(np.array([0.1, 0.5, 0.8]), np.array([0.0, 0.45]), False, "object", None)
    back = TableOracle.from_vector(o.to_vector())
    assert back.holds("left") == "object" and back.holds("right") is None and not back.in_box
    np.testing.assert_allclose(back.object_m, o.object_m, atol=1e-6)
    bad = o.to_vector()
    bad[7] = 3
    with pytest.raises(ValueError, match="holds codes"):
        TableOracle.from_vector(bad)


def test_cameras_draw_the_fixed_view_once_per_table_and_stay_exact():
    """`cam_high`'s table and zones are drawn once per layout and reused; every image equals a full
    redraw, across layouts, and the video frames carry the same pixels as the policy's."""
    from mmhri.robot import cameras

    for scene in ("office", "ward-curtain", "office"):  # a table, another, the first again (from the cache)
        env = DeliveryEnv(scene, render_radar=False, approach=False)
        env.reset(seed=0)
        env.step(HOME)
        policy, video = env.images(), env.images(video=True)
        tools = env.tools()
        full = cameras._Canvas(np.array([0.0, env.table_xy[1]]), (1.6, 0.9))
        cameras._draw_static(full, env.task, env.table_xy, env.table_size)
        cameras._draw_moving(full, env.task, tools)
        np.testing.assert_array_equal(policy["cam_high"], full.chw())
        for k in policy:
            np.testing.assert_array_equal(video[k][..., :3], policy[k].transpose(1, 2, 0))
        assert len(np.unique(policy["cam_high"].reshape(3, -1), axis=1).T) >= 5  # floor, table, zones, box, object
