"""`mmhri serve`: the policy server, wire-compatible with openpi's websocket protocol.

A robot that uses `openpi_client.websocket_client_policy.WebsocketClientPolicy` connects
unchanged: on connect the server sends its metadata (one msgpack binary frame); each
observation frame gets one reply frame with "actions" [20, 14] plus, for logging, the
"instruction", the "human_state" and "server_timing" (ms). The radar arrives inside the
observation or from a source attached to the server (`radar_source`).

- `GET /healthz` (any query string) answers 200 OK (load balancers, readiness probes);
- `--api-key`: exactly one `Authorization: Api-Key <key>` header is required, compared in
  constant time (401 otherwise); the default bind is loopback (127.0.0.1): serving other hosts
  is a choice (`--host 0.0.0.0`), and without a key the server says so at start;
- at most `max_connections` robots at once (503 beyond); messages above `max_message_bytes`
  close the connection with 1009 (message too big); a task text longer than
  `MAX_PROMPT_CHARS` is refused before it is parsed;
- a malformed observation (wrong shape, non-finite or absurd numbers) gets a text error frame
  (openpi's error convention) and the connection stays open; an internal error (DSP, model,
  policy) is logged with an id and answered with one line naming that id — no traceback leaves
  the server — and the robot's session is kept; actions that are not finite never leave it;
- inference runs in a thread pool, never on the event loop, so pings are answered while a
  model runs; one `RobotSession` (perception state, tracker, policy) per connection;
- SIGINT / SIGTERM: stop accepting, close connections, finish.
"""

from __future__ import annotations

import asyncio
import concurrent.futures
import hmac
import http
import logging
import signal
import threading
import time
import uuid
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING
from urllib.parse import urlsplit

import numpy as np
import websockets
import websockets.asyncio.server as ws_server

from mmhri import __version__
from mmhri.errors import MmhriError
from mmhri.policy import codec
from mmhri.policy.protocol import ACTION_DIM, ACTION_HORIZON, WIRE_SCHEMA_VERSION, check_observation
from mmhri.policy.wire import Observation, RadarFrame, Reply, parse_radar
from mmhri.runtime.session import RobotSession
from mmhri.server.radar_source import FrameSchedule

if TYPE_CHECKING:
    from mmhri.server.recording import ServeRecorder

log = logging.getLogger("mmhri.serve")
DEFAULT_MAX_MESSAGE_BYTES = 8 << 20  # three 224x224 images + one raw ADC frame (1.5 MB) fit easily
MAX_PROMPT_CHARS = 2000  # a task text; pi0.5's prompt budget is 200 tokens


@dataclass
class ServeConfig:
    host: str = "127.0.0.1"
    port: int = 8000
    api_key: str | None = None
    max_message_bytes: int = DEFAULT_MAX_MESSAGE_BYTES
    workers: int = 2
    need_images: bool = True
    max_connections: int = 8

    def __post_init__(self) -> None:
        if not 0 <= self.port <= 65535:
            raise MmhriError(f"--port must be in 0..65535, got {self.port}")
        if self.max_message_bytes < 1 << 16:
            raise MmhriError(
                f"--max-message-mb must be at least 0.0625 (64 KiB), got {self.max_message_bytes / (1 << 20):g}"
            )
        if self.workers < 1:
            raise MmhriError(f"--workers must be at least 1, got {self.workers}")
        if self.max_connections < 1:
            raise MmhriError(f"--max-connections must be at least 1, got {self.max_connections}")
        if self.api_key is not None and not self.api_key:
            raise MmhriError("--api-key must not be empty")


def check_prompt(obs: dict) -> None:
    """Refuse a task text no robot means before it is parsed (the rest of the observation is
    checked by `check_observation` and `parse_radar`)."""
    prompt = obs.get("prompt")
    if isinstance(prompt, str) and len(prompt) > MAX_PROMPT_CHARS:
        raise MmhriError(f"the task text has {len(prompt)} characters; at most {MAX_PROMPT_CHARS} are accepted")


class PolicyServer:
    """`make_session()` builds one robot's session; `make_clock()` its attached radar (or None)."""

    def __init__(
        self,
        cfg: ServeConfig,
        make_session: Callable[[], RobotSession],
        make_clock: Callable[[], FrameSchedule | None] = lambda: None,
        metadata: dict | None = None,
        recorder: ServeRecorder | None = None,
    ):
        self.cfg = cfg
        self.recorder = recorder  # `mmhri serve --record`: each connection one LeRobot episode
        self.make_session, self.make_clock = make_session, make_clock
        self.metadata = {
            "server": "mmhri",
            "version": __version__,
            "action_horizon": ACTION_HORIZON,
            "action_dim": ACTION_DIM,
            "schema_version": WIRE_SCHEMA_VERSION,
            **(metadata or {}),
        }
        self.pool = concurrent.futures.ThreadPoolExecutor(max_workers=cfg.workers, thread_name_prefix="mmhri-infer")
        self.connections = 0
        self._stop: asyncio.Event | None = None
        self.ready = threading.Event()
        self.bound_port: int | None = None

    # ------------------------------------------------------------------ HTTP side
    def process_request(self, connection, request):
        if urlsplit(request.path).path == "/healthz":
            return connection.respond(http.HTTPStatus.OK, "OK\n")
        if self.cfg.api_key is not None:
            sent = request.headers.get_all("Authorization")
            expected = f"Api-Key {self.cfg.api_key}".encode()
            if len(sent) != 1 or not hmac.compare_digest(sent[0].encode("utf-8", "surrogateescape"), expected):
                log.warning("refused %s: missing, repeated or wrong API key", connection.remote_address)
                return connection.respond(
                    http.HTTPStatus.UNAUTHORIZED, "missing or wrong API key (send one 'Authorization: Api-Key <key>')\n"
                )
        if self.connections >= self.cfg.max_connections:
            log.warning(
                "refused %s: %d robots connected (--max-connections)", connection.remote_address, self.connections
            )
            return connection.respond(
                http.HTTPStatus.SERVICE_UNAVAILABLE, f"server full: {self.connections} robots connected\n"
            )
        return None

    # ------------------------------------------------------------------ one robot
    def _step(
        self,
        session: RobotSession,
        clock: FrameSchedule | None,
        obs: Observation,
        radar: RadarFrame | None,
        t_recv: float,
    ) -> Reply:
        """Radar in, decision, chunk out (runs on a worker thread). Times are session seconds."""
        t0 = time.perf_counter()
        if radar is not None:
            t_s = radar.t_s if radar.t_s is not None else session.now_s()  # the client's clock: for logs only
            if radar.adc is not None:
                session.radar_adc(self._adc_frame(session, radar.adc), t_s, radar.received)
            else:
                assert radar.points is not None and radar.valid is not None  # `parse_radar`: adc or points
                session.radar_processed(radar.rd_db, radar.points, radar.valid, t_s, radar.received)
        elif clock is not None:
            for frame, t_s, received in clock.due():
                session.radar_adc(frame, t_s, received)
        out = session.act(obs)
        if not np.isfinite(out["actions"]).all():
            raise RuntimeError("the policy returned non-finite actions")
        out["server_timing"] = {
            "queue_ms": 1e3 * (t0 - t_recv),
            "infer_ms": 1e3 * (time.perf_counter() - t0),
            **session.timing_ms,
        }
        return out

    @staticmethod
    def _adc_frame(session: RobotSession, words: np.ndarray) -> np.ndarray:
        from mmhri.radar.dca1000 import words_to_frame

        cfg = session.radar_cfg
        if cfg is None:
            raise MmhriError("this server has no radar configuration for raw ADC frames")
        n = cfg.bytes_per_frame // 2
        if words.size != n:
            raise MmhriError(
                f"observation['radar']['adc'] must be int16 [{n}] (one frame in the DCA1000 layout), got "
                f"{words.dtype}{list(words.shape)}"
            )
        return words_to_frame(words.reshape(-1), cfg)

    async def handler(self, ws) -> None:
        loop = asyncio.get_running_loop()
        record = None
        self.connections += 1
        peer = ws.remote_address
        log.info("robot connected: %s (%d connected)", peer, self.connections)
        try:
            session = await loop.run_in_executor(self.pool, self.make_session)
            clock = self.make_clock()
            record = self.recorder.episode() if self.recorder is not None else None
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
                    check_prompt(obs)
                    obs = check_observation(obs, need_images=self.cfg.need_images)
                    radar = parse_radar(obs.get("radar"))
                except (MmhriError, ValueError, KeyError, TypeError) as e:
                    await ws.send(f"mmhri: bad observation: {e}")
                    continue
                try:
                    out = await loop.run_in_executor(self.pool, self._step, session, clock, obs, radar, t_recv)
                    if record is not None:
                        assert self.recorder is not None  # a record is made by the recorder
                        self.recorder.add(record, obs, out)
                except MmhriError as e:  # the observation's content, found while processing it
                    await ws.send(f"mmhri: bad observation: {e}")
                    continue
                except Exception:  # noqa: BLE001 - ours, not the robot's: log it, answer one line, keep the session
                    err_id = uuid.uuid4().hex[:8]
                    log.exception("internal error %s serving %s", err_id, peer)
                    await ws.send(
                        f"mmhri: internal error {err_id} (logged on the server); the robot must hold still until a "
                        "chunk arrives"
                    )
                    continue
                if prev_total_ms is not None:
                    out.setdefault("server_timing", {})["prev_total_ms"] = prev_total_ms
                await ws.send(codec.packb(out))
                prev_total_ms = 1e3 * (time.perf_counter() - t_recv)
        except websockets.ConnectionClosed:
            pass
        except Exception:  # noqa: BLE001 - log with an id; the robot gets one line, never a traceback
            err_id = uuid.uuid4().hex[:8]
            log.exception("internal error %s serving %s", err_id, peer)
            try:
                await ws.send(f"mmhri: internal error {err_id} (logged on the server)")
                await ws.close(code=websockets.frames.CloseCode.INTERNAL_ERROR, reason=f"internal error {err_id}")
            except websockets.ConnectionClosed:
                pass
        finally:
            self.connections -= 1
            log.info("robot disconnected: %s", peer)
            if record is not None and self.recorder is not None:
                await loop.run_in_executor(self.pool, self.recorder.finish, record)

    # ------------------------------------------------------------------ lifecycle
    async def serve(self) -> None:
        self._stop = asyncio.Event()
        loop = self._loop = asyncio.get_running_loop()
        if threading.current_thread() is threading.main_thread():
            for sig in (signal.SIGINT, signal.SIGTERM):
                loop.add_signal_handler(sig, self._stop.set)
        async with ws_server.serve(
            self.handler,
            self.cfg.host,
            self.cfg.port,
            compression=None,
            max_size=self.cfg.max_message_bytes,
            process_request=self.process_request,
        ) as server:
            self.bound_port = server.sockets[0].getsockname()[1]
            self.ready.set()
            log.info("serving on ws://%s:%d (healthz: /healthz)", self.cfg.host, self.bound_port)
            await self._stop.wait()
            server.close()
            await server.wait_closed()
        self.pool.shutdown(wait=True)
        if self.recorder is not None:
            log.info("recorded %d episodes: %s", self.recorder.episodes, self.recorder.close())

    def stop(self) -> None:
        """Stop from another thread (tests, an embedding application)."""
        if self._stop is not None:
            self._loop.call_soon_threadsafe(self._stop.set)
