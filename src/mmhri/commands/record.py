"""`mmhri record`: guided labelled recording of your own room and people (`live.guided`)."""

from __future__ import annotations

import re
import shutil
import signal
import time
from dataclasses import asdict
from pathlib import Path
from typing import Annotated

import typer
from rich.live import Live
from rich.text import Text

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
from mmhri.commands.live import BoardLink, open_source, source_and_profile
from mmhri.errors import MmhriError

STALL_ABORT_S = 5.0  # no frame for this long: the radar is gone, stop (what was recorded is kept)


def record(
    out_dir: Annotated[Path, typer.Option("-o", "--out-dir", help="dataset directory (created, or extended)")],
    episode: Annotated[str, typer.Option(help="episode id for this recording (letters, digits, - and _)")],
    protocol: Annotated[
        Path | None, typer.Option(help="protocol TOML: [[step]] action, seconds, prompt (default: built in, 34 s)")
    ] = None,
    split: Annotated[str, typer.Option(help="the split the episode joins")] = "train",
    subject: Annotated[str, typer.Option(help="who is recorded (a pseudonym)")] = "",
    scene: Annotated[str, typer.Option(help="where (a room name)")] = "",
    source: Annotated[
        str, typer.Option(help="udp (a DCA1000 or `mmhri radar emulate`) | sim | a capture .bin")
    ] = "udp",
    cfg: Annotated[
        Path | None, typer.Option(help="radar .cfg (default: the reference profile, or the capture's .cfg)")
    ] = None,
    host_ip: HostIp = "192.168.33.30",
    fpga_ip: FpgaIp = "192.168.33.180",
    data_port: DataPort = 4098,
    config_port: ConfigPort = 4096,
    fpga_config_port: FpgaConfigPort = 4096,
    no_setup: NoSetup = False,
    speak: Annotated[
        str,
        typer.Option(
            help="say each prompt aloud: auto (when spd-say, espeak-ng, espeak or say is installed) | on | off"
        ),
    ] = "auto",
) -> None:
    """Prompt a person through a protocol of actions and record a labelled dataset episode.

    Writes the raw frames (OUT/raw/EPISODE: adc_data.bin + .cfg, frames.jsonl, protocol.toml) and
    the processed, labelled episode (RD maps, point clouds, per-frame action) into the dataset.
    Fine-tune on it: mmhri train --data OUT --split train --init shipped."""
    from mmhri.data.format import Dataset
    from mmhri.data.generate import GenerationOptions
    from mmhri.live.guided import DEFAULT_PROTOCOL, GuidedRecording, load_protocol
    from mmhri.live.recorder import Recorder
    from mmhri.live.speech import Speaker
    from mmhri.radar.cfg import to_cfg_text
    from mmhri.radar.dca1000 import words_to_frame

    if not re.fullmatch(r"[A-Za-z0-9][A-Za-z0-9_-]{0,63}", episode):
        raise MmhriError(f"--episode must be letters, digits, - and _ (up to 64), got {episode!r}")
    if speak not in ("auto", "on", "off"):
        raise MmhriError(f"--speak must be auto, on or off, got {speak!r}")
    speaker = Speaker() if speak != "off" else None
    if speak == "on" and (speaker is None or not speaker.available):
        raise MmhriError("--speak on: no speech command found (install speech-dispatcher or espeak-ng)")
    steps = load_protocol(protocol) if protocol is not None else DEFAULT_PROTOCOL
    bin_path, radar = source_and_profile(source, cfg)
    cfg_text = to_cfg_text(radar)
    dsp: dict = {}
    extending = (out_dir / "manifest.json").exists()
    if out_dir.exists() and not out_dir.is_dir():
        raise MmhriError(f"-o {out_dir}: exists and is not a directory")
    if extending:
        manifest = Dataset(out_dir).manifest
        if manifest["radar_cfg"] != cfg_text:
            raise MmhriError(f"-o {out_dir}: the dataset was recorded with another radar profile (--cfg)")
        if episode in {e["id"] for e in manifest["episodes"]}:
            raise MmhriError(f"-o {out_dir}: already has an episode {episode!r} (nothing was overwritten)")
        dsp = manifest["dsp"]
    options = GenerationOptions(cfg_text=cfg_text, **dsp)
    _, proc = options.processor()
    raw = out_dir / "raw" / episode
    if raw.exists():
        raise MmhriError(f"{raw}: a raw recording of that name exists (nothing was overwritten)")
    raw.mkdir(parents=True)
    rec = GuidedRecording(steps, radar.frame_period_s, proc)
    board = BoardLink(host_ip, fpga_ip, data_port, config_port, fpga_config_port, setup=not no_setup)
    src = open_source(source, radar, bin_path, raw, board, made_record_dir=True)
    if protocol is not None:
        shutil.copyfile(protocol, raw / "protocol.toml")
    recorder = Recorder(raw, radar, source, packets_recorded_by_receiver=src.records_packets, stats=lambda: src.stats)
    stop = {"now": False, "why": ""}
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.update(now=True, why="stopped"))
    err.print(f"recording {rec.n_frames} frames ({rec.n_frames * radar.frame_period_s:.0f} s) into {raw}")

    def screen() -> Text:
        now, left, nxt = rec.current()
        t = Text()
        t.append(f"NOW: {now.prompt}\n", style="bold")
        t.append(f"     {left:4.1f} s left  [{now.action}]\n")
        t.append(f"next: {nxt.prompt if nxt else 'done'}\n", style="dim")
        t.append(f"{rec.recorded}/{rec.n_frames} frames, {rec.lost_frames} lost, {rec.incomplete_frames} incomplete")
        return t

    ui = Live(screen(), console=out, refresh_per_second=10) if out.is_terminal else None
    if ui is not None:
        ui.start()
    last_frame = time.monotonic()
    shown = spoken = None
    try:
        while not rec.done and not stop["now"]:
            f = src.get(0.2)
            if f is None:
                if time.monotonic() - last_frame > STALL_ABORT_S:
                    stop.update(now=True, why=f"no radar frame for {STALL_ABORT_S:g} s")
                continue
            last_frame = time.monotonic()
            recorder.frame(f)
            rec.add(f.index, words_to_frame(f.words, radar), f.received)
            if speaker is not None and rec.current()[0] is not spoken:  # each prompt aloud as it starts
                spoken = rec.current()[0]
                speaker.say(spoken.prompt)
            if ui is not None:
                ui.update(screen())
            elif rec.current()[0] is not shown:  # not a terminal: each prompt once, as it starts
                shown = rec.current()[0]
                out.print(f"[{rec.recorded * radar.frame_period_s:5.1f} s] NOW: {shown.prompt}")
    finally:
        if ui is not None:
            ui.stop()
        if speaker is not None:
            speaker.close()
        for f in src.close():
            recorder.frame(f)
        recorder.close(src.stats)
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, signal.SIG_IGN)
    if rec.recorded == 0:
        raise MmhriError(f"no radar frame arrived ({stop['why'] or 'source ended'}); the raw directory {raw} is kept")
    writer = options.writer(out_dir, info={"source": "mmhri record"})
    if extending:
        writer.extend([episode])
    complete = rec.done
    writer.add_episode(
        episode,
        rec.arrays(),
        split=split,
        subject=subject,
        scene=scene,
        protocol=[asdict(s) for s in steps],
        complete=complete,
        lost_frames=rec.lost_frames,
        incomplete_frames=rec.incomplete_frames,
        raw=f"raw/{episode}",
    )
    writer.close()
    err.print(
        f"wrote episode {episode} ({rec.recorded} of {rec.n_frames} frames"
        + ("" if complete else f", stopped early: {stop['why'] or 'source ended'}")
        + f"; {rec.lost_frames} lost, {rec.incomplete_frames} incomplete) to split {split} of {out_dir}"
    )
