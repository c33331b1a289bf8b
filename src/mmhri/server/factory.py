"""Build what a served robot needs from command-line specs: policy, perception, radar source."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from mmhri.errors import MmhriError
from mmhri.policy.protocol import Policy
from mmhri.radar.config import RadarConfig
from mmhri.radar.dca1000 import capture_frames
from mmhri.runtime.config import RuntimeConfig
from mmhri.runtime.session import RobotSession
from mmhri.server.radar_source import FrameClock, FrameSchedule, parse_radar_spec


def policy_factory(spec: str, scene: str = "office-curtain") -> Callable[[], Policy]:
    """'scripted' (the simulated delivery table of `scene`), 'learned' (the shipped learned policy) or
    'learned:DIR' (a `mmhri policy train` checkpoint), or 'openpi://HOST:PORT' (pi0.5 serve_policy)."""
    if spec == "scripted":
        from mmhri.robot.scripted_expert import ScriptedDeliveryPolicy
        from mmhri.robot.task import table_layout
        from mmhri.sim.scene import load_scene

        sc = load_scene(scene)
        layout = table_layout(sc, np.random.default_rng(0))
        origin = np.array([0.0, 0.0, sc.radar.height_m])
        return lambda: ScriptedDeliveryPolicy(layout, sc.arms, origin)
    from mmhri.policy.specs import policy_maker

    return policy_maker(spec)


def session_factory(
    policy: Callable[[], Policy], radar_cfg: RadarConfig, runtime: RuntimeConfig | None = None
) -> Callable[[], RobotSession]:
    """Sessions with the runtime's tracker, proximity check and perception checkpoint (default: `RuntimeConfig()`)."""
    runtime = runtime or RuntimeConfig()
    import torch

    torch.set_num_threads(1)  # one inference per worker thread
    model = runtime.load_model(radar_cfg)  # loaded once, shared: inference never changes it
    if runtime.compile_perception:  # compiled now, before the server listens, not when the first robot connects
        runtime.perceiver(model)

    def make() -> RobotSession:
        # each robot its own windows, memory and tracker (a compiled model's code: compiled once, shared)
        return runtime.session(policy(), runtime.perceiver(model), radar_cfg)

    return make


def clock_factory(radar_spec: str, radar_cfg: RadarConfig, live=None) -> Callable[[], FrameSchedule | None]:
    kind, path = parse_radar_spec(radar_spec)
    period = radar_cfg.frame_period_s
    if kind == "file":
        assert path is not None  # parse_radar_spec gives a file spec its path
        return lambda: FrameClock(capture_frames(path, radar_cfg), period)
    if kind == "sim":  # rendered by a producer thread at the radar's rate, never in a request
        from mmhri.live.feed import LiveFeed, live_clock_factory
        from mmhri.live.sources import SimSource

        return live_clock_factory(LiveFeed(radar_cfg, SimSource(radar_cfg)))
    if kind == "udp":
        if live is None:
            raise MmhriError("--radar udp needs a live DCA1000 source (mmhri.live.sources.UdpSource)")
        return live
    return lambda: None
