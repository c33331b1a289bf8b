"""Frame sources of the live loop and the server's live feed (`FrameSource`), all handing over
`ReceivedFrame`s at the radar's frame rate (`radar.pacing.FramePacer`).

- `UdpSource`: a DCA1000 (or `mmhri radar emulate`): config commands, then the UDP stream;
- `FileSource`: a capture replayed in real time;
- `SimSource`: the simulator rendering a scripted person in real time.
"""

from __future__ import annotations

import threading
from collections.abc import Iterator
from pathlib import Path
from typing import Protocol

import numpy as np

from mmhri.radar.config import RadarConfig
from mmhri.radar.pacing import FramePacer
from mmhri.radar.udp_capture import Dca1000Client, ReceivedFrame, UdpFrameReceiver


class FrameSource(Protocol):
    """What the live loop and the server's live feed read radar frames from (all sources here)."""

    @property
    def records_packets(self) -> bool:
        """The source writes a packet record beside the capture (UDP only)."""
        ...

    @property
    def version(self) -> object:
        """The board's firmware version (None without a board)."""
        ...

    @property
    def stats(self) -> dict: ...

    def get(self, timeout_s: float) -> ReceivedFrame | None:
        """The next whole (or timed-out partial) frame, or None after `timeout_s`."""
        ...

    def close(self) -> list[ReceivedFrame]:
        """Stop; the frames still in flight."""
        ...


class UdpSource:
    def __init__(
        self,
        cfg: RadarConfig,
        host_ip: str,
        fpga_ip: str,
        data_port: int,
        config_port: int,
        fpga_config_port: int,
        record: Path | None = None,
        setup: bool = True,
        lanes: int = 2,
    ):
        self.cfg = cfg
        self.receiver = UdpFrameReceiver(cfg.bytes_per_frame, host_ip, data_port, record=record).start()
        self.client = Dca1000Client(fpga_ip, host_ip, config_port, fpga_config_port) if setup else None
        self.version = None
        if self.client is not None:
            try:
                self.version = self.client.setup(lanes)
                self.client.start_record()
            except Exception:
                self.close()
                raise
        self.records_packets = record is not None

    @property
    def stats(self) -> dict:
        return self.receiver.stats.as_dict()

    @property
    def last_packet_s(self) -> float | None:
        return self.receiver.last_packet_s

    def get(self, timeout_s: float) -> ReceivedFrame | None:
        return self.receiver.get(timeout_s)

    def close(self) -> list[ReceivedFrame]:
        """Stop the board, stop receiving; returns the frames still in flight (flushed)."""
        if self.client is not None:
            try:
                self.client.stop_record()
            except Exception:  # noqa: BLE001 - the board may already be gone; what was received matters
                pass
            self.client.close()
            self.client = None
        self.receiver.stop(flush=True)
        rest = []
        while (f := self.receiver.get(0)) is not None:
            rest.append(f)
        return rest


class _PacedSource:
    """Frames of an iterator handed over at the frame rate by a background thread."""

    records_packets = False

    def __init__(self, cfg: RadarConfig, frames: Iterator[tuple[np.ndarray, float]]):
        import queue

        self.cfg, self._frames = cfg, frames
        self._q: queue.Queue = queue.Queue(8)
        self._stop = threading.Event()
        self._th = threading.Thread(target=self._run, daemon=True)
        self._th.start()
        self.version = None

    @property
    def stats(self) -> dict:
        return {}

    def _run(self) -> None:
        from mmhri.radar.dca1000 import frame_to_words

        pacer = FramePacer(self.cfg.frame_period_s)
        for i, (frame, received) in enumerate(self._frames):
            if self._stop.is_set():
                return
            now = pacer.wait()
            missing = int(round((1.0 - float(received)) * self.cfg.bytes_per_frame))
            self._q.put(ReceivedFrame(i, frame_to_words(np.rint(frame)), missing == 0, missing, now, now))

    def get(self, timeout_s: float) -> ReceivedFrame | None:
        import queue

        try:
            return self._q.get(timeout=timeout_s)
        except queue.Empty:
            return None

    def close(self) -> list[ReceivedFrame]:
        """Stop the thread (draining the queue, so a blocked hand-over returns) and wait for it:
        the interpreter must not exit under a thread still rendering; returns the frames left."""
        self._stop.set()
        rest = []
        for _ in range(100):  # at most ~5 s (a frame being rendered finishes first)
            while (f := self.get(0)) is not None:
                rest.append(f)
            self._th.join(0.05)
            if not self._th.is_alive():
                break
        while (f := self.get(0)) is not None:
            rest.append(f)
        return rest


class FileSource(_PacedSource):
    def __init__(self, cfg: RadarConfig, bin_path: Path):
        from mmhri.radar.dca1000 import capture_frames

        super().__init__(cfg, capture_frames(bin_path, cfg))


class SimSource(_PacedSource):
    def __init__(self, cfg: RadarConfig, scene: str = "office-curtain", seed: int = 0):
        from mmhri.sim.capture import scripted_frames

        super().__init__(cfg, scripted_frames(cfg, scene, seed))
