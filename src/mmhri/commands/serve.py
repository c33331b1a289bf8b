"""`mmhri serve`: the openpi-compatible policy server (perception + HTR + downstream policy)."""

from __future__ import annotations

import asyncio
import logging
from pathlib import Path
from typing import Annotated

import typer

from mmhri.commands._common import PolicySpec, VideoCodec, err
from mmhri.data.lerobot import DEFAULT_VIDEO_CODEC


def serve(
    port: Annotated[int, typer.Option(help="TCP port (openpi's default: 8000)")] = 8000,
    host: Annotated[
        str,
        typer.Option(
            help="interface to listen on (default loopback; 0.0.0.0 serves every host on the network: set --api-key)"
        ),
    ] = "127.0.0.1",
    api_key: Annotated[
        str | None, typer.Option("--api-key", help="require 'Authorization: Api-Key <key>' (openpi-client's api_key)")
    ] = None,
    policy: PolicySpec = "scripted",
    radar: Annotated[
        str,
        typer.Option(
            help="obs (radar inside each observation) | sim | udp (live DCA1000) | a capture .bin (its .cfg beside it)"
        ),
    ] = "obs",
    cfg: Annotated[
        Path | None, typer.Option(help="radar .cfg (default: the reference profile, or the capture's own .cfg)")
    ] = None,
    checkpoint: Annotated[
        Path | None, typer.Option(help="perception checkpoint (default: the shipped DRP + MSSM)")
    ] = None,
    config: Annotated[
        Path | None,
        typer.Option("--config", help="runtime configuration TOML (tracker, checkpoint: the one `trials` measures)"),
    ] = None,
    max_message_mb: Annotated[float, typer.Option(help="largest accepted message")] = 8.0,
    workers: Annotated[int, typer.Option(help="inference threads")] = 2,
    max_connections: Annotated[int, typer.Option(help="robots served at once (503 beyond)")] = 8,
    record: Annotated[
        Path | None,
        typer.Option(
            help="write every connection as a LeRobot episode here (a teleoperated robot sends its command as "
            "observation['action'])"
        ),
    ] = None,
    video_codec: VideoCodec = DEFAULT_VIDEO_CODEC,
    no_images: Annotated[
        bool, typer.Option("--no-images", help="accept observations without camera images (scripted policy only)")
    ] = False,
    host_ip: Annotated[
        str, typer.Option(help="with --radar udp: this host's address on the DCA1000 link")
    ] = "192.168.33.30",
    fpga_ip: Annotated[str, typer.Option(help="with --radar udp: the DCA1000's address")] = "192.168.33.180",
    data_port: Annotated[int, typer.Option(help="with --radar udp: data port")] = 4098,
    config_port: Annotated[int, typer.Option(help="with --radar udp: config port (host and board)")] = 4096,
) -> None:
    """Serve action chunks to robots over openpi's websocket protocol."""
    import ipaddress
    import socket

    from mmhri.errors import MmhriError
    from mmhri.radar.cfg import load_cfg
    from mmhri.radar.profiles import load_profile
    from mmhri.runtime.config import runtime_config
    from mmhri.server.app import PolicyServer, ServeConfig
    from mmhri.server.factory import clock_factory, policy_factory, session_factory
    from mmhri.server.radar_source import parse_radar_spec
    from mmhri.server.recording import ServeRecorder

    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s: %(message)s")
    serve_cfg = ServeConfig(
        host=host,
        port=port,
        api_key=api_key,
        max_message_bytes=int(max_message_mb * (1 << 20)),
        workers=workers,
        need_images=not no_images,
        max_connections=max_connections,
    )
    try:
        socket.getaddrinfo(host, port)
    except (socket.gaierror, UnicodeError, OverflowError):
        raise MmhriError(f"--host {host!r}: not an address or host name of this machine") from None
    with socket.socket(socket.AF_INET6 if ":" in host else socket.AF_INET) as probe:  # a port in use is one line, now
        try:
            probe.bind((host, port))
        except OSError as e:
            raise MmhriError(f"cannot listen on {host}:{port} ({e.strerror})") from None
    try:
        exposed = not ipaddress.ip_address(host).is_loopback
    except ValueError:
        exposed = host != "localhost"
    if exposed and api_key is None:
        err.print(f"warning: serving {host}:{port} to the network without --api-key: any host can drive this robot")
    runtime = runtime_config(config, checkpoint)
    if no_images and policy != "scripted":
        raise MmhriError(f"--no-images: only the scripted policy acts without camera images, not {policy!r}")
    if record is not None and no_images:
        raise MmhriError("--record needs the camera images: drop --no-images")
    if record is not None and record.exists() and (not record.is_dir() or any(record.iterdir())):
        raise MmhriError(f"--record {record}: exists and is not an empty directory (nothing was overwritten)")
    kind, path = parse_radar_spec(radar)
    if cfg is not None:
        radar_cfg = load_cfg(cfg)
    elif kind == "file" and path is not None and path.with_suffix(".cfg").is_file():
        radar_cfg = load_cfg(path.with_suffix(".cfg"))
    else:
        radar_cfg = load_profile()
    live = None
    if kind == "udp":
        from mmhri.live.feed import LiveFeed, live_clock_factory
        from mmhri.live.sources import UdpSource

        live = live_clock_factory(
            LiveFeed(radar_cfg, UdpSource(radar_cfg, host_ip, fpga_ip, data_port, config_port, config_port))
        )
    err.print(runtime.describe())  # (before the perception step is compiled, when it is)
    server = PolicyServer(
        serve_cfg,
        session_factory(policy_factory(policy), radar_cfg, runtime),
        clock_factory(radar, radar_cfg, live),
        metadata={"policy": policy, "radar": radar},
        recorder=ServeRecorder(record, video_codec=video_codec) if record is not None else None,
    )
    err.print(f"mmhri serve: policy {policy}, radar {radar}, ws://{host}:{port} (Ctrl-C to stop)")
    asyncio.run(server.serve())
