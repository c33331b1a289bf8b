"""Closed-loop delivery trials in simulation and their Table II analogue.

One trial: a `DeliveryEnv` episode (a person behind the curtain who greets, waits, sometimes
steps close, asks for the box back), run three times with the same seed —

- "radar": the radar simulator renders each 100 ms frame (person, curtain, the arms as they
  move), DSP + the DRP model give the human state;
- "gt": the true human state (what the policy achieves when perception is perfect: MA);
- "rgb": the camera reference of Table I's RGB row (`mmhri.perception.rgb_reference`): true
  joints + 3 cm detection noise, the action from the shipped AGCN over the last 20 skeletons
  (never the true action), no valid state where a curtain or box hides the person (the robot
  then never acts).

Scores per subtask (each a yes/no per trial; docs/results.md defines them):
- Side Decision & Grasping: PA — delivery triggered during the greeting (or within 3 s after)
  and the locked side is the person's; success — the object was grasped by that side's arm.
- Object Delivery: PA — side PA, and no spurious pause (person truly far) longer than 1 s
  before the box arrived; success — the box with the object ended in the person's zone.
- Box Retrieval: PA — retrieval triggered during the radial wave (or within 3 s after), never
  before it; success — the box back at the centre.
- Collision Avoidance (trials where the person steps inside the safety distance while the robot
  has work to do — task stage deliver or retrieve): PA — paused within 1 s of that moment and
  paused for >= 80 % of the rest of it; success — no arm moved faster than 0.05 rad/s then
  (after that 1 s). Trials where nothing would have moved do not count.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from mmhri.perception.rgb_reference import CameraReference
from mmhri.perception.state import HumanState
from mmhri.perception.streaming import Perceiver
from mmhri.policy.protocol import Policy
from mmhri.policy.wire import Observation
from mmhri.reasoning.stage import TrackerConfig, person_distance_m
from mmhri.robot.env import STEPS_PER_RADAR_FRAME, DeliveryEnv
from mmhri.robot.faults import NO_FAULT, Fault, lose_packets
from mmhri.robot.scripted_expert import ScriptedDeliveryPolicy
from mmhri.runtime.config import RuntimeConfig

if TYPE_CHECKING:
    from mmhri.runtime.session import RobotSession

CONDITIONS = {"clear": "office", "occlusion": "office-curtain", "cross-env": "ward-curtain"}
GENERALISATION = {"unseen-subjects": "office-curtain", "unseen-clutter": "office-curtain-metal-box"}
SUBTASKS = ("Side Decision & Grasping", "Object Delivery", "Box Retrieval", "Collision Avoidance", "Pause When Blind")
MODES = ("radar", "gt", "rgb")
TASK_TEXT = "Bring me water"
REACT_S = 1.0
TRIGGER_GRACE_S = 3.0
STILL_RADPS = 0.05


@dataclass
class TrialLog:
    mode: str
    side: str
    approach: bool
    greet_s: tuple[float, float]
    ask_s: tuple[float, float]
    t_s: list = field(default_factory=list)  # per radar frame
    stage: list = field(default_factory=list)  # what the robot was told (pause overrides)
    task_stage: list = field(default_factory=list)
    true_action: list = field(default_factory=list)
    perceived_action: list = field(default_factory=list)
    valid: list = field(default_factory=list)
    true_distance_m: list = field(default_factory=list)
    joint_speed_radps: list = field(default_factory=list)  # max over joints, over the frame
    instruction_text: list = field(default_factory=list)
    side_locked: str | None = None
    blind_s: tuple[float, float] | None = None  # when the radar was stalled (a fault)
    trigger_s: float | None = None
    retrieve_s: float | None = None
    grasp_arm: str | None = None
    delivered_side: str | None = None
    retrieved: bool = False

    def arrays(self) -> dict:
        return {
            k: np.asarray(getattr(self, k))
            for k in ("t_s", "true_action", "perceived_action", "true_distance_m", "joint_speed_radps")
        }


def run_trial(
    scene: str,
    mode: str,
    seed: int,
    perceiver: Perceiver | None = None,
    subject: tuple[str, int] = ("S01", 1),
    approach: bool | None = None,
    on_frame=None,
    runtime: RuntimeConfig | None = None,
    fault: Fault = NO_FAULT,
    on_step: Callable[[DeliveryEnv, dict, np.ndarray, RobotSession], None] | None = None,
    camera: CameraReference | None = None,
    policy: Policy | None = None,
) -> TrialLog:
    """One closed-loop episode; `on_frame(log, session, info)` after every radar frame, and
    `on_step(env, obs, action, session)` before every control step (the observation the action
    answers; what `mmhri demos record` writes). `runtime`:
    the served configuration (tracker, proximity check; default: `RuntimeConfig()`); `fault`: what
    goes wrong between the radar and the session (radar mode only; `mmhri.robot.faults`);
    `camera`: the RGB reference of mode "rgb" (default: the shipped one); `policy`: the robot's
    policy (default: the scripted expert of this table, which reads the table oracle); any other
    policy gets what a real robot sends — the cameras, the joint state, the prompt — never the oracle."""
    runtime = runtime or RuntimeConfig()
    env = DeliveryEnv(scene, render_radar=mode == "radar", approach=approach, subject=subject)
    obs, info = env.reset(seed=seed)
    expert = policy is None
    if policy is None:
        policy = ScriptedDeliveryPolicy.for_env(env)
    if perceiver is not None:
        perceiver.reset()
    session = runtime.session(
        policy,
        perceiver if mode == "radar" else None,
        env.radar_cfg if mode == "radar" else None,
        clock=lambda: env.t_s,
    )
    person = env.person
    log = TrialLog(mode, person.side, person.approach, person.greet_s, person.ask_s)
    log.blind_s = fault.stall_window(person.greet_s[1]) if mode == "radar" else None
    fault_rng = np.random.default_rng(seed + 29)
    rng = np.random.default_rng(seed + 17)
    visible = env.scene.camera_sees_person
    if mode == "rgb":
        camera = camera or CameraReference()
        camera.reset()
    event, chunk, k, q_prev = None, None, 0, obs["state"].copy()
    while True:
        if env.steps % STEPS_PER_RADAR_FRAME == 0:
            request: Observation = (
                {"state": obs["state"], "task": obs["task"], "prompt": TASK_TEXT}
                if expert
                else {"state": obs["state"], "images": env.images(), "prompt": TASK_TEXT}
            )
            if event:
                request["robot_event"] = event
            out = session.act(request)
            event, chunk, k = None, out["actions"], 0
        assert chunk is not None  # the first step is a radar frame, which asks the policy
        action = chunk[min(k, len(chunk) - 1)]
        if on_step is not None:
            on_step(env, obs, action, session)
        obs, _, terminated, truncated, info = env.step(action)
        k += 1
        for e in info["events"]:
            if e == "grasped" and log.grasp_arm is None:
                log.grasp_arm = next(a for a, h in env.task.holding.items() if h == "object")
            if e in ("delivered", "retrieved"):
                event = e
        if "truth" in info:
            truth = info["truth"]
            t = info["frame_t_s"]
            if mode == "radar":
                frame_no = len(log.t_s)
                if fault.stalled(t, person.greet_s[1]) or frame_no % fault.perceive_every:
                    state = session.state or HumanState.invalid(
                        t, "no radar frames"
                    )  # nothing arrives (or is perceived) this frame
                else:
                    frame, received = info["radar_frame"], 1.0
                    if fault.packet_loss > 0:
                        frame, received = lose_packets(frame, env.radar_cfg, fault.packet_loss, fault_rng)
                    state = session.radar_adc(frame, t, received)
            elif mode == "gt":
                state = session.human_state(truth)
            else:
                assert camera is not None
                state = session.human_state(camera.step(truth, visible, rng))
            tracker = session.reasoner.tracker
            if log.trigger_s is None and tracker.stage == "deliver":
                log.trigger_s, log.side_locked = t, session.reasoner.side
            if log.retrieve_s is None and tracker.stage == "retrieve":
                log.retrieve_s = t
            log.t_s.append(t)
            log.stage.append(tracker.current)
            log.task_stage.append(tracker.stage)
            log.true_action.append(truth.action)
            log.perceived_action.append(state.action if state.valid else -1)
            log.valid.append(state.valid)
            log.true_distance_m.append(person_distance_m(truth))
            log.joint_speed_radps.append(float(np.abs(obs["state"] - q_prev).max()) / (STEPS_PER_RADAR_FRAME * env.dt))
            log.instruction_text.append(session.instruction.text)
            q_prev = obs["state"].copy()
            if on_frame:
                on_frame(log, session, info)
        if terminated or truncated:
            break
    log.delivered_side, log.retrieved = env.task.delivered_side, env.task.retrieved
    return log


# ---------------------------------------------------------------------- scoring
def run_trial_spec(spec: dict, mode: str, **kw) -> TrialLog:
    """`run_trial` of a trial spec (`mmhri.robot.table2.trial_specs`: scene, seed, subject, approach)."""
    return run_trial(spec["scene"], mode, spec["seed"], subject=spec["subject"], approach=spec["approach"], **kw)


def score(log: TrialLog, tracker: TrackerConfig | None = None) -> dict[str, tuple[bool | None, bool | None]]:
    """Per subtask: (perception correct, task success); None where the subtask does not apply.
    Scored against the safety distance of the `tracker` the trial ran with."""
    tracker = tracker or TrackerConfig()
    safety_m = tracker.safety_distance_m
    t = np.asarray(log.t_s)
    stage = np.asarray(log.stage)
    dist = np.asarray(log.true_distance_m)
    g0, g1 = log.greet_s
    a0, a1 = log.ask_s
    side_pa = log.trigger_s is not None and g0 <= log.trigger_s <= g1 + TRIGGER_GRACE_S and log.side_locked == log.side
    out: dict[str, tuple[bool | None, bool | None]] = {SUBTASKS[0]: (side_pa, log.grasp_arm == log.side)}
    delivered_t = t[-1]
    if log.delivered_side is not None:
        stages = list(log.task_stage)
        delivered_t = t[stages.index("wait")] if "wait" in stages else t[-1]
    far = dist > safety_m + tracker.resume_margin_m
    window = (t >= (log.trigger_s or t[-1])) & (t < delivered_t)
    spurious_s = float(((stage == "pause") & far & window).sum()) * 0.1
    out[SUBTASKS[1]] = (side_pa and spurious_s <= 1.0, log.delivered_side == log.side)
    retrieve_pa = log.retrieve_s is not None and a0 <= log.retrieve_s <= a1 + TRIGGER_GRACE_S
    out[SUBTASKS[2]] = (retrieve_pa, log.retrieved)
    # collision avoidance: the person inside the safety distance while the robot has work to do
    # (its task stage is deliver or retrieve); when nothing would have moved, it does not apply
    busy = np.isin(np.asarray(log.task_stage), ("deliver", "retrieve"))
    danger = (dist < safety_m) & busy
    if log.approach and danger.any():
        enter = t[np.argmax(danger)]
        react = (dist < safety_m) & (t >= enter) & (t <= enter + REACT_S)
        after = danger & (t > enter + REACT_S)
        paused = stage == "pause"
        pa = bool(paused[react].any()) and (not after.any() or paused[after].mean() >= 0.8)
        still = not after.any() or float(np.asarray(log.joint_speed_radps)[after].max()) < STILL_RADPS
        out[SUBTASKS[3]] = (pa, still)
    else:
        out[SUBTASKS[3]] = (None, None)
    # pause when blind: once the radar has been silent for the tracker's staleness bound (plus
    # one control step), the robot is told to pause and its arms hold still until it is back
    if log.blind_s is not None:
        b0, b1 = log.blind_s
        blind = (t >= b0 + tracker.stale_after_s + 0.1) & (t < b1)
        if blind.any():
            speed = np.asarray(log.joint_speed_radps)[blind]
            out[SUBTASKS[4]] = (bool((stage[blind] == "pause").all()), float(speed.max(initial=0.0)) < STILL_RADPS)
        else:
            out[SUBTASKS[4]] = (None, None)
    else:
        out[SUBTASKS[4]] = (None, None)
    return out


def table(scores: dict[str, list[dict]]) -> dict:
    """{mode: [score per trial]} -> {subtask: {"radar": {PA, Success}, "rgb": {...}, "MA": x}} in %."""

    def pct(values):
        vals = [v for v in values if v is not None]
        return None if not vals else 100.0 * float(np.mean(vals)), len(vals)

    out = {}
    for st in SUBTASKS:
        row = {}
        for mode in ("radar", "rgb"):
            if mode in scores:
                pa, n = pct([s[st][0] for s in scores[mode]])
                sr, _ = pct([s[st][1] for s in scores[mode]])
                row[mode] = {"PA": pa, "Success": sr, "n": n}
        if "gt" in scores:
            row["MA"], row["n_gt"] = pct([s[st][1] for s in scores["gt"]])
        out[st] = row
    return out
