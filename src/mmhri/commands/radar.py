"""`mmhri radar`: chirp configurations and captures (info, process, plot)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated

import numpy as np
import typer
from rich.table import Table

from mmhri.commands._common import (
    Board,
    IqOrder,
    PacketRecords,
    err,
    out,
    parse_range_window,
    progress,
)
from mmhri.dsp.pointcloud import DEFAULT_THRESHOLD_DB
from mmhri.errors import MmhriError

app = typer.Typer(help="Radar configs and captures: info, process, plot.", no_args_is_help=True, rich_markup_mode=None)


@app.command("info")
def radar_info(
    cfg: Annotated[Path, typer.Argument(help="TI mmWave SDK .cfg file")],
    board: Annotated[Board, typer.Option(help="antenna layout")] = Board.IWR1843BOOST,
    as_json: Annotated[bool, typer.Option("--json", help="print machine-readable JSON")] = False,
) -> None:
    """Print a chirp configuration's parameters and derived quantities."""
    from mmhri.radar.cfg import load_cfg

    c = load_cfg(cfg, board=board.value)
    s = c.summary()
    if as_json:
        print(json.dumps(s, indent=2))
        return
    t = Table(title=f"{cfg} ({c.board})", show_header=False)
    rows = [
        ("TX order (slots)", " -> ".join(f"TX{t}" for t in c.tx_per_slot)),
        ("RX enabled", ", ".join(f"RX{r}" for r in c.rx_enabled)),
        ("virtual channels", str(c.n_virtual)),
        ("loops x samples", f"{c.n_loops} x {c.n_samples}"),
        ("frame period", f"{c.frame_period_s * 1e3:g} ms ({1 / c.frame_period_s:g} frames/s)"),
        ("chirp period", f"{c.chirp_period_s * 1e6:.2f} us"),
        ("active frame time", f"{c.active_frame_time_s * 1e3:.3f} ms"),
        ("start frequency", f"{c.profile.start_freq_hz / 1e9:g} GHz"),
        ("slope", f"{c.profile.slope_hz_per_s / 1e12:g} MHz/us"),
        ("sample rate", f"{c.profile.sample_rate_hz / 1e3:g} ksps"),
        ("sampled bandwidth", f"{c.sampled_bandwidth_hz / 1e9:.4f} GHz"),
        ("ramp bandwidth", f"{c.ramp_bandwidth_hz / 1e9:.4f} GHz"),
        ("wavelength at chirp centre", f"{c.wavelength_m * 1e3:.4f} mm"),
        ("range resolution", f"{c.range_resolution_m * 100:.3f} cm"),
        ("maximum range", f"{c.max_range_m:.3f} m"),
        ("velocity resolution", f"{c.velocity_resolution_mps * 100:.3f} cm/s"),
        ("maximum velocity", f"+/- {c.max_velocity_mps:.3f} m/s"),
        ("bytes per frame", f"{c.bytes_per_frame:,}"),
        ("data rate", f"{c.data_rate_bps / 1e6:.2f} Mbit/s"),
        ("virtual a_x", " ".join(map(str, c.virtual_array.a_x))),
        ("virtual a_z", " ".join(map(str, c.virtual_array.a_z))),
    ]
    for k, v in rows:
        t.add_row(k, v)
    out.print(t)


@app.command("process")
def radar_process(
    cfg: Annotated[Path, typer.Argument(help="TI mmWave SDK .cfg the capture was made with")],
    bin_file: Annotated[Path, typer.Argument(metavar="BIN", help="DCA1000 capture (.bin)")],
    output: Annotated[Path, typer.Option("-o", "--output", help="output .npz")],
    lanes: Annotated[int, typer.Option(help="LVDS lanes: 2 (xWR16xx/18xx) or 4 (xWR14xx)")] = 2,
    iq_order: Annotated[IqOrder, typer.Option(help="word order of I and Q")] = IqOrder.iq,
    topk: Annotated[int, typer.Option(help="cells taken from each RD map")] = 128,
    threshold_db: Annotated[
        float, typer.Option(help="keep points this far above the noise floor (dB)")
    ] = DEFAULT_THRESHOLD_DB,
    range_window: Annotated[str, typer.Option(help="kept range bins MIN:MAX (m)")] = "0.5:5",
    packet_records: Annotated[
        PacketRecords, typer.Option(help="file has DCA1000 CLI packet headers")
    ] = PacketRecords.auto,
    board: Annotated[Board, typer.Option(help="antenna layout")] = Board.IWR1843BOOST,
) -> None:
    """Process a capture into RD maps and point clouds (.npz; see docs/formats.md)."""
    from mmhri.dsp.pipeline import FrameProcessor, process_frames
    from mmhri.dsp.pointcloud import PointCloudParams
    from mmhri.dsp.range_doppler import RangeDopplerParams
    from mmhri.io_utils import atomic_output, check_writable_file
    from mmhri.radar.cfg import load_cfg, to_cfg_text
    from mmhri.radar.dca1000 import open_capture

    check_writable_file(output)
    c = load_cfg(cfg, board=board.value)
    lo, hi = parse_range_window(range_window)
    processor = FrameProcessor(
        c, RangeDopplerParams(range_min_m=lo, range_max_m=hi), PointCloudParams(top_k=topk, threshold_db=threshold_db)
    )
    pr = {"auto": "auto", "yes": True, "no": False}[packet_records.value]
    with open_capture(bin_file, c, lanes=lanes, iq_order=iq_order.value, packet_records=pr) as cap:
        with progress() as bar:
            task = bar.add_task(f"processing {bin_file.name}", total=cap.n_frames)
            result = process_frames(
                processor, cap.iter_frames(), cap.n_frames, cap.frame_complete, on_frame=lambda i: bar.advance(task)
            )
        tail = cap.tail_bytes
    arrays = result.as_arrays()
    arrays["config_cfg"] = np.array(to_cfg_text(c))
    arrays["frame_period_s"] = np.asarray(c.frame_period_s, np.float64)
    with atomic_output(output) as tmp, open(tmp, "wb") as f:
        np.savez(f, allow_pickle=False, **arrays)
    n_pts = result.points_valid.sum(axis=1)
    err.print(
        f"wrote {output}: {result.rd.shape[0]} frames ({int((~result.frame_complete).sum())} incomplete), "
        f"RD {result.rd.shape[1]}x{result.rd.shape[2]}, valid points per frame median {np.median(n_pts):.0f} "
        f"(min {n_pts.min()}, max {n_pts.max()})"
        + (f", the last frame partial ({tail} bytes, zero-filled)" if tail else "")
    )


@app.command("plot")
def radar_plot(
    processed: Annotated[Path, typer.Argument(help=".npz written by `mmhri radar process`")],
    frame: Annotated[int, typer.Option(help="frame to show (negative counts from the end)")] = -1,
    out_dir: Annotated[Path, typer.Option("-o", "--out-dir", help="directory for the PNGs")] = Path("plots"),
) -> None:
    """Save PNGs of a frame: RD map, Range-Time and Doppler-Time views, point cloud."""
    from mmhri.io_utils import check_writable_dir
    from mmhri.viz.radar_plots import save_frame_figures

    arrays = load_processed(processed)
    n = arrays["rd"].shape[0]
    if not -n <= frame < n:
        raise MmhriError(f"--frame {frame} out of range: {processed} has {n} frames")
    check_writable_dir(out_dir)
    for p in save_frame_figures(arrays, frame % n, out_dir, float(arrays.get("frame_period_s", 0.1))):
        err.print(f"wrote {p}")


def load_processed(path: Path) -> dict:
    try:
        with np.load(path, allow_pickle=False) as z:
            arrays = {k: z[k] for k in z.files}
    except FileNotFoundError:
        raise MmhriError(f"{path}: no such file") from None
    except (OSError, ValueError) as e:
        raise MmhriError(f"{path}: not a processed capture (.npz): {e}") from None
    missing = {"rd", "range_m", "velocity_mps", "points", "points_valid"} - arrays.keys()
    if missing:
        raise MmhriError(f"{path}: missing arrays {sorted(missing)}; write it with `mmhri radar process`")
    return arrays


@app.command("emulate")
def radar_emulate(
    cfg: Annotated[Path | None, typer.Option(help="radar .cfg (default: the reference profile)")] = None,
    source: Annotated[
        str, typer.Option(help="'sim' (the simulator, a person behind the curtain) or a capture .bin to replay")
    ] = "sim",
    fps: Annotated[float | None, typer.Option(help="frame rate (default: the config's)")] = None,
    loss: Annotated[float, typer.Option(help="probability of dropping each packet")] = 0.0,
    reorder: Annotated[float, typer.Option(help="probability of swapping a packet with the next")] = 0.0,
    fpga_ip: Annotated[str, typer.Option(help="address the emulated board listens on")] = "127.0.0.2",
    config_port: Annotated[int, typer.Option(help="the board's config port")] = 4096,
    host_ip: Annotated[str, typer.Option(help="host the data goes to")] = "127.0.0.1",
    data_port: Annotated[int, typer.Option(help="host data port")] = 4098,
    loops: Annotated[int, typer.Option(help="replay a capture this many times (0: forever)")] = 0,
    seed: Annotated[int, typer.Option(help="seed of loss/reordering and of the simulated person")] = 0,
) -> None:
    """Emulate a DCA1000: answer its config commands, stream frames as real UDP packets on START_RECORD."""
    import signal
    import threading

    from mmhri.radar.cfg import load_cfg
    from mmhri.radar.emulator import Dca1000Emulator, frames_from_capture
    from mmhri.radar.profiles import load_profile

    radar = load_cfg(cfg) if cfg else load_profile()
    if not 0 <= loss < 1 or not 0 <= reorder < 1:
        raise MmhriError("--loss and --reorder are probabilities in [0, 1)")
    if source == "sim":
        from mmhri.sim.capture import scripted_words

        frames = scripted_words(radar, seed=seed)
    elif Path(source).is_file():
        frames = frames_from_capture(Path(source), radar, loops)
    else:
        raise MmhriError(f"--source must be 'sim' or an existing capture file, got {source!r}")
    period = 1.0 / fps if fps else radar.frame_period_s
    try:
        emu = Dca1000Emulator(frames, period, fpga_ip, config_port, host_ip, data_port, loss, reorder, seed).start()
    except OSError as e:
        raise MmhriError(f"cannot listen on {fpga_ip}:{config_port} ({e.strerror})") from None
    done = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: done.set())
    err.print(
        f"DCA1000 emulator on {fpga_ip}:{config_port}, data to {host_ip}:{data_port}, {1 / period:g} frames/s (Ctrl-C "
        "to stop)"
    )
    while not done.wait(1.0):
        if emu.finished.is_set():
            break
    for sig in (signal.SIGINT, signal.SIGTERM):  # stopping already: a late signal must not kill the clean exit
        signal.signal(sig, signal.SIG_IGN)
    emu.close()
    err.print(
        f"sent {emu.sent_frames} frames, {emu.sent_packets} packets ({emu.dropped_packets} dropped on purpose); "
        f"commands: {', '.join(emu.commands) or 'none'}"
    )
