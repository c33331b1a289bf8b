import numpy as np
import pytest

from mmhri.perception.state import HumanState
from mmhri.reasoning.htr import HumanAwareReasoner
from mmhri.reasoning.instruction import receiving_side
from mmhri.reasoning.vocabulary import UnknownObject, find_object


def state(action=0, x=0.5, y=2.0, valid=True, p=0.95, hand_x=None, reason="", sigma=float("nan"), quality=1.0):
    joints = np.zeros((8, 3))
    joints[:, 0] = x
    joints[:, 1] = y
    if hand_x is not None:
        joints[7] = [hand_x, y, 0.6]  # right wrist raised
    p_action = np.full(3, 0.05)
    if action:
        p_action[action - 1] = 0.9
    return HumanState(
        0.0,
        p if action else 0.05,
        p_action,
        np.array([x, y, -0.2]),
        joints,
        valid,
        50,
        reason,
        root_sigma_m=sigma,
        quality=quality,
    )


@pytest.mark.parametrize(
    "text,obj",
    [
        ("Bring me water", "water bottle"),
        ("Can I have the cup?", "cup"),
        ("I'd like a glass, please", "cup"),
        ("Could you pass my pills", "medicine"),
        ("hand me the TV remote", "remote"),
        ("Bring me the bottle of water", "water bottle"),
        ("get me some cookies", "snack"),
    ],
)
def test_objects_and_synonyms(text, obj):
    assert find_object(text) == obj


@pytest.mark.parametrize(
    "text,msg",
    [("Bring me a hammer", "I don't know which object"), ("Bring me the cup and the book", "several objects")],
)
def test_unknown_or_ambiguous_objects_are_a_clear_message(text, msg):
    with pytest.raises(UnknownObject, match=msg):
        find_object(text)


def run(reasoner, states, t0=0.0, dt=0.1, events=None):
    out = []
    for k, s in enumerate(states):
        ev = (events or {}).get(k)
        out.append(reasoner.step(s, t0 + k * dt, ev))
    return out


def test_full_task_deliver_wait_retrieve():
    r = HumanAwareReasoner()
    r.set_task("Bring me water")
    seq = [state(0)] * 5 + [state(1)] * 8 + [state(0)] * 5 + [state(2)] * 8 + [state(0)] * 3
    ins = run(r, seq, events={18: "delivered", 28: "retrieved"})
    stages = [i.stage for i in ins]
    assert stages[0] == "pause"  # nothing trusted before two valid frames
    assert "deliver" in stages and stages.index("deliver") >= 5 + 3  # needs 4 of 6 frames of waving
    d = ins[stages.index("deliver")]
    assert (
        d.may_act
        and d.side == "right"
        and "right arm" in d.text
        and "water bottle" in d.text
        and "delivery box" in d.text
    )
    assert stages[18] == "wait" and not ins[18].may_act
    assert "retrieve" in stages[19:] and ins[stages.index("retrieve")].may_act
    assert stages[-1] == "idle"


def test_single_spurious_frames_never_trigger():
    r = HumanAwareReasoner()
    r.set_task("Can I have the cup?")
    seq = [
        state(0),
        state(0),
        state(1),
        state(0),
        state(0),
        state(2),
        state(0),
        state(3),
        state(1),
        state(0),
        state(0),
        state(1),
        state(0),
    ] * 3
    assert all(i.stage == "idle" or i.stage == "pause" for i in run(r, seq))


def test_missing_frames_and_invalid_states_pause_then_resume():
    r = HumanAwareReasoner()
    r.set_task("Bring me water")
    run(r, [state(0)] * 3 + [state(1)] * 6)
    assert r.tracker.stage == "deliver"
    # frames stop: within 0.35 s nothing changes, after that pause
    assert r.step(None, 0.9 + 0.2).stage == "deliver"
    p = r.step(None, 0.9 + 0.6)
    assert p.stage == "pause" and not p.may_act and "no radar frames" in p.text
    bad = r.step(state(0, valid=False, reason="no radar points in the last 4 frames"), 1.6)
    assert bad.stage == "pause" and "invalid human state" in bad.text
    back = run(r, [state(0)] * 25, t0=1.7)  # the radar came back at 1.6 s after a 0.7 s gap: 2 s of warm-up
    t = 1.7 + 0.1 * np.arange(25)
    assert all(i.stage == "pause" for i, tk in zip(back, t, strict=False) if tk < 3.55) and all(
        "warming up" in i.text for i in back[1:18]
    )
    assert all(i.stage == "deliver" for i, tk in zip(back, t, strict=False) if tk > 3.65)
    r2 = HumanAwareReasoner()
    r2.set_task("Bring me water")
    run(r2, [state(0)] * 3 + [state(1)] * 6)
    bad = r2.step(
        state(0, valid=False, reason="no radar points in the last 4 frames"), 1.0
    )  # no gap, one invalid state
    back = run(r2, [state(0)] * 2, t0=1.1)
    assert bad.stage == "pause" and back[0].stage == "pause" and back[1].stage == "deliver"  # two valid frames in a row


def test_person_approaching_mid_delivery_pauses_with_hysteresis():
    r = HumanAwareReasoner()
    r.set_task("Bring me water")
    run(r, [state(0)] * 3 + [state(1)] * 6)
    close = run(r, [state(0, x=0.1, y=0.6)] * 3, t0=1.0)
    assert close[0].stage == "deliver" and close[1].stage == "pause"  # two close frames to enter
    assert "inside the 1.20 m safety distance" in close[1].text and not close[1].safe
    # just beyond the distance (inside the margin) keeps the pause; 5 frames well beyond resume
    hover = run(r, [state(0, x=0.1, y=1.27)] * 6, t0=1.3)
    assert all(i.stage == "pause" for i in hover)
    away = run(r, [state(0, x=0.1, y=1.9)] * 5, t0=2.0)
    assert [i.stage for i in away] == ["pause"] * 4 + ["deliver"]


def test_receiving_side_and_locking():
    assert receiving_side(state(0, x=0.6)) == "right" and receiving_side(state(0, x=-0.6)) == "left"
    assert receiving_side(state(0, x=0.05, hand_x=-0.3)) == "left"  # near the centre: the raised hand
    r = HumanAwareReasoner()
    r.set_task("Bring me water")
    run(r, [state(0, x=-0.7)] * 3 + [state(1, x=-0.7)] * 6)
    moved = r.step(state(0, x=0.7), 1.0)
    assert moved.side == "left"  # locked when the delivery started


def test_no_task_means_no_delivery():
    r = HumanAwareReasoner()
    ins = run(r, [state(0)] * 3 + [state(1)] * 8)
    assert all(i.stage in ("idle", "pause") for i in ins) and not any(i.may_act for i in ins)


def _delivering() -> HumanAwareReasoner:
    r = HumanAwareReasoner()
    r.set_task("Bring me water")
    assert run(r, [state(0)] * 3 + [state(1)] * 6)[-1].stage == "deliver"
    return r


def test_an_unsure_root_counts_as_closer():
    r = _delivering()
    sure = run(r, [state(0, y=1.6, sigma=0.05)] * 3, t0=1.0)
    assert all(i.stage == "deliver" for i in sure)
    unsure = run(r, [state(0, y=1.6, sigma=0.5)] * 3, t0=1.3)  # 1.6 − 1.0 × 0.5 = 1.1 m < 1.2 m
    assert [i.stage for i in unsure] == ["deliver", "pause", "pause"] and "σ-adjusted" in unsure[-1].text


def test_a_non_finite_root_pauses():
    r = _delivering()
    ins = run(r, [state(0, x=float("nan"), y=float("nan"))] * 3, t0=1.0)
    assert ins[-1].stage == "pause" and not ins[-1].may_act


def test_partial_frames_below_the_quality_threshold_pause():
    r = _delivering()
    assert all(i.stage == "deliver" for i in run(r, [state(0, quality=0.99)] * 3, t0=1.0))  # 1 % lost: act
    low = run(r, [state(0, quality=0.6)] * 2, t0=1.3)
    assert all(i.stage == "pause" for i in low) and "60 % of the radar frame received" in low[-1].text
    back = run(r, [state(0, quality=1.0)] * 2, t0=1.5)
    assert [i.stage for i in back] == ["pause", "deliver"]  # two good frames in a row before acting again


def test_tracker_config_is_validated():
    from mmhri.reasoning.stage import TrackerConfig

    with pytest.raises(ValueError, match="confirm_k"):
        TrackerConfig(confirm_k=7, confirm_n=6)
    with pytest.raises(ValueError, match="safety_distance_m"):
        TrackerConfig(safety_distance_m=-1)


def test_the_evaluations_gesture_confirmations_count_as_the_stage_tracker_does():
    """`metrics.confirmed_frames` (what `mmhri evaluate` reports as confirmed waves) equals the
    stage tracker's own `confirmed` frame by frame, over sessions of random decisions and p_active
    (the radial wave: in the idle stage the tracker counts it but never acts on it, so nothing
    clears its window)."""
    from mmhri.labels import RADIAL_WAVE
    from mmhri.perception.metrics import ConfirmRule, confirmed_frames
    from mmhri.reasoning.stage import StageTracker, TrackerConfig

    cfg = TrackerConfig()
    rule = ConfirmRule(cfg.confirm_k, cfg.confirm_n, cfg.min_p_active)
    rng = np.random.default_rng(3)
    episode = np.repeat(np.arange(4), [40, 25, 60, 3])
    pred = rng.choice([0, RADIAL_WAVE, RADIAL_WAVE, 3], episode.size)
    p_active = np.where(pred > 0, rng.uniform(0.4, 1.0, episode.size), 0.1)
    ours = confirmed_frames(pred, p_active, episode, RADIAL_WAVE, rule)
    theirs = []
    for e in np.unique(episode):
        tracker = StageTracker(cfg)  # a new session per episode
        for i, f in enumerate(np.flatnonzero(episode == e)):
            s = state(int(pred[f]), y=3.0, p=float(p_active[f]))
            tracker.update(s, 0.1 * i)
            theirs.append(tracker.confirmed(RADIAL_WAVE))
    assert ours.any() and not ours.all()
    np.testing.assert_array_equal(ours, np.array(theirs))
