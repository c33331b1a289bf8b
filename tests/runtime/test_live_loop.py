"""The live loop end to end on loopback: emulator -> capture -> DSP -> perception -> HTR, stall, recording, view."""

import json
import shutil
import subprocess
import sys
import time

import numpy as np
import pytest

from mmhri.live.recorder import Recorder
from mmhri.live.sources import UdpSource
from mmhri.perception.checkpoint import load_checkpoint, shipped_checkpoint
from mmhri.perception.streaming import Perceiver
from mmhri.radar.dca1000 import frame_to_words
from mmhri.radar.emulator import Dca1000Emulator
from mmhri.radar.profiles import load_profile
from mmhri.runtime.live_loop import LivePipeline
from mmhri.runtime.session import RobotSession
from mmhri.sim.capture import parse_script, scripted_episode
from mmhri.sim.scene import load_scene
from mmhri.sim.simulator import SceneSimulator

CFG = load_profile()


@pytest.fixture(scope="module")
def sim_frames():
    episode, surface = scripted_episode("office-curtain", parse_script("static:1.2"), 0, subject="S01")
    sim = SceneSimulator(CFG, load_scene("office-curtain"), seed=0)
    return [frame_to_words(f).tobytes() for f, _ in sim.run(episode, surface, 12)]


def run_live(frames, tmp_path, loss=0.0, record=True, view=None):
    import torch

    torch.set_num_threads(1)  # as `mmhri live` runs: one inference thread, the receiver beside it
    (tmp_path / "rec").mkdir(exist_ok=True)
    model, _ = load_checkpoint(shipped_checkpoint())
    session = RobotSession(None, Perceiver(model), CFG)
    session.warm_up()
    rx_port = _free_port()
    emu = Dca1000Emulator(iter(frames), CFG.frame_period_s, host_data_port=rx_port, loss=loss, seed=1).start()
    src = UdpSource(
        CFG,
        "127.0.0.1",
        "127.0.0.1",
        rx_port,
        0,
        emu.config_address[1],
        record=tmp_path / "rec" / "adc_data.bin" if record else None,
    )
    recorder = Recorder(tmp_path / "rec", CFG, "udp", packets_recorded_by_receiver=True) if record else None
    stalls, reports = [], []
    pipe = LivePipeline(CFG, src, session, "Bring me water", recorder, view, on_frame=reports.append)

    def on_stall(silent_s: float) -> None:  # (silence, whether the sender had sent its last frame)
        stalls.append((silent_s, emu.finished.is_set()))
        if emu.finished.is_set():  # the sender ran out of frames; a stall before that is a loaded machine's
            pipe.stop()

    pipe.on_stall = on_stall
    t0 = time.monotonic()
    summary = pipe.run(max_seconds=CFG.frame_period_s * len(frames) + 20)
    emu.close()
    return summary, reports, stalls, session, src, time.monotonic() - t0


def _free_port():
    import socket

    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return port


@pytest.fixture(scope="module")
def recorded_run(sim_frames, tmp_path_factory):
    """One recorded live run, shared by the tests that read it (each test, in whichever pytest-xdist
    worker runs it, finds the run made there): (its directory, run_live's results)."""
    out = tmp_path_factory.mktemp("live")
    return out, run_live(sim_frames, out)


def test_live_loop_processes_every_frame_then_reports_the_stall_and_pauses(sim_frames, recorded_run):
    summary, reports, stalls, session, src, _ = recorded_run[1]
    assert summary.incomplete == 0 and src.stats["lost_packets"] == 0
    # every frame perceived, or (a loaded machine falling behind the 10 frames/s) counted as stale
    assert summary.frames + summary.stale_dropped == len(sim_frames) and summary.frames >= len(sim_frames) // 2
    assert [r.index for r in reports] == summary.indices and summary.indices[-1] == len(sim_frames) - 1
    assert all(r.state.n_points > 0 for r in reports[3:])
    # a stall after the last frame, reported no earlier than 1.5 frame periods after it (how late is a
    # timing, measured by benchmarks/live.py, not asserted here); on a loaded machine the sender may
    # also have paused long enough for a stall before it: each is reported
    assert summary.stalls == len(stalls) >= 1 and stalls[-1][1]
    assert summary.stall_report_ms[-1] >= 0.5 * 1e3 * CFG.frame_period_s - 1.0
    assert session.instruction.stage == "pause" and "radar stalled" in session.instruction.text
    assert {"total", "dsp", "perception", "reassembly"} <= set(summary.percentiles())


def test_recording_reads_back_through_radar_process(sim_frames, recorded_run):
    rec = recorded_run[0] / "rec"
    meta = json.loads((rec / "capture.json").read_text())
    assert meta["layout"] == "packet records" and [f["index"] for f in meta["frames"]] == list(range(len(sim_frames)))
    assert all(f["complete"] for f in meta["frames"]) and meta["stats"]["packets"] > 0
    out = recorded_run[0] / "processed.npz"
    res = subprocess.run(
        [
            sys.executable,
            "-m",
            "mmhri.cli",
            "radar",
            "process",
            str(rec / "adc_data.cfg"),
            str(rec / "adc_data.bin"),
            "-o",
            str(out),
        ],
        capture_output=True,
        text=True,
    )
    assert res.returncode == 0, res.stderr
    with np.load(out) as z:
        assert z["rd"].shape[0] == len(sim_frames) and z["frame_complete"].all()


def test_five_percent_loss_keeps_running_and_flags_frames(sim_frames, tmp_path):
    summary, reports, _, _, src, _ = run_live(sim_frames, tmp_path, loss=0.05, record=False)
    # newest first: a frame the loop could not reach in time is dropped, never a newer one
    assert summary.frames + summary.stale_dropped == len(sim_frames) and summary.frames >= len(sim_frames) // 2
    assert [r.index for r in reports] == sorted(r.index for r in reports) and reports[-1].index == len(sim_frames) - 1
    assert summary.incomplete == summary.frames  # ~1080 packets a frame: every frame loses some
    # degrade, don't drop: the zero-filled frames are perceived, each state carries its share received
    assert all(r.state.valid and 0.9 < r.state.quality < 0.99 for r in reports[1:])
    assert src.stats["lost_packets"] > 0


def test_rerun_view_is_written_and_readable(sim_frames, tmp_path):
    pytest.importorskip("rerun")
    from mmhri.live.view import RerunView

    rrd = tmp_path / "live.rrd"
    summary, *_ = run_live(sim_frames[:6], tmp_path, record=False, view=RerunView(rrd))
    # on a loaded machine the loop may drop stale frames (newest first); every frame is accounted for
    assert summary.frames + summary.stale_dropped == 6 and summary.frames >= 2
    assert rrd.stat().st_size > 10_000
    cli = shutil.which("rerun") or str(__import__("pathlib").Path(sys.executable).with_name("rerun"))
    env = {"RERUN_ANALYTICS": "false", "PATH": "/usr/bin:/bin"}
    assert subprocess.run([cli, "rrd", "verify", str(rrd)], capture_output=True, env=env).returncode == 0
    printed = subprocess.run([cli, "rrd", "print", str(rrd)], capture_output=True, text=True, env=env).stdout
    for entity in (
        "/radar/rd_map",
        "/radar/range_time",
        "/radar/doppler_time",
        "/scene/points",
        "/scene/skeleton",
        "/scene/root",
        "/state/p/azimuth_wave",
    ):
        assert entity in printed, entity


def test_policy_server_takes_its_radar_from_the_live_stream(sim_frames):
    import asyncio
    import threading

    import websockets.sync.client

    from mmhri.live.feed import LiveFeed, live_clock_factory
    from mmhri.policy import codec
    from mmhri.server.app import PolicyServer, ServeConfig
    from mmhri.server.factory import policy_factory, session_factory

    port = _free_port()
    emu = Dca1000Emulator(iter(sim_frames * 3), CFG.frame_period_s, host_data_port=port).start()
    feed = LiveFeed(CFG, UdpSource(CFG, "127.0.0.1", "127.0.0.1", port, 0, emu.config_address[1]))
    srv = PolicyServer(
        ServeConfig(host="127.0.0.1", port=0, need_images=False),
        session_factory(policy_factory("scripted"), CFG),
        live_clock_factory(feed),
    )
    threading.Thread(target=lambda: asyncio.run(srv.serve()), daemon=True).start()
    assert srv.ready.wait(30)
    ws = websockets.sync.client.connect(f"ws://127.0.0.1:{srv.bound_port}", max_size=None, legacy=True)
    ws.recv()
    points = []
    for _ in range(8):
        time.sleep(0.2)
        ws.send(codec.packb({"state": np.zeros(14, np.float32), "prompt": "Bring me water"}))
        points.append(codec.unpackb(ws.recv())["human_state"].get("n_points", 0))
    ws.close()
    srv.stop(), feed.close(), emu.close()
    assert max(points) > 0 and points[-1] > 0  # the live frames reached the robot's perception


class _BacklogSource:
    """A source whose frames have all arrived already (a loop that fell far behind)."""

    def __init__(self, frames):
        from mmhri.radar.udp_capture import ReceivedFrame

        now = time.monotonic()
        self.frames = [ReceivedFrame(i, np.frombuffer(w, np.int16), True, 0, now, now) for i, w in enumerate(frames)]
        self.stats = {}

    def get(self, timeout_s=None):
        return self.frames.pop(0) if self.frames else None

    def close(self):
        return []


def test_a_loop_that_fell_behind_takes_the_newest_frame(sim_frames):
    model, _ = load_checkpoint(shipped_checkpoint())
    session = RobotSession(None, Perceiver(model), CFG)
    reports = []
    pipe = LivePipeline(CFG, _BacklogSource(sim_frames), session, "Bring me water", on_frame=reports.append)
    summary = pipe.run(max_frames=1)
    assert [r.index for r in reports] == [len(sim_frames) - 1] and summary.stale_dropped == len(sim_frames) - 1
