"""`mmhri serve`: the policy server, wire-compatible with openpi's websocket protocol.

A robot that uses `openpi_client.websocket_client_policy.WebsocketClientPolicy` connects
unchanged: on connect the server sends its metadata (one msgpack binary frame); each
observation frame gets one reply frame with "actions" [20, 14] plus, for logging, the
"instruction", the "human_state" and "server_timing" (ms). The radar arrives inside the
observation or from a source attached to the server (`radar_source`).

- `GET /healthz` answers 200 OK (load balancers, readiness probes);
- `--api-key`: the `Authorization: Api-Key <key>` header is required (401 otherwise);
- messages above `max_message_bytes` close the connection with 1009 (message too big);
- a malformed observation gets a text error frame (openpi's error convention) and the connection
  stays open; an internal error sends the traceback as text and closes with 1011 as openpi does;
- inference runs in a thread pool, never on the event loop, so pings are answered while a
  model runs; one `RobotSession` (perception state, tracker, policy) per connection;
- SIGINT / SIGTERM: stop accepting, close connections, finish.
"""

from __future__ import annotations

import asyncio
import concurrent.futures
import http
import logging
import signal
import threading
import time
import traceback
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import websockets
import websockets.asyncio.server as ws_server

from mmhri import __version__
from mmhri.errors import MmhriError
from mmhri.policy import codec
from mmhri.policy.protocol import ACTION_HORIZON, check_observation
from mmhri.robot.kinematics import ACTION_DIM
from mmhri.robot.session import RobotSession
from mmhri.server.radar_source import FrameClock

log = logging.getLogger("mmhri.serve")
DEFAULT_MAX_MESSAGE_BYTES = 8 << 20  # three 224x224 images + one raw ADC frame (1.5 MB) fit easily


@dataclass
class ServeConfig:
    host: str = "0.0.0.0"
    port: int = 8000
    api_key: str | None = None
    max_message_bytes: int = DEFAULT_MAX_MESSAGE_BYTES
    workers: int = 2
    need_images: bool = True


class PolicyServer:
    """`make_session()` builds one robot's session; `make_clock()` its attached radar (or None)."""

    def __init__(self, cfg: ServeConfig, make_session: Callable[[], RobotSession], make_clock: Callable[[], FrameClock | None] = lambda: None, metadata: dict | None = None):
        self.cfg = cfg
        self.make_session, self.make_clock = make_session, make_clock
        self.metadata = {"server": "mmhri", "version": __version__, "action_horizon": ACTION_HORIZON, "action_dim": ACTION_DIM, **(metadata or {})}
        self.pool = concurrent.futures.ThreadPoolExecutor(max_workers=cfg.workers, thread_name_prefix="mmhri-infer")
        self.connections = 0
        self._stop: asyncio.Event | None = None
        self.ready = threading.Event()
        self.bound_port: int | None = None

    # ------------------------------------------------------------------ HTTP side
    def process_request(self, connection, request):
        if request.path == "/healthz":
            return connection.respond(http.HTTPStatus.OK, "OK\n")
        if self.cfg.api_key is not None:
            if request.headers.get("Authorization", "") != f"Api-Key {self.cfg.api_key}":
                log.warning("refused %s: missing or wrong API key", connection.remote_address)
                return connection.respond(http.HTTPStatus.UNAUTHORIZED, "missing or wrong API key (send 'Authorization: Api-Key <key>')\n")
        return None

    # ------------------------------------------------------------------ one robot
    def _step(self, session: RobotSession, clock: FrameClock | None, obs: dict, t_recv: float) -> dict:
        """Radar in, decision, chunk out (runs on a worker thread). Times are session seconds."""
        t0 = time.perf_counter()
        radar = obs.get("radar")
        if isinstance(radar, dict):
            # the client's t_s is its own clock: kept for logs, never compared with ours
            t_s = radar.get("t_s", session.now_s())
            t_s = float(t_s) if isinstance(t_s, (int, float)) and not isinstance(t_s, bool) and np.isfinite(t_s) else session.now_s()
            received = radar.get("received", 1.0 if radar.get("complete", True) else 0.0)  # share of the frame's bytes
            if isinstance(received, bool) or not isinstance(received, (int, float)) or not 0 <= received <= 1:
                raise MmhriError("observation['radar']['received'] must be a number in [0, 1] (the share of the frame's bytes received)")
            if "adc" in radar:
                session.radar_adc(self._adc_frame(session, radar["adc"]), t_s, received)
            else:
                session.radar_processed(radar.get("rd_db"), np.asarray(radar["points"], np.float32), np.asarray(radar["valid"], bool), t_s, received)
        elif radar is not None:
            raise MmhriError("observation['radar'] must be a map with 'adc' or 'rd_db'/'points'/'valid'")
        elif clock is not None:
            for frame, t_s, received in clock.due():
                session.radar_adc(frame, t_s, received)
        out = session.act(obs)
        out["server_timing"] = {"queue_ms": 1e3 * (t0 - t_recv), "infer_ms": 1e3 * (time.perf_counter() - t0), **session.timing_ms}
        return out

    @staticmethod
    def _adc_frame(session: RobotSession, words) -> np.ndarray:
        from mmhri.radar.dca1000 import words_to_frame

        cfg = session.radar_cfg
        if cfg is None:
            raise MmhriError("this server has no radar configuration for raw ADC frames")
        words = np.asarray(words)
        n = cfg.bytes_per_frame // 2
        if words.dtype != np.int16 or words.size != n:
            raise MmhriError(f"observation['radar']['adc'] must be int16 [{n}] (one frame in the DCA1000 layout), got {words.dtype}{list(words.shape)}")
        return words_to_frame(words.reshape(-1), cfg)

    async def handler(self, ws) -> None:
        loop = asyncio.get_running_loop()
        self.connections += 1
        peer = ws.remote_address
        log.info("robot connected: %s (%d connected)", peer, self.connections)
        try:
            session = await loop.run_in_executor(self.pool, self.make_session)
            clock = self.make_clock()
            await ws.send(codec.packb(self.metadata))
            prev_total_ms = None
            while True:
                msg = await ws.recv()
                t_recv = time.perf_counter()
                try:
                    if isinstance(msg, str):
                        raise MmhriError("observations must be binary msgpack frames, got a text frame")
                    try:
                        obs = codec.unpackb(msg)
                    except Exception as e:  # noqa: BLE001 - any decoding failure is the client's
                        raise MmhriError(f"cannot decode the observation as msgpack: {e}") from None
                    check_observation(obs, need_images=self.cfg.need_images)
                    out = await loop.run_in_executor(self.pool, self._step, session, clock, obs, t_recv)
                except MmhriError as e:
                    await ws.send(f"mmhri: bad observation: {e}")
                    continue
                except (ValueError, KeyError, TypeError) as e:
                    await ws.send(f"mmhri: bad observation: {type(e).__name__}: {e}")
                    continue
                if prev_total_ms is not None:
                    out["server_timing"]["prev_total_ms"] = prev_total_ms
                await ws.send(codec.packb(out))
                prev_total_ms = 1e3 * (time.perf_counter() - t_recv)
        except websockets.ConnectionClosed:
            pass
        except Exception:  # noqa: BLE001 - report to the robot, as openpi does, then close
            log.exception("internal error serving %s", peer)
            try:
                await ws.send(traceback.format_exc())
                await ws.close(code=websockets.frames.CloseCode.INTERNAL_ERROR, reason="internal server error")
            except websockets.ConnectionClosed:
                pass
        finally:
            self.connections -= 1
            log.info("robot disconnected: %s", peer)

    # ------------------------------------------------------------------ lifecycle
    async def serve(self) -> None:
        self._stop = asyncio.Event()
        loop = self._loop = asyncio.get_running_loop()
        if threading.current_thread() is threading.main_thread():
            for sig in (signal.SIGINT, signal.SIGTERM):
                loop.add_signal_handler(sig, self._stop.set)
        async with ws_server.serve(self.handler, self.cfg.host, self.cfg.port, compression=None, max_size=self.cfg.max_message_bytes,
                                   process_request=self.process_request) as server:
            self.bound_port = server.sockets[0].getsockname()[1]
            self.ready.set()
            log.info("serving on ws://%s:%d (healthz: /healthz)", self.cfg.host, self.bound_port)
            await self._stop.wait()
            server.close()
            await server.wait_closed()
        self.pool.shutdown(wait=True)

    def stop(self) -> None:
        """Stop from another thread (tests, an embedding application)."""
        if self._stop is not None:
            self._loop.call_soon_threadsafe(self._stop.set)
