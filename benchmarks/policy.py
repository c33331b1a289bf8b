"""Learned-policy speed: one action chunk (20 x 14) from one observation, on one thread.

    python benchmarks/policy.py [--policy learned|learned:DIR] [--chunks 200]

The observations are real ones: the cameras, joint state and instruction of a simulated delivery
(the office, seed 0), captured at each policy query of a ground-truth trial driven by the
scripted expert. In the same run, on the same observations: the scripted expert (inverse
kinematics of 20 waypoints, reading the table oracle; timed where it acts) as the baseline, the learned policy's own
parts (pooling the cameras, the network), and the goal of the issue (< 30 ms a chunk).
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import time

import numpy as np
import torch

from mmhri.policy.learned import LearnedPolicy, camera_stack, policy_path, text_batch
from mmhri.robot.scripted_expert import ScriptedDeliveryPolicy
from mmhri.robot.trials import run_trial


def _median_ms(fn, items) -> float:
    times = []
    for x in items:
        t0 = time.perf_counter()
        fn(x)
        times.append(time.perf_counter() - t0)
    return 1e3 * float(np.median(times))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--policy", default="learned")
    ap.add_argument("--chunks", type=int, default=200)
    args = ap.parse_args()
    torch.set_num_threads(1)
    captured: list[tuple[dict, tuple[ScriptedDeliveryPolicy, dict]]] = []

    def on_step(env, obs, action, session):
        if env.steps % 5 == 0 and len(captured) < args.chunks:
            expert = ScriptedDeliveryPolicy.for_env(env)
            ins = dataclasses.asdict(session.instruction)
            learned = {"state": obs["state"].copy(), "images": env.images(), "prompt": ins["text"]}
            oracle = {"state": obs["state"].copy(), "task": obs["task"], "instruction": ins}
            captured.append((learned, (expert, oracle)))

    run_trial("office", "gt", 0, on_step=on_step)
    policy = LearnedPolicy(policy_path(args.policy))
    for obs, _ in captured[:5]:
        policy.infer(obs)  # warm-up
    learned = [o for o, _ in captured]
    acting = [e for _, e in captured if e[1]["instruction"]["may_act"]]  # where the expert plans (IK)
    expert_ms = _median_ms(lambda pair: pair[0].infer(pair[1]), acting)
    pool_ms = _median_ms(lambda o: camera_stack(o["images"], policy.pool), learned)
    net = policy.net

    @torch.inference_mode()
    def network(o):
        imgs = torch.from_numpy(camera_stack(o["images"], policy.pool))[None]
        state = torch.as_tensor(o["state"])[None]
        ids, offsets = text_batch([o["prompt"]], net.cfg.text_buckets)
        return net(imgs, state, ids, offsets)

    net_ms = _median_ms(network, learned) - pool_ms
    chunk_ms = _median_ms(policy.infer, learned)
    load = os.getloadavg()[0]
    print(f"{len(learned)} observations of a simulated delivery, one thread, load {load:.2f} ({os.cpu_count()} cores)")
    print(f"  scripted expert (baseline)     {expert_ms:6.2f} ms a chunk (the {len(acting)} observations it acts on)")
    print(f"  learned: pool the 3 cameras    {pool_ms:6.2f} ms")
    print(f"  learned: network               {net_ms:6.2f} ms")
    print(
        f"  learned: whole chunk           {chunk_ms:6.2f} ms ({chunk_ms / expert_ms:.2f}x the expert; goal < 30 ms: "
        f"{'met' if chunk_ms < 30 else 'NOT met'})"
    )


if __name__ == "__main__":
    main()
