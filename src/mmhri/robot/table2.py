"""Run trials in worker processes and lay them out as the paper's Table II."""

from __future__ import annotations

import os
from collections.abc import Callable

from mmhri.cluster import process_pool
from mmhri.robot.faults import NO_FAULT, Fault
from mmhri.robot.trials import MODES, SUBTASKS, run_trial_spec, score, table
from mmhri.runtime.config import RuntimeConfig

_PERCEIVER = None
_RUNTIME = RuntimeConfig()
_FAULT = NO_FAULT
_POLICY = None  # None: each trial's own scripted expert


def _init(runtime: RuntimeConfig, fault: Fault = NO_FAULT, policy: str = "scripted") -> None:
    global _PERCEIVER, _RUNTIME, _FAULT, _POLICY
    import torch

    from mmhri.policy.specs import policy_maker

    torch.set_num_threads(1)
    from mmhri.radar.profiles import load_profile

    model = runtime.load_model(load_profile())  # the trials' radar: the reference profile
    _PERCEIVER, _RUNTIME, _FAULT = runtime.perceiver(model), runtime, fault
    _POLICY = None if policy == "scripted" else policy_maker(policy)()  # loaded once a worker


def trial_specs(scene: str, episodes: int, seed: int, unseen_subjects: bool = False) -> list[dict]:
    """Episode k: seed*1000 + k; half the people step close (alternating); training subjects
    S01–S10 (their dataset seeds) unless `unseen_subjects` (S11+ as in the dataset's unseen split)."""
    specs = []
    for k in range(episodes):
        n = (11 + k % 4) if unseen_subjects else (1 + k % 10)
        specs.append({"scene": scene, "seed": seed * 1000 + k, "subject": (f"S{n:02d}", n), "approach": k % 2 == 1})
    return specs


def _run(spec: dict, mode: str) -> tuple[str, dict]:
    if _POLICY is not None:
        _POLICY.reset()
    log = run_trial_spec(spec, mode, perceiver=_PERCEIVER, runtime=_RUNTIME, fault=_FAULT, policy=_POLICY)
    return mode, score(log, _RUNTIME.tracker)


def run_table(
    specs: list[dict],
    modes: tuple[str, ...] = MODES,
    workers: int = 0,
    runtime: RuntimeConfig | None = None,
    on_done: Callable[[], None] | None = None,
    fault: Fault = NO_FAULT,
    policy: str = "scripted",
) -> tuple[dict, dict]:
    """(Table II as nested dict, the per-trial scores by mode), run with the served `runtime`, the
    radar `fault` injected (radar mode) and the robot's `policy` (`server.factory.policy_factory`
    specs; "scripted": each trial's own scripted expert)."""
    runtime = runtime or RuntimeConfig()
    workers = workers or os.cpu_count() or 1
    jobs = [(s, m) for m in modes for s in specs]
    scores: dict[str, list] = {m: [] for m in modes}
    if workers == 1:
        _init(runtime, fault, policy)
        for s, m in jobs:
            mode, sc = _run(s, m)
            scores[mode].append(sc)
            if on_done:
                on_done()
    else:
        init = (runtime, fault, policy)
        with process_pool(workers, initializer=_init, initargs=init) as pool:
            futures = [pool.submit(_run, s, m) for s, m in jobs]
            for f in futures:  # in submission order: the result does not depend on scheduling
                mode, sc = f.result()
                scores[mode].append(sc)
                if on_done:
                    on_done()
    return table(scores), scores


def markdown(tab: dict, title: str) -> str:
    def f(x):
        return "n/a" if x is None else f"{x:.1f}"

    lines = [
        f"**{title}**",
        "",
        "| Subtask | radar PA | MA | radar Success | RGB PA | RGB Success | trials |",
        "|---|---|---|---|---|---|---|",
    ]
    for st in SUBTASKS:
        row = tab[st]
        r, g = row.get("radar", {}), row.get("rgb", {})
        lines.append(
            f"| {st} | {f(r.get('PA'))} | {f(row.get('MA'))} | {f(r.get('Success'))} | {f(g.get('PA'))} | "
            f"{f(g.get('Success'))} | {r.get('n', g.get('n', row.get('n_gt', 0)))} |"
        )
    return "\n".join(lines)
