"""A DCA1000 emulator: answers the config commands and streams frames as real data packets.

Frames come from a capture (`.bin`) or the simulator; on START_RECORD it sends them to the host
at the configured frame rate as the board does — one frame's packets in a burst at the start of
each frame period (the chirps' duration), 1456-byte payloads, sequence numbers from 1, byte
counts running over the whole stream — with optional packet loss and reordering (seeded), and
stops on STOP_RECORD or when the frames run out. For tests and for users without hardware, on
loopback.
"""

from __future__ import annotations

import socket
import threading
import time
from collections.abc import Iterator

import numpy as np

from mmhri.radar import dca1000_protocol as p
from mmhri.radar.dca1000 import packetize
from mmhri.radar.pacing import FramePacer

DEFAULT_VERSION = p.FpgaVersion(2, 9, False)


class Dca1000Emulator:
    def __init__(
        self,
        frames: Iterator[bytes],
        frame_period_s: float,
        fpga_ip: str = "127.0.0.1",
        config_port: int = 0,
        host_ip: str = "127.0.0.1",
        host_data_port: int = p.DATA_PORT,
        loss: float = 0.0,
        reorder: float = 0.0,
        seed: int = 0,
        burst_s: float | None = None,
        payload_bytes: int = p.MAX_PAYLOAD_BYTES,
    ):
        self.frames, self.period_s = frames, frame_period_s
        self.host = (host_ip, host_data_port)
        self.loss, self.reorder = loss, reorder
        self.rng = np.random.default_rng(seed)
        self.burst_s = burst_s if burst_s is not None else 0.3 * frame_period_s
        self.payload_bytes = payload_bytes
        self.cfg_sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.cfg_sock.bind((fpga_ip, config_port))
        self.cfg_sock.settimeout(0.1)
        self.config_address = self.cfg_sock.getsockname()
        self.data_sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.data_sock.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, 8 << 20)
        self.commands: list[str] = []
        self.sent_frames = self.sent_packets = self.dropped_packets = 0
        self.send_times_s: list[float] = []  # when each frame's last packet left
        self._stop = threading.Event()
        self._streaming = threading.Event()
        self._stream_thread: threading.Thread | None = None
        self._cfg_thread = threading.Thread(target=self._serve_config, name="dca1000-emu-cfg", daemon=True)
        self.finished = threading.Event()

    def start(self) -> Dca1000Emulator:
        self._cfg_thread.start()
        return self

    def close(self) -> None:
        self._streaming.clear()
        self._stop.set()
        for th in (self._cfg_thread, self._stream_thread):
            if th is not None and th.is_alive():
                th.join(5)
        self.cfg_sock.close()
        self.data_sock.close()

    # ------------------------------------------------------------------ config
    def _serve_config(self) -> None:
        while not self._stop.is_set():
            try:
                data, addr = self.cfg_sock.recvfrom(2048)
            except TimeoutError:
                continue
            except OSError:
                break
            try:
                cmd, _ = p.parse_request(data)
            except p.ProtocolError:
                continue  # the board ignores what it cannot parse
            self.commands.append(cmd.name)
            status = 0
            if cmd == p.Command.READ_FPGA_VERSION:
                status = DEFAULT_VERSION.to_status()
            elif cmd == p.Command.START_RECORD:
                self._start_stream()
            elif cmd == p.Command.STOP_RECORD:
                self._streaming.clear()
            self.cfg_sock.sendto(p.reply(cmd, status), addr)

    # ------------------------------------------------------------------ data
    def _start_stream(self) -> None:
        if self._stream_thread is not None and self._stream_thread.is_alive():
            return
        self._streaming.set()
        self._stream_thread = threading.Thread(target=self._stream, name="dca1000-emu-data", daemon=True)
        self._stream_thread.start()

    def _stream(self) -> None:
        seq, count = 1, 0
        pacer = FramePacer(self.period_s)
        pending: bytes | None = None  # a packet held back to be sent after the next one (reordering)
        for frame in self.frames:
            if not self._streaming.is_set():
                break
            t0 = pacer.wait()
            packets = packetize(frame, self.payload_bytes, seq, count)
            n_pk = len(packets)
            seq, count = seq + n_pk, count + len(frame)
            for k, (pk_seq, pk_count, payload) in enumerate(packets):
                pkt = p.data_packet(pk_seq, pk_count, payload)
                if self.loss and self.rng.random() < self.loss:
                    self.dropped_packets += 1
                    continue
                if pending is None and self.reorder and self.rng.random() < self.reorder:
                    pending = pkt
                    continue
                self._send(pkt)
                if pending is not None:
                    self._send(pending)
                    pending = None
                if k % 64 == 63:  # spread the burst over the chirps' duration
                    lag = t0 + self.burst_s * (k + 1) / n_pk - time.monotonic()
                    if lag > 0:
                        time.sleep(lag)
            if pending is not None:
                self._send(pending)
                pending = None
            self.sent_frames += 1
            self.send_times_s.append(time.monotonic())
        self._streaming.clear()
        self.finished.set()

    def _send(self, pkt: bytes) -> None:
        try:
            self.data_sock.sendto(pkt, self.host)
            self.sent_packets += 1
        except OSError:
            self.dropped_packets += 1


def frames_from_capture(bin_path, cfg, loops: int = 1) -> Iterator[bytes]:
    """A capture's frames as DCA1000 byte strings (`loops` times over; 0: forever)."""
    from mmhri.radar.dca1000 import capture_frames, frame_to_words

    k = 0
    while loops == 0 or k < loops:
        for frame, _ in capture_frames(bin_path, cfg):
            yield frame_to_words(frame).tobytes()
        k += 1
