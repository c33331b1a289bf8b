"""Policy protocol pieces: codec, prompt budget, wrappers, the remote openpi backend."""

import asyncio
import threading

import numpy as np
import pytest
import websockets.asyncio.server

from mmhri.errors import MmhriError
from mmhri.policy import codec
from mmhri.policy.openpi_remote import OpenpiPolicyError, RemoteOpenpiPolicy, fit_prompt
from mmhri.policy.protocol import fake_observation
from mmhri.policy.wrappers import ChunkCut, InstructionInjection, Recording
from mmhri.reasoning.htr import HumanAwareReasoner


@pytest.mark.parametrize("dtype", ["uint8", "int16", "float32", "float64", "bool", ">i4"])
def test_codec_round_trip_is_bit_exact(dtype):
    a = (np.arange(24).reshape(2, 3, 4) * 37 % 251).astype(dtype)
    b = codec.unpackb(codec.packb({"x": a, "s": np.float32(1.5), "t": "txt"}))
    assert b["x"].dtype == a.dtype and b["x"].shape == a.shape and b["x"].tobytes() == a.tobytes()
    assert b["s"] == np.float32(1.5) and b["s"].dtype == np.float32 and b["t"] == "txt"


def test_codec_refuses_object_and_complex_arrays():
    for a in (np.array([object()]), np.zeros(2, np.complex64)):
        with pytest.raises(TypeError):
            codec.packb({"x": a})


def test_fit_prompt_keeps_short_text_and_cuts_long_text_at_a_sentence():
    short = "Pick up the cup with the left arm."
    assert fit_prompt(short) == short
    long = " ".join(f"Sentence number {i} says something about the task." for i in range(40))
    cut = fit_prompt(long, max_tokens=60)
    assert len(cut) <= 180 and cut.endswith(".") and long.startswith(cut)


class FiftyStep:
    def __init__(self):
        self.seen = []

    def infer(self, obs):
        self.seen.append(obs)
        return {"actions": np.tile(np.arange(50, dtype=np.float32)[:, None], (1, 14))}

    def reset(self):
        pass


def test_chunk_cut_injection_and_recording_compose():
    inner = FiftyStep()
    htr = HumanAwareReasoner()
    htr.set_task("Bring me water")
    ins = htr.step(None, 0.0)
    rec = Recording(ChunkCut(InstructionInjection(inner, lambda: ins), 20))
    out = rec.infer({"state": np.zeros(14, np.float32)})
    assert out["actions"].shape == (20, 14) and out["actions"][-1, 0] == 19
    assert inner.seen[0]["prompt"] == ins.text and inner.seen[0]["instruction"]["stage"] == "pause"
    assert rec.records[0]["prompt"] == "" and rec.records[0]["actions"].shape == (20, 14)
    with pytest.raises(MmhriError, match="fewer than the horizon"):
        ChunkCut(inner, 60).infer({})


@pytest.fixture()
def fake_pi05():
    """A stand-in for openpi's serve_policy: metadata on connect, 50-step chunks, text frame on error."""
    seen, state = [], {}

    async def handler(ws):
        await ws.send(codec.packb({"policy": "pi05_aloha"}))
        async for msg in ws:
            obs = codec.unpackb(msg)
            seen.append(obs)
            if obs.get("prompt") == "fail":
                await ws.send("Traceback (most recent call last):\nValueError: boom")
                await ws.close(1011)
                return
            await ws.send(codec.packb({"actions": np.ones((50, 14), np.float32), "policy_timing": {"infer_ms": 1.0}}))

    async def main():
        async with websockets.asyncio.server.serve(handler, "127.0.0.1", 0) as srv:
            state["port"] = srv.sockets[0].getsockname()[1]
            state["loop"], state["stop"] = asyncio.get_running_loop(), asyncio.Event()
            ready.set()
            await state["stop"].wait()

    ready = threading.Event()
    th = threading.Thread(target=lambda: asyncio.run(main()), daemon=True)
    th.start()
    ready.wait(10)
    yield state["port"], seen
    state["loop"].call_soon_threadsafe(state["stop"].set)
    th.join(5)


def test_remote_openpi_sends_only_aloha_keys_and_is_cut_to_20(fake_pi05):
    port, seen = fake_pi05
    remote = RemoteOpenpiPolicy(f"127.0.0.1:{port}")
    assert remote.metadata == {"policy": "pi05_aloha"}
    obs = {**fake_observation("word " * 400), "instruction": {"stage": "deliver"}, "task": np.zeros(8)}
    out = ChunkCut(remote, 20).infer(obs)
    assert out["actions"].shape == (20, 14)
    assert set(seen[0]) == {"state", "images", "prompt"} and seen[0]["state"].dtype == np.float32
    assert len(seen[0]["prompt"]) <= 3 * 170 < len(obs["prompt"])
    with pytest.raises(OpenpiPolicyError, match="ValueError: boom"):
        remote.infer({**obs, "prompt": "fail"})


def test_remote_openpi_unreachable_is_one_clear_error():
    with pytest.raises(OpenpiPolicyError, match="cannot connect"):
        RemoteOpenpiPolicy("127.0.0.1:9", open_timeout_s=2)
