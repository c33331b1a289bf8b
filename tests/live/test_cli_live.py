"""`mmhri radar emulate` + `mmhri live` and `mmhri serve` as a user runs them (subprocesses, signals)."""

import http.client
import json
import signal
import subprocess
import sys
import time


def start(*args):
    return subprocess.Popen(
        [sys.executable, "-m", "mmhri.cli", *map(str, args)], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
    )


def free_port(kind):
    import socket

    s = socket.socket(socket.AF_INET, kind)
    s.bind(("127.0.0.1", 0))
    p = s.getsockname()[1]
    s.close()
    return p


def test_emulate_then_live_records_and_summarises(tmp_path):
    import socket

    cfg_port, data_port, host_cfg = (
        free_port(socket.SOCK_DGRAM),
        free_port(socket.SOCK_DGRAM),
        free_port(socket.SOCK_DGRAM),
    )
    emu = start(
        "radar",
        "emulate",
        "--source",
        "sim",
        "--fpga-ip",
        "127.0.0.1",
        "--config-port",
        cfg_port,
        "--data-port",
        data_port,
    )
    head = []
    try:
        # the emulator says it is listening once its signal handlers are in place: no fixed sleep,
        # so a loaded machine cannot make the SIGTERM below arrive before it can be handled
        while "DCA1000 emulator on" not in (line := emu.stderr.readline()):
            assert line, "the emulator exited before it was ready: " + "".join(head)
            head.append(line)
        head.append(line)
        args = [
            "live",
            "--host-ip",
            "127.0.0.1",
            "--fpga-ip",
            "127.0.0.1",
            "--fpga-config-port",
            cfg_port,
            "--config-port",
            host_cfg,
            "--data-port",
            data_port,
            "--frames",
            8,
            "--record",
            tmp_path / "rec",
            "--summary",
            tmp_path / "s.json",
        ]
        live = subprocess.run(
            [sys.executable, "-m", "mmhri.cli", *map(str, args)], capture_output=True, text=True, timeout=120
        )
    finally:
        emu.send_signal(signal.SIGTERM)
        emu_err = "".join(head) + emu.communicate(timeout=60)[1]
    assert live.returncode == 0, live.stderr[-2000:]
    assert emu.returncode == 0 and "START_RECORD, STOP_RECORD" in " ".join(emu_err.split())
    s = json.loads((tmp_path / "s.json").read_text())
    assert s["frames"] >= 8 and s["capture"]["packets"] > 0 and "total" in s["latency_ms"]
    meta = json.loads((tmp_path / "rec" / "capture.json").read_text())
    # every frame is recorded: the perceived ones and those dropped as stale (a loaded machine)
    assert len(meta["frames"]) == s["frames"] + s["stale_dropped"] and (tmp_path / "rec" / "adc_data.cfg").exists()


def test_live_refuses_a_non_empty_record_dir_and_a_missing_capture(tmp_path):
    (tmp_path / "rec").mkdir()
    (tmp_path / "rec" / "keep.txt").write_text("mine")
    for args, msg in (
        (["--record", tmp_path / "rec"], "not empty"),
        (["--source", tmp_path / "nope.bin"], "existing capture"),
    ):
        r = subprocess.run(
            [sys.executable, "-m", "mmhri.cli", "live", *map(str, args)], capture_output=True, text=True, timeout=60
        )
        assert r.returncode == 2 and msg in r.stderr and r.stderr.strip().count("\n") == 0
    assert (tmp_path / "rec" / "keep.txt").read_text() == "mine"


def test_serve_answers_healthz_and_stops_on_sigterm():
    import socket

    port = free_port(socket.SOCK_STREAM)
    srv = start("serve", "--host", "127.0.0.1", "--port", port, "--api-key", "k")
    try:
        _wait_healthy(port)
    finally:
        srv.send_signal(signal.SIGTERM)
        srv.communicate(timeout=20)
    assert srv.returncode == 0


def _wait_healthy(port):
    for _ in range(100):
        try:
            c = http.client.HTTPConnection("127.0.0.1", port, timeout=2)
            c.request("GET", "/healthz")
            assert c.getresponse().status == 200
            break
        except OSError:
            time.sleep(0.2)
    else:
        raise AssertionError("server did not come up")
