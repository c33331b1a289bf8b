import threading

import numpy as np
import pytest

from mmhri.policy.protocol import fake_observation
from mmhri.radar.profiles import load_profile
from mmhri.server.app import PolicyServer, ServeConfig
from mmhri.server.factory import policy_factory, session_factory


@pytest.fixture(scope="module")
def server():
    """A policy server on a free loopback port: scripted policy, shipped perception, API key."""
    cfg = ServeConfig(host="127.0.0.1", port=0, api_key="s3cret", max_message_bytes=4 << 20, workers=2)
    srv = PolicyServer(
        cfg, session_factory(policy_factory("scripted"), load_profile()), metadata={"policy": "scripted"}
    )
    th = threading.Thread(target=lambda: __import__("asyncio").run(srv.serve()), daemon=True)
    th.start()
    assert srv.ready.wait(30)
    yield srv
    srv.stop()
    th.join(10)


def observation(prompt="Bring me water", t_s=0.0, n_points=0, x=0.6, y=2.4):
    rng = np.random.default_rng(0)
    points = np.zeros((128, 5), np.float32)
    valid = np.zeros(128, bool)
    if n_points:
        points[:n_points, :3] = [x, y, 0.0] + rng.normal(0, 0.1, (n_points, 3))
        points[:n_points, 4] = 20.0
        valid[:n_points] = True
    radar = {"rd_db": np.full((92, 128), 10.0, np.float32), "points": points, "valid": valid, "t_s": t_s}
    return fake_observation(prompt, radar)
