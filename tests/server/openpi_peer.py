"""Runs inside a separate environment with the official openpi-client (numpy < 2).

Usage: python openpi_peer.py PORT API_KEY -> prints one JSON line: what the server returned,
and openpi's own msgpack encoding of a reference message (hex) for a byte-exact comparison.
"""

import json
import sys

import numpy as np
from openpi_client import msgpack_numpy, websocket_client_policy

port, key = int(sys.argv[1]), sys.argv[2]
policy = websocket_client_policy.WebsocketClientPolicy(host="127.0.0.1", port=port, api_key=key)
points = np.zeros((128, 5), np.float32)
valid = np.zeros(128, bool)
points[:25, :3] = [0.5, 2.4, 0.0]
valid[:25] = True
obs = {
    "state": np.zeros(14, np.float32),
    "images": {k: np.zeros((3, 224, 224), np.uint8) for k in ("cam_high", "cam_left_wrist", "cam_right_wrist")},
    "prompt": "Can I have the cup?",
    "radar": {"rd_db": np.full((92, 128), 10.0, np.float32), "points": points, "valid": valid, "t_s": 0.0},
}
out = policy.infer(obs)
try:
    bad = dict(obs, state=np.zeros(3, np.float32))
    policy.infer(bad)
    error = None
except RuntimeError as e:
    error = str(e)
again = policy.infer(obs)
reference = {"a": np.arange(6, dtype=np.float32).reshape(2, 3), "b": np.int64(7), "c": "text", "d": [1, 2.5, None]}
print(
    json.dumps(
        {
            "metadata": policy.get_server_metadata(),
            "actions_shape": list(out["actions"].shape),
            "actions_dtype": str(out["actions"].dtype),
            "object": out["instruction"]["object"],
            "stage": out["instruction"]["stage"],
            "n_points": int(out["human_state"]["n_points"]),
            "error": error,
            "again_shape": list(again["actions"].shape),
            "reference_hex": msgpack_numpy.packb(reference).hex(),
            "numpy": np.__version__,
        }
    )
)
