"""Live capture from a DCA1000 over Ethernet: the config client and the data receiver.

`Dca1000Client` sends the config commands (RESET_FPGA, CONFIG_FPGA, CONFIG_RECORD, START/STOP
_RECORD, SYSTEM_ALIVENESS, READ_FPGA_VERSION) and checks every reply; a silent or failing board
is one clear error saying what to check.

`UdpFrameReceiver` reads the data stream in its own thread with a large receive buffer and
rebuilds frames by byte count (frames are not packet-aligned): a frame is handed over when all
its bytes have arrived, or — flagged incomplete, gaps zero-filled — once packets `hold_frames`
frames later arrive (so reordered packets still land where they belong). Counters: packets,
lost (sequence gaps), late (arrived after their frame was handed over), duplicates, drops by a
full kernel buffer (Linux SO_RXQ_OVFL), frames complete / incomplete / dropped because the
consumer fell behind. Optionally every packet is recorded as it arrived (TI's packet-record file,
which `mmhri radar process` reads, zero-filling the same gaps).

The receiver trusts no packet: it locks onto the stream at the first packet, and a packet whose
sequence number or byte count lies outside a window around the stream (`max_ahead_frames`) — a
spoofed, corrupt or stray datagram — is counted as malformed and ignored, so it can neither
fast-forward the frame counter nor keep the stall detector quiet (`last_packet_s` moves only for
packets of the stream). A board that restarted (byte counts from 0 again) is followed once
`resync_packets` consecutive, self-consistent packets say so.
"""

from __future__ import annotations

import queue
import socket
import struct
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from mmhri.errors import MmhriError
from mmhri.radar import dca1000_protocol as p
from mmhri.radar.dca1000 import pack_record

SO_RXQ_OVFL = getattr(socket, "SO_RXQ_OVFL", 40)  # Linux: ancillary count of packets the kernel dropped


class Dca1000Error(MmhriError):
    pass


class Dca1000Client:
    def __init__(
        self,
        fpga_ip: str = p.FPGA_IP,
        host_ip: str = p.HOST_IP,
        host_config_port: int = p.CONFIG_PORT,
        fpga_config_port: int = p.CONFIG_PORT,
        timeout_s: float = 1.0,
    ):
        self.fpga = (fpga_ip, fpga_config_port)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            self.sock.bind((host_ip, host_config_port))
        except OSError as e:
            self.sock.close()
            raise Dca1000Error(
                f"cannot bind the DCA1000 config port {host_ip}:{host_config_port} ({e.strerror}): is this host's "
                f"Ethernet set to {host_ip}, and no other capture tool (mmWave Studio, DCA1000EVM_CLI) running?"
            ) from None
        self.sock.settimeout(timeout_s)
        self.timeout_s = timeout_s

    def command(self, cmd: p.Command, payload: bytes = b"") -> int:
        """Send one command; returns the reply's status field (raises on silence or failure)."""
        self.sock.sendto(p.request(cmd, payload), self.fpga)
        try:
            data, _ = self.sock.recvfrom(64)
        except TimeoutError:
            raise Dca1000Error(
                f"no reply from the DCA1000 at {self.fpga[0]}:{self.fpga[1]} to {cmd.name} within {self.timeout_s:g} "
                "s: "
                "check the Ethernet cable, the board's power and that its FPGA has booted (DONE LED)"
            ) from None
        try:
            got, status = p.parse_reply(data)
        except p.ProtocolError as e:
            raise Dca1000Error(f"malformed reply from the DCA1000 to {cmd.name}: {e}") from None
        if got != cmd:
            raise Dca1000Error(f"the DCA1000 answered {got.name} to {cmd.name}")
        if cmd != p.Command.READ_FPGA_VERSION and status != 0:
            raise Dca1000Error(f"the DCA1000 refused {cmd.name} (status {status})")
        return status

    def aliveness(self) -> None:
        self.command(p.Command.SYSTEM_ALIVENESS)

    def fpga_version(self) -> p.FpgaVersion:
        return p.FpgaVersion.from_status(self.command(p.Command.READ_FPGA_VERSION))

    def reset_fpga(self) -> None:
        self.command(p.Command.RESET_FPGA)

    def configure_fpga(self, lanes: int = 2) -> None:
        self.command(p.Command.CONFIG_FPGA, p.fpga_config_payload(lanes))

    def configure_record(self, delay_us: int = 25) -> None:
        self.command(p.Command.CONFIG_RECORD, p.record_config_payload(delay_us=delay_us))

    def start_record(self) -> None:
        self.command(p.Command.START_RECORD)

    def stop_record(self) -> None:
        self.command(p.Command.STOP_RECORD)

    def setup(self, lanes: int = 2) -> p.FpgaVersion:
        """Aliveness, version, reset, raw-mode FPGA config, record config: ready to START_RECORD."""
        self.aliveness()
        version = self.fpga_version()
        self.reset_fpga()
        self.configure_fpga(lanes)
        self.configure_record()
        return version

    def close(self) -> None:
        self.sock.close()


@dataclass
class ReceivedFrame:
    index: int
    words: np.ndarray  # int16, one frame in the DCA1000 layout
    complete: bool
    missing_bytes: int
    t_last_packet_s: float  # time.monotonic() of the frame's last packet
    t_emit_s: float

    @property
    def received(self) -> float:
        """Share of the frame's bytes that arrived (the rest is zero-filled)."""
        return 1.0 - self.missing_bytes / max(2 * self.words.size, 1)


@dataclass
class CaptureStats:
    packets: int = 0
    bytes: int = 0
    lost_packets: int = 0
    late_packets: int = 0
    duplicate_packets: int = 0
    reordered_packets: int = 0
    kernel_dropped: int = 0
    frames_complete: int = 0
    frames_incomplete: int = 0
    frames_dropped_consumer: int = 0
    malformed: int = 0  # too short, too long, or outside the stream's window (ignored)
    resyncs: int = 0

    def as_dict(self) -> dict:
        return dict(self.__dict__)


@dataclass
class _Partial:
    buf: bytearray
    covered: int = 0
    starts: set = field(default_factory=set)
    t_last: float = 0.0


class UdpFrameReceiver:
    def __init__(
        self,
        frame_bytes: int,
        host_ip: str = p.HOST_IP,
        data_port: int = p.DATA_PORT,
        rcvbuf_bytes: int = 16 << 20,
        hold_frames: int = 2,
        queue_frames: int = 32,
        record: Path | None = None,
        max_ahead_frames: int = 16,
        resync_packets: int = 64,
    ):
        self.frame_bytes, self.hold_frames = frame_bytes, hold_frames
        self.max_ahead_frames, self.resync_packets = max_ahead_frames, resync_packets
        self._window_packets = max_ahead_frames * (-(-frame_bytes // p.MAX_PAYLOAD_BYTES))
        self._synced = False
        self._seq0 = 0  # sequence number before the first packet of the stream
        self._stray: tuple[int, int, int] | None = None  # last out-of-window packet: seq, byte count, length
        self._stray_run = 0
        self._lost0 = self._good0 = 0
        self._record = open(record, "wb", buffering=1 << 20) if record is not None else None
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, rcvbuf_bytes)
        try:
            self.sock.setsockopt(socket.SOL_SOCKET, SO_RXQ_OVFL, 1)
            self._ovfl = True
        except OSError:
            self._ovfl = False
        try:
            self.sock.bind((host_ip, data_port))
        except OSError as e:
            self.sock.close()
            if self._record is not None:
                self._record.close()
            raise Dca1000Error(f"cannot bind the DCA1000 data port {host_ip}:{data_port} ({e.strerror})") from None
        self.address = self.sock.getsockname()
        self.rcvbuf_bytes = self.sock.getsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF)
        self.sock.settimeout(0.05)
        self.frames: queue.Queue[ReceivedFrame] = queue.Queue(queue_frames)
        self.stats = CaptureStats()
        self._partial: dict[int, _Partial] = {}
        self._next = 0  # next frame index to hand over
        self._newest = -1
        self._max_seq = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="dca1000-rx", daemon=True)
        self.last_packet_s: float | None = None

    def start(self) -> UdpFrameReceiver:
        self._thread.start()
        return self

    def get(self, timeout_s: float | None = None) -> ReceivedFrame | None:
        try:
            return self.frames.get(timeout=timeout_s)
        except queue.Empty:
            return None

    def stop(self, flush: bool = True) -> None:
        """Stop receiving; `flush` hands over the frames still being assembled (incomplete)."""
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(5)
        if flush:
            while self._partial:
                self._emit(min(self._partial), force=True)
        if self._record is not None:
            self._record.close()
            self._record = None
        self.sock.close()

    # ------------------------------------------------------------------ receive thread
    def _run(self) -> None:
        buf = bytearray(65536)
        view = memoryview(buf)
        anc = socket.CMSG_SPACE(4)
        while not self._stop.is_set():
            try:
                if self._ovfl:
                    n, ancdata, _, _ = self.sock.recvmsg_into([buf], anc)
                    for level, typ, data in ancdata:
                        if level == socket.SOL_SOCKET and typ == SO_RXQ_OVFL and len(data) >= 4:
                            self.stats.kernel_dropped = struct.unpack("<I", data[:4])[0]
                else:
                    n = self.sock.recv_into(buf)
            except TimeoutError:
                continue
            except OSError:
                if self._stop.is_set():
                    break
                raise
            self._packet(view[:n], time.monotonic())

    def _in_window(self, seq: int, count: int) -> bool:
        """Whether a packet belongs to the stream: near the newest sequence number and the frame
        being assembled, widened by what the kernel reports it dropped since the last packet."""
        dropped = max(0, self.stats.kernel_dropped - self._kernel_seen)
        ahead_frames = self.max_ahead_frames + -(-dropped * p.MAX_PAYLOAD_BYTES // self.frame_bytes)
        f = count // self.frame_bytes
        return (
            -self._window_packets <= seq - self._max_seq <= self._window_packets + dropped
            and self._next - self.max_ahead_frames <= f <= self._next + ahead_frames
        )

    def _sync(self, seq: int, count: int) -> None:
        """Lock onto the stream at this packet (the first one, or a restarted board)."""
        self._partial.clear()
        self._next = count // self.frame_bytes
        self._newest = self._next - 1
        self._seq0 = self._max_seq = seq - 1
        self._lost0 = self.stats.lost_packets
        self._good0 = self.stats.packets - self.stats.duplicate_packets
        self._synced = True

    def _packet(self, pkt: memoryview, now: float) -> None:
        if not p.DATA_HEADER_BYTES < len(pkt) <= p.DATA_HEADER_BYTES + p.MAX_PAYLOAD_BYTES:
            self.stats.malformed += 1
            return
        seq, count = p.parse_data_header(pkt)
        payload = pkt[p.DATA_HEADER_BYTES :]
        n = len(payload)
        if not self._synced:
            self._sync(seq, count)
        elif not self._in_window(seq, count):
            self.stats.malformed += 1
            prev = self._stray
            self._stray_run = (
                self._stray_run + 1 if prev is not None and seq == prev[0] + 1 and count == prev[1] + prev[2] else 1
            )
            self._stray = (seq, count, n)
            if self._stray_run < self.resync_packets:
                return
            self.stats.resyncs += 1
            self.stats.malformed -= 1  # this one is taken: the stream restarts here
            self._sync(seq, count)
        self._stray_run = 0
        self._kernel_seen = self.stats.kernel_dropped
        self.stats.packets += 1
        self.stats.bytes += n
        self.last_packet_s = now
        if seq > self._max_seq:
            self._max_seq = seq
        else:
            self.stats.reordered_packets += 1
        if self._record is not None:
            self._record.write(pack_record(seq, count, bytes(payload)))
        fb = self.frame_bytes
        f0, f1 = count // fb, (count + n - 1) // fb
        for f in range(f0, f1 + 1):
            if f < self._next:
                self.stats.late_packets += 1
                continue
            lo, hi = max(count, f * fb), min(count + n, (f + 1) * fb)
            part = self._partial.get(f)
            if part is None:
                part = self._partial[f] = _Partial(bytearray(fb))
            if lo in part.starts:
                self.stats.duplicate_packets += 1
                continue
            part.starts.add(lo)
            part.buf[lo - f * fb : hi - f * fb] = payload[lo - count : hi - count]
            part.covered += hi - lo
            part.t_last = now
            self._newest = max(self._newest, f)
        while self._next in self._partial and (
            self._partial[self._next].covered >= fb or self._newest >= self._next + self.hold_frames
        ):
            self._emit(self._next)
        while self._newest >= self._next + self.hold_frames and self._next not in self._partial:
            self._emit(self._next, force=True)  # a frame of which not one packet arrived

    def _emit(self, f: int, force: bool = False) -> None:
        part = self._partial.pop(f, None) or _Partial(bytearray(self.frame_bytes))
        complete = part.covered >= self.frame_bytes
        if complete:
            self.stats.frames_complete += 1
        else:
            self.stats.frames_incomplete += 1
        self._next = f + 1
        good = self.stats.packets - self.stats.duplicate_packets - self._good0
        self.stats.lost_packets = self._lost0 + max(0, self._max_seq - self._seq0 - good)
        frame = ReceivedFrame(
            f,
            np.frombuffer(part.buf, np.int16),
            complete,
            self.frame_bytes - part.covered,
            part.t_last,
            time.monotonic(),
        )
        try:
            self.frames.put_nowait(frame)
        except queue.Full:
            self.stats.frames_dropped_consumer += 1
