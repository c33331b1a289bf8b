"""Policy server overhead and capacity, measured with the official openpi-client on loopback.

    python benchmarks/server.py [--requests 200] [--robots 4] [--seconds 10]

The clients run in the openpi-client environment (build/openpi-client-env, made by the tests,
or MMHRI_OPENPI_PYTHON); the server runs here with the scripted policy and the shipped model.

1. Server overhead per request: round trip minus the server's compute (DSP + perception +
   policy), for the full observation (three 224x224 images, state, text) with the radar inside
   it, processed (RD map + points) and raw (one ADC frame, 1.5 MB). Baseline in the same run: a
   bare openpi-style server (same codec, fixed reply, no validation, no thread hop) on the same
   observation — the protocol's own cost. Goal: overhead < 5 ms.
2. `--robots` openpi-client processes at 10 Hz each for `--seconds`: missed deadlines (a reply
   later than the frame period after its scheduled send).
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import subprocess
import sys
import threading
from pathlib import Path

import numpy as np
import websockets.asyncio.server

from mmhri.policy import codec
from mmhri.radar.profiles import load_profile
from mmhri.server.app import PolicyServer, ServeConfig
from mmhri.server.factory import policy_factory, session_factory

ROOT = Path(__file__).resolve().parents[1]
CLIENT = Path(__file__).with_name("openpi_client_load.py")


def openpi_python() -> str:
    py = os.environ.get("MMHRI_OPENPI_PYTHON") or str(ROOT / "build" / "openpi-client-env" / "bin" / "python")
    if not Path(py).exists():
        sys.exit(
            "no openpi-client environment: run `pytest tests/server/test_openpi_client.py` once (it builds one), or "
            "set MMHRI_OPENPI_PYTHON"
        )
    return py


def in_thread(coro_fn) -> None:
    threading.Thread(target=lambda: asyncio.run(coro_fn()), daemon=True).start()


def start_mmhri() -> PolicyServer:
    srv = PolicyServer(
        ServeConfig(host="127.0.0.1", port=0, workers=2), session_factory(policy_factory("scripted"), load_profile())
    )
    in_thread(srv.serve)
    srv.ready.wait(60)
    return srv


def start_bare() -> int:
    """The protocol alone: metadata, then decode each request and send a fixed [20, 14] chunk."""
    port = {}
    ready = threading.Event()
    reply = codec.packb({"actions": np.zeros((20, 14), np.float32)})

    async def handler(ws):
        await ws.send(codec.packb({}))
        try:
            async for msg in ws:
                codec.unpackb(msg)
                await ws.send(reply)
        except websockets.ConnectionClosed:  # openpi-client leaves without a close frame
            pass

    async def main():
        async with websockets.asyncio.server.serve(handler, "127.0.0.1", 0, compression=None, max_size=None) as s:
            port["p"] = s.sockets[0].getsockname()[1]
            ready.set()
            await asyncio.Future()

    in_thread(main)
    ready.wait(10)
    return port["p"]


def clients(py: str, port: int, n: int, rate: float, radar: str, count: int = 1) -> list[list[dict]]:
    procs = [
        subprocess.Popen([py, str(CLIENT), str(port), str(n), str(rate), radar], stdout=subprocess.PIPE, text=True)
        for _ in range(count)
    ]
    return [json.loads(p.communicate(timeout=600)[0].strip().splitlines()[-1]) for p in procs]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--requests", type=int, default=200)
    ap.add_argument("--robots", type=int, default=4)
    ap.add_argument("--seconds", type=float, default=10.0)
    ap.add_argument("--json", default=None)
    args = ap.parse_args()
    py = openpi_python()
    srv = start_mmhri()
    assert srv.bound_port is not None  # start_mmhri returns a server that is listening
    port = srv.bound_port
    bare = start_bare()
    res = {}
    for radar in ("processed", "adc"):
        base = clients(py, bare, args.requests, 0, radar)[0][10:]
        rows = clients(py, port, args.requests, 0, radar)[0][10:]  # the first requests warm up
        rt = np.array([r["rt_ms"] for r in rows])
        compute = np.array([r.get("dsp_ms", 0.0) + r.get("perception_ms", 0.0) + r.get("policy_ms", 0.0) for r in rows])
        over = rt - compute
        base_rt = np.array([r["rt_ms"] for r in base])
        res[radar] = {
            "round_trip_ms_p50": float(np.median(rt)),
            "compute_ms_p50": float(np.median(compute)),
            "overhead_ms_p50": float(np.median(over)),
            "overhead_ms_p99": float(np.percentile(over, 99)),
            "bare_protocol_ms_p50": float(np.median(base_rt)),
        }
        r = res[radar]
        print(
            f"radar {radar:>9}: round trip p50 {r['round_trip_ms_p50']:.1f} ms = compute {r['compute_ms_p50']:.1f} + "
            f"overhead {r['overhead_ms_p50']:.2f} ms "
            f"(p99 {r['overhead_ms_p99']:.2f}); bare openpi-style server on the same observation "
            f"{r['bare_protocol_ms_p50']:.2f} ms "
            f"(overhead / bare = {r['overhead_ms_p50'] / r['bare_protocol_ms_p50']:.2f}x); goal < 5 ms: "
            f"{'met' if r['overhead_ms_p50'] < 5 else 'NOT met'}"
        )
    n = int(args.seconds * 10)
    runs = clients(py, port, n, 10.0, "processed", args.robots)
    late = [sum(r["late"] for r in rows[5:]) for rows in runs]
    rts = np.concatenate([[r["rt_ms"] for r in rows[5:]] for rows in runs])
    res["robots"] = {
        "robots": args.robots,
        "requests_each": n,
        "missed_deadlines": late,
        "round_trip_ms_p50": float(np.median(rts)),
        "round_trip_ms_p99": float(np.percentile(rts, 99)),
    }
    print(
        f"{args.robots} robots at 10 Hz for {args.seconds:g} s: missed deadlines {late} of {n - 5} each; round trip "
        f"p50 {np.median(rts):.1f} ms, p99 {np.percentile(rts, 99):.1f} ms"
    )
    if args.json:
        Path(args.json).write_text(json.dumps(res, indent=1))
    srv.stop()


if __name__ == "__main__":
    main()
