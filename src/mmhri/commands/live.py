"""`mmhri live`: capture -> DSP -> perception -> HTR at the radar's frame rate, shown as it runs."""

from __future__ import annotations

import json
import signal
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated

import numpy as np
import typer
from rich.live import Live
from rich.table import Table

from mmhri.commands._common import (
    ConfigPort,
    DataPort,
    FpgaConfigPort,
    FpgaIp,
    HostIp,
    NoSetup,
    err,
    out,
)
from mmhri.errors import MmhriError
from mmhri.labels import ACTIONS


def _table(r, stats: dict) -> Table:
    s, ins = r.state, r.instruction
    t = Table(show_header=False, title=f"mmHRI live — frame {r.index}{'' if r.complete else ' (incomplete)'}")
    probs = np.concatenate([[1 - s.p_active], s.p_active * np.asarray(s.p_action)])
    t.add_row(
        "human state",
        f"{ACTIONS[s.action] if s.valid else 'unknown'} "
        f"({', '.join(f'{a} {p:.2f}' for a, p in zip(ACTIONS, probs, strict=False))})"
        + ("" if s.valid else f" — {s.reason}"),
    )
    t.add_row(
        "root (m)", f"x {s.root_m[0]:+.2f}, y {s.root_m[1]:.2f}, z {s.root_m[2]:+.2f}; {s.n_points} points in 4 frames"
    )
    t.add_row("stage", f"{ins.stage} ({'may act' if ins.may_act else 'hold'})")
    t.add_row("instruction", ins.text)
    t.add_row("latency (ms)", ", ".join(f"{k} {v:.1f}" for k, v in r.latency_ms.items()))
    if stats:
        t.add_row(
            "capture",
            f"{stats['packets']} packets, {stats['lost_packets']} lost, {stats['late_packets']} late, "
            f"{stats['kernel_dropped']} dropped by the kernel buffer, "
            f"{stats['frames_incomplete']} incomplete frames",
        )
    return t


def live(
    source: Annotated[
        str, typer.Option(help="udp (a DCA1000 or `mmhri radar emulate`) | sim | a capture .bin")
    ] = "udp",
    cfg: Annotated[
        Path | None, typer.Option(help="radar .cfg (default: the reference profile, or the capture's .cfg)")
    ] = None,
    record: Annotated[Path | None, typer.Option(help="record raw frames + metadata into this new directory")] = None,
    rrd: Annotated[Path | None, typer.Option(help="write the live view to this rerun .rrd file")] = None,
    viewer: Annotated[bool, typer.Option(help="open the rerun viewer (needs a display)")] = False,
    task: Annotated[str, typer.Option(help="the task text for HTR")] = "Bring me water",
    seconds: Annotated[
        float | None, typer.Option(help="stop after this long (default: until Ctrl-C / SIGTERM)")
    ] = None,
    frames: Annotated[int | None, typer.Option(help="stop after this many frames")] = None,
    host_ip: HostIp = "192.168.33.30",
    fpga_ip: FpgaIp = "192.168.33.180",
    data_port: DataPort = 4098,
    config_port: ConfigPort = 4096,
    fpga_config_port: FpgaConfigPort = 4096,
    no_setup: NoSetup = False,
    checkpoint: Annotated[
        Path | None, typer.Option(help="perception checkpoint (default: the shipped DRP + MSSM)")
    ] = None,
    summary_json: Annotated[
        Path | None, typer.Option("--summary", help="write counters and latency percentiles as JSON here")
    ] = None,
    config: Annotated[
        Path | None, typer.Option("--config", help="runtime configuration TOML (the one `serve` and `trials` take)")
    ] = None,
) -> None:
    """Run the radar pipeline live: human state, instruction and per-stage latency each frame."""
    import torch

    from mmhri.live.recorder import Recorder
    from mmhri.runtime.config import runtime_config
    from mmhri.runtime.live_loop import LivePipeline

    if record is not None and record.exists() and not record.is_dir():
        raise MmhriError(f"--record {record}: exists and is not a directory")
    if record is not None and record.exists() and any(record.iterdir()):
        raise MmhriError(f"--record {record}: exists and is not empty (nothing was overwritten)")
    bin_path, radar = source_and_profile(source, cfg)
    runtime = runtime_config(config, checkpoint)
    err.print(runtime.describe())
    torch.set_num_threads(1)
    model = runtime.load_model(radar)
    session = runtime.session(None, runtime.perceiver(model), radar)
    session.warm_up()
    made = False
    if record is not None:
        made = not record.exists()
        try:
            record.mkdir(parents=True, exist_ok=True)
        except OSError as e:
            raise MmhriError(f"--record {record}: cannot create the directory ({e.strerror})") from None
    board = BoardLink(host_ip, fpga_ip, data_port, config_port, fpga_config_port, setup=not no_setup)
    src = open_source(source, radar, bin_path, record, board, made)
    recorder = (
        Recorder(record, radar, source, packets_recorded_by_receiver=src.records_packets, stats=lambda: src.stats)
        if record is not None
        else None
    )
    view = None
    if rrd is not None or viewer:
        from mmhri.live.view import RerunView

        view = RerunView(rrd, spawn=viewer)
    pipe = LivePipeline(radar, src, session, task, recorder, view)
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: pipe.stop())
    if out.is_terminal:
        live_ui = Live(console=out, refresh_per_second=10)
        live_ui.start()
        pipe.on_frame = lambda r: live_ui.update(_table(r, src.stats))
    else:
        live_ui = None
        pipe.on_frame = lambda r: out.print(_table(r, src.stats)) if r.index % 10 == 0 else None
    pipe.on_stall = lambda s: err.print(f"radar stalled: no frame for {1e3 * s:.0f} ms — HTR pauses the robot")
    try:
        summary = pipe.run(max_frames=frames, max_seconds=seconds)
        for sig in (signal.SIGINT, signal.SIGTERM):  # stopped: a late signal must not kill the summary and the exit
            signal.signal(sig, signal.SIG_IGN)
    finally:
        if live_ui is not None:
            live_ui.stop()
    res = {
        "frames": summary.frames,
        "incomplete": summary.incomplete,
        "stalls": summary.stalls,
        "stale_dropped": summary.stale_dropped,
        "latency_ms": summary.percentiles(),
        "capture": src.stats,
    }
    if summary_json is not None:
        summary_json.write_text(json.dumps(res, indent=1))
    err.print(
        f"{summary.frames} frames ({summary.incomplete} incomplete, {summary.stalls} stalls, {summary.stale_dropped} "
        "stale frames dropped); latency last packet -> human state: "
        + (
            f"p50 {res['latency_ms']['total']['p50']:.1f} ms, p99 {res['latency_ms']['total']['p99']:.1f} ms"
            if summary.frames
            else "n/a"
        )
        + (f"; recorded in {record}" if record else "")
        + (f"; view in {rrd}" if rrd else "")
    )


def source_and_profile(source: str, cfg: Path | None):
    """--source and --cfg -> (the capture file or None, the radar profile: --cfg, else the
    capture's own .cfg, else the reference profile)."""
    from mmhri.radar.cfg import load_cfg
    from mmhri.radar.profiles import load_profile

    bin_path = Path(source) if source not in ("udp", "sim") else None
    if bin_path is not None and not bin_path.is_file():
        raise MmhriError(f"--source must be udp, sim or an existing capture file, got {source!r}")
    if cfg is not None:
        return bin_path, load_cfg(cfg)
    if bin_path is not None and bin_path.with_suffix(".cfg").is_file():
        return bin_path, load_cfg(bin_path.with_suffix(".cfg"))
    return bin_path, load_profile()


@dataclass(frozen=True)
class BoardLink:
    """Where the DCA1000 is and how to reach it (the board options of `live` and `record`)."""

    host_ip: str
    fpga_ip: str
    data_port: int
    config_port: int
    fpga_config_port: int
    setup: bool = True  # send the config commands (False: the board is already streaming)


def open_source(
    source: str, radar, bin_path: Path | None, record: Path | None, board: BoardLink, made_record_dir: bool
):
    """The frame source of `live` and `record`: a DCA1000 over UDP (its packets recorded into
    `record`/adc_data.bin when given), the simulator, or a capture file replayed in real time."""
    from mmhri.live.sources import FileSource, SimSource, UdpSource

    if source == "udp":
        try:
            src = UdpSource(
                radar,
                board.host_ip,
                board.fpga_ip,
                board.data_port,
                board.config_port,
                board.fpga_config_port,
                record=record / "adc_data.bin" if record else None,
                setup=board.setup,
            )
        except MmhriError:
            if record is not None:  # no board: leave nothing that blocks the next run
                (record / "adc_data.bin").unlink(missing_ok=True)
                if made_record_dir and not any(record.iterdir()):
                    record.rmdir()
            raise
        if src.version is not None:
            err.print(f"DCA1000 FPGA version {src.version}; recording started")
        return src
    if source == "sim":
        return SimSource(radar)
    assert bin_path is not None  # neither udp nor sim: a capture file, checked by the caller
    return FileSource(radar, bin_path)
