"""The policy server: protocol, health, auth, bad input, one perception state per robot."""

import http.client

import numpy as np
import pytest
import websockets.exceptions
import websockets.sync.client

from mmhri.policy import codec
from mmhri.policy.protocol import WIRE_SCHEMA_VERSION
from mmhri.radar.dca1000 import frame_to_words
from mmhri.radar.profiles import load_profile
from tests.server.conftest import observation


def connect(server, key="s3cret"):
    headers = {"Authorization": f"Api-Key {key}"} if key else None
    ws = websockets.sync.client.connect(
        f"ws://127.0.0.1:{server.bound_port}", additional_headers=headers, max_size=None, compression=None, legacy=True
    )
    return ws, codec.unpackb(ws.recv())


def test_healthz_answers_ok_without_a_key(server):
    c = http.client.HTTPConnection("127.0.0.1", server.bound_port, timeout=5)
    c.request("GET", "/healthz")
    r = c.getresponse()
    assert r.status == 200 and r.read() == b"OK\n"


@pytest.mark.parametrize("key", [None, "wrong"])
def test_missing_or_wrong_key_is_refused(server, key):
    with pytest.raises(websockets.exceptions.InvalidStatus) as e:
        connect(server, key)
    assert e.value.response.status_code == 401


def test_metadata_then_chunks_with_instruction_and_state(server):
    ws, meta = connect(server)
    assert meta["server"] == "mmhri" and meta["action_horizon"] == 20 and meta["action_dim"] == 14
    assert meta["schema_version"] == WIRE_SCHEMA_VERSION  # a client can refuse a layout it does not know
    ws.send(codec.packb(observation(n_points=30)))
    out = codec.unpackb(ws.recv())
    assert out["actions"].shape == (20, 14) and out["actions"].dtype == np.float32
    assert out["instruction"]["object"] == "water bottle"
    assert out["instruction"]["stage"] == "pause"  # one radar frame: never acts on a single frame
    assert out["human_state"]["n_points"] == 30
    assert {"infer_ms", "perception_ms", "policy_ms", "queue_ms"} <= set(out["server_timing"])
    ws.close()


def test_malformed_observation_gets_an_error_frame_and_the_connection_stays(server):
    ws, _ = connect(server)
    bad = observation()
    bad["state"] = np.zeros(7, np.float32)
    ws.send(codec.packb(bad))
    reply = ws.recv()
    assert isinstance(reply, str) and "state" in reply and "[14]" in reply
    ws.send(b"\xc1 not msgpack")
    assert "cannot decode" in ws.recv()
    bad = observation()
    bad["images"]["cam_high"] = np.zeros((224, 224, 3), np.float32)
    ws.send(codec.packb(bad))
    assert "cam_high" in ws.recv()
    ws.send(codec.packb(observation(prompt="Bring me a unicorn")))
    assert "unicorn" in ws.recv().lower()
    ws.send(codec.packb(observation()))  # still served
    assert codec.unpackb(ws.recv())["actions"].shape == (20, 14)
    ws.close()


def test_oversized_message_closes_with_1009(server):
    ws, _ = connect(server)
    obs = observation()
    obs["images"]["cam_high"] = np.zeros((3, 2048, 2048), np.uint8)  # 12 MiB > 4 MiB limit
    ws.send(codec.packb(obs))
    with pytest.raises(websockets.exceptions.ConnectionClosed) as e:
        ws.recv()
    assert e.value.rcvd.code == 1009
    ws2, _ = connect(server)  # the server stays up
    ws2.send(codec.packb(observation()))
    assert codec.unpackb(ws2.recv())["actions"].shape == (20, 14)
    ws2.close()


def test_each_robot_has_its_own_perception_state(server):
    a, _ = connect(server)
    b, _ = connect(server)
    for i in range(4):
        a.send(codec.packb(observation(t_s=0.1 * i, n_points=20)))
        ra = codec.unpackb(a.recv())
    b.send(codec.packb(observation(t_s=0.0, n_points=0)))
    rb = codec.unpackb(b.recv())
    assert ra["human_state"]["n_points"] == 80  # 4 stacked frames of 20
    assert rb["human_state"]["n_points"] == 0 and not rb["human_state"]["valid"]
    a.close(), b.close()


def test_raw_adc_frame_inside_the_observation(server):
    cfg = load_profile()
    rng = np.random.default_rng(1)
    frame = (rng.normal(0, 30, cfg.frame_shape) + 1j * rng.normal(0, 30, cfg.frame_shape)).astype(np.complex64)
    obs = observation()
    obs["radar"] = {"adc": frame_to_words(np.rint(frame)), "t_s": 0.0}
    ws, _ = connect(server)
    ws.send(codec.packb(obs))
    out = codec.unpackb(ws.recv())
    assert out["actions"].shape == (20, 14) and "dsp_ms" in out["server_timing"]
    obs["radar"] = {"adc": np.zeros(10, np.int16)}
    ws.send(codec.packb(obs))
    assert "int16" in ws.recv()
    ws.close()


def _status(server, path="/", headers=()):
    c = http.client.HTTPConnection("127.0.0.1", server.bound_port, timeout=5)
    c.putrequest("GET", path)
    for k, v in headers:
        c.putheader(k, v)
    c.endheaders()
    r = c.getresponse()
    r.read()
    return r.status


def test_healthz_with_a_query_and_repeated_key_headers(server):
    assert _status(server, "/healthz?probe=1") == 200
    upgrade = [
        ("Connection", "Upgrade"),
        ("Upgrade", "websocket"),
        ("Sec-WebSocket-Key", "dGhlIHNhbXBsZSBub25jZQ=="),
        ("Sec-WebSocket-Version", "13"),
    ]
    assert (
        _status(server, "/", upgrade + [("Authorization", "Api-Key s3cret"), ("Authorization", "Api-Key s3cret")])
        == 401
    )
    assert _status(server, "/", upgrade + [("Authorization", "Api-Key s3cre\u00e9")]) == 401


def test_absurd_inputs_are_refused_and_the_session_stays(server):
    ws, _ = connect(server)
    cases = [
        ("prompt", "Bring me water " + "x" * 5000, "characters"),
        ("state", np.full(14, 1e308), "finite"),
        ("task", np.array([0, 0, 0, 0, 0, 0, 7, 0.0]), "gripper"),
        ("task", "deliver", "shape [8]"),
    ]
    for key, value, msg in cases:
        obs = observation()
        obs[key] = value
        ws.send(codec.packb(obs))
        reply = ws.recv()
        assert isinstance(reply, str) and msg in reply and "Traceback" not in reply, reply
    obs = observation()
    obs["radar"]["points"] = np.full((128, 5), np.inf, np.float32)
    ws.send(codec.packb(obs))
    assert "NaN or inf" in ws.recv()
    ws.send(codec.packb(observation()))
    out = codec.unpackb(ws.recv())
    assert out["actions"].shape == (20, 14) and np.isfinite(out["actions"]).all()
    ws.close()


def test_the_connection_cap_answers_503():
    import threading

    from mmhri.server.app import PolicyServer, ServeConfig
    from mmhri.server.factory import policy_factory, session_factory

    srv = PolicyServer(
        ServeConfig(host="127.0.0.1", port=0, max_connections=1, workers=1),
        session_factory(policy_factory("scripted"), load_profile()),
    )
    th = threading.Thread(target=lambda: __import__("asyncio").run(srv.serve()), daemon=True)
    th.start()
    assert srv.ready.wait(30)
    try:
        first, _ = connect(srv, key=None)
        with pytest.raises(websockets.exceptions.InvalidStatus) as e:
            connect(srv, key=None)
        assert e.value.response.status_code == 503
        first.close()
    finally:
        srv.stop()
        th.join(10)


@pytest.mark.parametrize(
    "kw,msg",
    [({"workers": 0}, "--workers"), ({"max_message_bytes": -1}, "--max-message-mb"), ({"port": 70000}, "--port")],
)
def test_serve_options_are_validated(kw, msg):
    from mmhri.errors import MmhriError
    from mmhri.server.app import ServeConfig

    with pytest.raises(MmhriError, match=msg):
        ServeConfig(**kw)


def test_the_learned_policy_is_served():
    """`mmhri serve --policy learned`: chunks from the cameras, the joints and the instruction
    text; held while the instruction does not let the robot act (one radar frame: pause)."""
    import asyncio
    import threading

    from mmhri.server.app import PolicyServer, ServeConfig
    from mmhri.server.factory import policy_factory, session_factory

    cfg = ServeConfig(host="127.0.0.1", port=0, api_key=None, max_message_bytes=4 << 20, workers=1)
    srv = PolicyServer(cfg, session_factory(policy_factory("learned"), load_profile()), metadata={"policy": "learned"})
    th = threading.Thread(target=lambda: asyncio.run(srv.serve()), daemon=True)
    th.start()
    try:
        assert srv.ready.wait(30)
        ws, meta = connect(srv, key=None)
        obs = observation(n_points=30)
        obs["state"] = np.linspace(-0.3, 0.3, 14).astype(np.float32)
        ws.send(codec.packb(obs))
        out = codec.unpackb(ws.recv())
        assert out["actions"].shape == (20, 14) and out["instruction"]["stage"] == "pause" and out["held"]
        np.testing.assert_array_equal(out["actions"], np.repeat(obs["state"][None], 20, 0))
        ws.close()
    finally:
        srv.stop()
        th.join(10)


def test_serve_records_every_connection_as_a_lerobot_episode(tmp_path):
    """`mmhri serve --record DIR`: what robots sent and got, one episode a connection; a
    teleoperated robot's own command is the action; `mmhri policy train` reads the result."""
    import asyncio
    import threading

    pytest.importorskip("av")
    from mmhri.data.lerobot import LeRobotReader
    from mmhri.policy.learned_train import demo_samples
    from mmhri.server.app import PolicyServer, ServeConfig
    from mmhri.server.factory import policy_factory, session_factory
    from mmhri.server.recording import ServeRecorder

    root = tmp_path / "served"
    cfg = ServeConfig(host="127.0.0.1", port=0, api_key=None, max_message_bytes=4 << 20, workers=1)
    srv = PolicyServer(cfg, session_factory(policy_factory("scripted"), load_profile()), recorder=ServeRecorder(root))
    th = threading.Thread(target=lambda: asyncio.run(srv.serve()), daemon=True)
    th.start()
    replies, teleop = [], np.linspace(0.1, 1.4, 14).astype(np.float32)
    try:
        assert srv.ready.wait(30)
        for frames in (3, 2):
            ws, _ = connect(srv, key=None)
            for k in range(frames):
                obs = observation(n_points=20, t_s=0.1 * k)
                obs["images"]["cam_high"][:, :10, :10] = 40 * k
                if frames == 3 and k == 1:
                    obs["action"] = teleop
                ws.send(codec.packb(obs))
                replies.append(codec.unpackb(ws.recv()))
            ws.close()
        for _ in range(400):  # the episode is added when the server notices the close (load: up to 20 s)
            if srv.recorder is not None and srv.recorder.episodes == 2:
                break
            __import__("time").sleep(0.05)
    finally:
        srv.stop()
        th.join(30)
    r = LeRobotReader(root)
    assert r.info["total_episodes"] == 2 and r.info["fps"] == 10 and r.episodes["length"].tolist() == [3, 2]
    action = np.stack(list(r.data["action"]))
    np.testing.assert_array_equal(action[1], teleop)  # the robot's own command
    np.testing.assert_allclose(action[0], replies[0]["actions"][0])  # else the chunk's first step
    assert r.task(int(r.data["task_index"].iloc[0])) == replies[0]["instruction"]["text"]
    high = r.video_frames(0, "observation.images.cam_high")
    assert high.shape == (3, 224, 224, 3) and abs(float(high[2, :10, :10].mean()) - 80) < 8
    assert len(demo_samples(root)) == 5
