"""Policies named on the command line, below the robot: 'learned', 'learned:DIR', 'openpi://HOST:PORT'.

('scripted', the simulated expert, needs the simulated table and is built by the robot layer:
`mmhri.server.factory.policy_factory`, `mmhri.robot.trials`.)
"""

from __future__ import annotations

from collections.abc import Callable

from mmhri.errors import MmhriError
from mmhri.policy.protocol import Policy

SPEC_HELP = "scripted | learned | learned:DIR | openpi://HOST:PORT"


def is_learned(spec: str) -> bool:
    return spec == "learned" or spec.startswith("learned:")


def policy_maker(spec: str) -> Callable[[], Policy]:
    """A factory of policies for `spec` ('learned': the shipped learned policy; 'learned:DIR': a
    `mmhri policy train` checkpoint, loaded once here and shared; 'openpi://HOST:PORT': pi0.5 behind
    openpi's serve_policy, one connection per policy)."""
    if is_learned(spec):
        from mmhri.policy.learned import LearnedPolicy, load_policy_net, policy_path

        net, _ = load_policy_net(policy_path(spec))  # a clear error now, not per robot
        return lambda: LearnedPolicy(net=net)
    if spec.startswith("openpi://"):
        from mmhri.policy.openpi_remote import RemoteOpenpiPolicy

        uri = "ws://" + spec.removeprefix("openpi://")
        return lambda: RemoteOpenpiPolicy(uri)
    raise MmhriError(f"--policy must be one of {SPEC_HELP}, got {spec!r}")
