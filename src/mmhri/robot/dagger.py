"""DAgger for the learned policy: let it drive, and ask the scripted expert what it should have done.

A policy cloned from demonstrations drifts into states the expert never visited (a grasp a few
centimetres off, an arm left hovering), and nothing in the demonstrations says how to recover.
Each round runs the closed-loop trials with the learned policy in control (the true human state,
or the radar and the shipped perception, whose pauses and late triggers leave the arms in
places the true state never does) and, at every query of
the policy (each radar frame), records what the policy saw — cameras, joint state, prompt — with
the expert's chunk for that very state and instruction (`ScriptedDeliveryPolicy`, which reads the
simulator's table oracle: labels only, never an input of the learned policy). Ross et al., "A
Reduction of Imitation Learning and Structured Prediction to No-Regret Online Learning", 2011.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from pathlib import Path

import numpy as np

from mmhri.cluster import process_pool
from mmhri.policy.learned import LearnedPolicy, camera_stack
from mmhri.policy.learned_train import Samples
from mmhri.robot.env import STEPS_PER_RADAR_FRAME, DeliveryEnv
from mmhri.robot.scripted_expert import ScriptedDeliveryPolicy
from mmhri.robot.trials import run_trial_spec, score
from mmhri.runtime.config import RuntimeConfig
from mmhri.runtime.session import RobotSession

_PERCEIVER = None  # one a worker process (radar mode)


def _perceiver(runtime: RuntimeConfig):
    global _PERCEIVER
    if _PERCEIVER is None:
        from mmhri.radar.profiles import load_profile

        _PERCEIVER = runtime.perceiver(runtime.load_model(load_profile()))
    return _PERCEIVER


def label_trial(
    spec: dict, checkpoint: str | Path, runtime: RuntimeConfig | None = None, mode: str = "gt"
) -> tuple[Samples, dict]:
    """One trial driven by the learned policy at `checkpoint`, labelled by the expert: (samples,
    scores). `mode` "gt": the true human state makes the instructions; "radar": the shipped
    perception on rendered radar frames (the pauses, late triggers and resumptions the served
    robot meets)."""
    import torch

    torch.set_num_threads(1)
    policy = LearnedPolicy(checkpoint)
    pool = policy.pool
    rows: dict[str, list] = {"images": [], "state": [], "prompt": [], "chunk": []}

    def on_step(env: DeliveryEnv, obs: dict, action: np.ndarray, session: RobotSession) -> None:
        if env.steps % STEPS_PER_RADAR_FRAME:
            return  # the policy is asked once a radar frame: label what it was asked
        ins = session.instruction
        oracle = {"state": obs["state"], "task": obs["task"], "instruction": dataclasses.asdict(ins)}
        label = ScriptedDeliveryPolicy.for_env(env).infer(oracle)
        rows["images"].append(camera_stack(env.images(), pool))
        rows["state"].append(np.asarray(obs["state"], np.float32))
        rows["prompt"].append(ins.text)
        rows["chunk"].append(np.asarray(label["actions"], np.float32)[: policy.net.cfg.horizon])

    runtime = runtime or RuntimeConfig()
    perceiver = _perceiver(runtime) if mode == "radar" else None
    log = run_trial_spec(spec, mode, runtime=runtime, on_step=on_step, policy=policy, perceiver=perceiver)
    prompts = sorted(set(rows["prompt"]))
    samples = Samples(
        np.stack(rows["images"]),
        np.stack(rows["state"]),
        np.array([prompts.index(p) for p in rows["prompt"]], np.int64),
        prompts,
        np.stack(rows["chunk"]),
        np.zeros(len(rows["state"]), np.int64),
    )
    return samples, score(log, runtime.tracker)


def collect(
    specs: list[dict],
    checkpoint: str | Path,
    workers: int = 1,
    on_trial: Callable[[dict], None] | None = None,
    mode: str = "gt",
) -> tuple[Samples, list[dict]]:
    """`label_trial` for every spec (in worker processes when `workers` > 1): the samples as one
    set (one episode per trial) and each trial's scores."""
    if workers <= 1:
        return _gather((label_trial(s, checkpoint, mode=mode) for s in specs), on_trial)
    with process_pool(workers) as pool:
        futures = [pool.submit(label_trial, s, str(checkpoint), None, mode) for s in specs]
        # in submission order: the set does not depend on scheduling
        return _gather((f.result() for f in futures), on_trial)


def _gather(results, on_trial: Callable[[dict], None] | None) -> tuple[Samples, list[dict]]:
    parts, scores = [], []
    for samples, sc in results:
        parts.append(samples)
        scores.append(sc)
        if on_trial:
            on_trial(sc)
    return Samples.concat(parts), scores
