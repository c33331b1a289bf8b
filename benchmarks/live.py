"""Live capture on loopback: emulator -> UDP receiver -> DSP -> perception -> HTR.

    python benchmarks/live.py [--seconds 20] [--sweep 10,20,40,80,160]

1. The full live pipeline at the reference profile and 10 frames/s for `--seconds`: frames sent,
   received, complete; lost packets; latency from a frame's last packet to its HumanState
   (p50/p99/max), per stage. Goals: all frames complete with 0 loss; p99 < 50 ms.
2. Capture alone at increasing frame rates (no processing): the highest rate with every frame
   complete and no packet lost, for the 16 MiB receive buffer mmHRI asks for and, as the
   baseline in the same run, the kernel's default buffer (what most public capture scripts use).

The emulator replays pre-simulated frames (a person behind the curtain, cycled) so that the
simulator's own cost does not slow the sender. Emulator and pipeline share this machine's cores.
"""

from __future__ import annotations

import argparse
import itertools
import json
import socket
import time

import torch

from mmhri.live.sources import UdpSource
from mmhri.perception.checkpoint import load_checkpoint, shipped_checkpoint
from mmhri.perception.streaming import Perceiver
from mmhri.radar.dca1000 import frame_to_words
from mmhri.radar.emulator import Dca1000Emulator
from mmhri.radar.profiles import load_profile
from mmhri.radar.udp_capture import Dca1000Client, UdpFrameReceiver
from mmhri.runtime.live_loop import LivePipeline
from mmhri.runtime.session import RobotSession
from mmhri.sim.capture import parse_script, scripted_episode
from mmhri.sim.scene import load_scene
from mmhri.sim.simulator import SceneSimulator


def free_port() -> int:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return port


def simulated_frames(cfg, n: int) -> list[bytes]:
    episode, surface = scripted_episode("office-curtain", parse_script(f"azimuth_wave:{n / 10}"), 0, subject="S01")
    sim = SceneSimulator(cfg, load_scene("office-curtain"), seed=0)
    return [frame_to_words(f).tobytes() for f, _ in sim.run(episode, surface, n)]


def pipeline_run(cfg, frames: list[bytes], seconds: float) -> dict:
    torch.set_num_threads(1)
    model, _ = load_checkpoint(shipped_checkpoint())
    session = RobotSession(None, Perceiver(model), cfg)
    session.warm_up()
    n = int(seconds / cfg.frame_period_s)
    port = free_port()
    emu = Dca1000Emulator(itertools.islice(itertools.cycle(frames), n), cfg.frame_period_s, host_data_port=port).start()
    src = UdpSource(cfg, "127.0.0.1", "127.0.0.1", port, 0, emu.config_address[1])
    pipe = LivePipeline(cfg, src, session)
    pipe.on_stall = lambda s: pipe.stop() if emu.finished.is_set() else None
    summary = pipe.run(max_seconds=seconds + 5)
    emu.close()
    return {
        "frames_sent": emu.sent_frames,
        "frames_received": summary.frames,
        "frames_complete": summary.frames - summary.incomplete,
        "lost_packets": src.stats["lost_packets"],
        "kernel_dropped": src.stats["kernel_dropped"],
        "latency_ms": summary.percentiles(),
        "stall_report_ms_after_due": summary.stall_report_ms[:1],
        "instruction_after_stall": session.instruction.stage,
    }


def capture_only(cfg, frames: list[bytes], fps: float, seconds: float, rcvbuf: int | None) -> dict:
    port = free_port()
    n = max(10, int(seconds * fps))
    if rcvbuf is None:  # the kernel default: do not ask for more
        rcvbuf = socket.socket(socket.AF_INET, socket.SOCK_DGRAM).getsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF) // 2
    rx = UdpFrameReceiver(cfg.bytes_per_frame, "127.0.0.1", port, rcvbuf_bytes=rcvbuf, queue_frames=100_000).start()
    emu = Dca1000Emulator(itertools.islice(itertools.cycle(frames), n), 1.0 / fps, host_data_port=port).start()
    client = Dca1000Client("127.0.0.1", "127.0.0.1", 0, emu.config_address[1])
    client.start_record()
    emu.finished.wait(seconds * 4 + 10)
    time.sleep(0.3)
    achieved = (
        emu.sent_frames
        / max(emu.send_times_s[-1] - emu.send_times_s[0], 1e-9)
        * (emu.sent_frames - 1)
        / emu.sent_frames
        if emu.sent_frames > 1
        else 0
    )
    rx.stop(flush=True)
    client.close()
    emu.close()
    s = rx.stats
    return {
        "fps_asked": fps,
        "fps_sent": round(achieved, 1),
        "frames": emu.sent_frames,
        "complete": s.frames_complete,
        "lost_packets": s.lost_packets,
        "kernel_dropped": s.kernel_dropped,
        "rcvbuf_bytes": rx.rcvbuf_bytes,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seconds", type=float, default=20.0)
    ap.add_argument("--sweep", default="10,20,40,80,160")
    ap.add_argument("--json", default=None, help="also write the results here")
    args = ap.parse_args()
    cfg = load_profile()
    frames = simulated_frames(cfg, 20)
    mbit = len(frames[0]) * 8 * 10 / 1e6
    print(f"reference profile: {len(frames[0])} bytes a frame, {mbit:.0f} Mbit/s of payload at 10 frames/s")
    res = {"pipeline_10hz": pipeline_run(cfg, frames, args.seconds)}
    p = res["pipeline_10hz"]
    lat = p["latency_ms"]
    print(
        f"live pipeline, 10 frames/s for {args.seconds:g} s: sent {p['frames_sent']}, received {p['frames_received']}, "
        f"complete {p['frames_complete']}, "
        f"lost packets {p['lost_packets']}"
    )
    print(
        "latency last packet -> HumanState (ms): "
        + "; ".join(f"{k} p50 {v['p50']:.1f} p99 {v['p99']:.1f}" for k, v in lat.items())
    )
    if p["stall_report_ms_after_due"]:
        print(
            f"sender stopped: stall reported {p['stall_report_ms_after_due'][0]:.0f} ms after the missed frame was due "
            "(goal: within a frame period, "
            f"{1e3 * cfg.frame_period_s:.0f} ms); instruction then: {p['instruction_after_stall']}"
        )
    print(
        f"goal p99 < 50 ms: {'met' if lat['total']['p99'] < 50 else 'NOT met'}; goal 0 loss, all complete: "
        f"{'met' if p['lost_packets'] == 0 and p['frames_complete'] == p['frames_sent'] else 'NOT met'}"
    )
    res["sweep"] = {}
    for label, buf in (("mmhri 16 MiB buffer", 16 << 20), ("kernel default buffer (baseline)", None)):
        best = 0.0
        rows = []
        for fps in (float(x) for x in args.sweep.split(",")):
            r = capture_only(cfg, frames, fps, 3.0, buf)
            rows.append(r)
            ok = r["lost_packets"] == 0 and r["complete"] == r["frames"]
            print(
                f"  {label}: asked {fps:g} frames/s, sent {r['fps_sent']:g}: {r['complete']}/{r['frames']} complete, "
                f"{r['lost_packets']} packets lost "
                f"({r['kernel_dropped']} by the kernel buffer, {r['rcvbuf_bytes']} bytes)"
            )
            if ok:
                best = max(best, r["fps_sent"])
            else:
                break
        res["sweep"][label] = {"rows": rows, "max_lossless_fps": best}
    a, b = (res["sweep"][k]["max_lossless_fps"] for k in res["sweep"])
    if b > 0:
        print(
            f"highest lossless frame rate: {a:g} frames/s with mmHRI's buffer vs {b:g} with the default buffer (ratio "
            f"{a / b:.1f}x)"
        )
    else:
        print(
            f"highest lossless frame rate: {a:g} frames/s with mmHRI's buffer; the default buffer loses packets "
            "already at the lowest rate of the sweep"
        )
    if args.json:
        with open(args.json, "w") as f:
            json.dump(res, f, indent=1)


if __name__ == "__main__":
    main()
