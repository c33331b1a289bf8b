"""A robot using the official openpi-client (run it with the openpi-client environment's python).

    python openpi_client_load.py PORT N_REQUESTS RATE_HZ RADAR(processed|adc|none) [API_KEY]

Sends the full ALOHA observation (three 224x224 uint8 images, 14-number state, task text) plus
the radar, N times at RATE_HZ (0: back to back); prints one JSON line: per request the round
trip (ms), the server's timing fields, and whether the reply came within the frame period.
"""

import json
import sys
import time

import numpy as np
from openpi_client import websocket_client_policy  # pyright: ignore[reportMissingImports] (openpi-client venv)

port, n, rate, radar_kind = int(sys.argv[1]), int(sys.argv[2]), float(sys.argv[3]), sys.argv[4]
key = sys.argv[5] if len(sys.argv) > 5 else None
policy = websocket_client_policy.WebsocketClientPolicy(host="127.0.0.1", port=port, api_key=key)
rng = np.random.default_rng(0)
images = {
    k: rng.integers(0, 255, (3, 224, 224), dtype=np.uint8) for k in ("cam_high", "cam_left_wrist", "cam_right_wrist")
}
points = np.zeros((128, 5), np.float32)
valid = np.zeros(128, bool)
points[:30, :3] = rng.normal([0.5, 2.4, 0.0], 0.15, (30, 3))
points[:30, 4] = 25.0
valid[:30] = True
rd = rng.normal(20, 3, (92, 128)).astype(np.float32)
adc = rng.integers(-500, 500, 128 * 3 * 4 * 256 * 2, dtype=np.int16)
rows = []
period = 1.0 / rate if rate > 0 else 0.0
t_next = time.monotonic()
for i in range(n):
    if period:
        delay = t_next - time.monotonic()
        if delay > 0:
            time.sleep(delay)
    obs = {"state": np.zeros(14, np.float32), "images": images, "prompt": "Bring me water"}
    if radar_kind == "processed":
        obs["radar"] = {"rd_db": rd, "points": points, "valid": valid, "t_s": 0.1 * i}
    elif radar_kind == "adc":
        obs["radar"] = {"adc": adc, "t_s": 0.1 * i}
    t0 = time.monotonic()
    out = policy.infer(obs)
    rt = 1e3 * (time.monotonic() - t0)
    late = period and (time.monotonic() > t_next + period)
    rows.append({"rt_ms": rt, "late": bool(late), **{k: float(v) for k, v in out.get("server_timing", {}).items()}})
    t_next += period
print(json.dumps(rows))
