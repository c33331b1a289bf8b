"""DCA1000 raw capture files: read (memory-mapped, frame by frame) and write.

Sample layouts (DESIGN.md), little-endian int16 words, complex sampling:

- ``lanes=2`` (xWR16xx/18xx, mmWave Studio "complex, 2 lanes"): words in groups of four
  ``[I0, I1, Q0, Q1]`` give samples ``x[2k] = w[4k] + j w[4k+2]``, ``x[2k+1] = w[4k+1] + j w[4k+3]``.
  Within a chirp all samples of RX0, then RX1, ...; chirps in transmit order (loop-major).
- ``lanes=4`` (xWR14xx): per sample ``[I_rx0 .. I_rx3, Q_rx0 .. Q_rx3]``.
- ``iq_order="qi"`` swaps the roles of the I and Q words (SDK firmware with SampleSwap).

Two file kinds:

- plain: the sample stream alone (mmWave Studio ``adc_data.bin``);
- packet records (TI's DCA1000 CLI raw mode): per UDP packet a 4-byte sequence number, a 4-byte
  payload length, a 6-byte byte count (bytes of the stream sent before this packet) and the payload.
  Gaps are zero-filled and the frames they touch are flagged incomplete; packets are placed by
  byte count, so reordered packets land where they belong.

Samples are signed int16, always (reading them as unsigned is a classic error of public scripts).
"""

from __future__ import annotations

import mmap
import os
import re
import struct
import warnings
from collections.abc import Collection, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np
from jaxtyping import Complex, Int

from mmhri.errors import CaptureError, MmhriError
from mmhri.radar.config import RadarConfig
from mmhri.radar.dca1000_protocol import MAX_PAYLOAD_BYTES

Lanes = Literal[2, 4]
IqOrder = Literal["iq", "qi"]
PACKET_HEADER = struct.Struct("<IIHI")  # seq, length, byte count split as low 16 + high 32 bits
PACKET_HEADER_BYTES = 14


# --------------------------------------------------------------------------- sample layouts
def _check_layout(lanes: int, iq_order: str) -> None:
    if lanes not in (2, 4):
        raise MmhriError(f"lanes must be 2 or 4, got {lanes}")
    if iq_order not in ("iq", "qi"):
        raise MmhriError(f"iq_order must be 'iq' or 'qi', got {iq_order!r}")


def decode_chirps(
    words: Int[np.ndarray, "chirps words"], n_rx: int, n_samples: int, lanes: Lanes = 2, iq_order: IqOrder = "iq"
) -> Complex[np.ndarray, "chirps rx samples"]:
    """int16 words [chirps, 2 * n_rx * n_samples] -> complex64 [chirps, rx, samples]."""
    _check_layout(lanes, iq_order)
    n_chirps = words.shape[0]
    first, second = (0, 1) if iq_order == "iq" else (1, 0)
    if lanes == 2:
        g = words.reshape(n_chirps, n_rx * n_samples // 2, 2, 2)  # [.., pair, I|Q, even|odd]
        out = np.empty((n_chirps, n_rx * n_samples // 2, 2), dtype=np.complex64)
        out.real = g[:, :, first, :]
        out.imag = g[:, :, second, :]
        return out.reshape(n_chirps, n_rx, n_samples)
    g = words.reshape(n_chirps, n_samples, 2, n_rx)  # [.., sample, I|Q, rx]
    out = np.empty((n_chirps, n_rx, n_samples), dtype=np.complex64)
    out.real = g[:, :, first, :].transpose(0, 2, 1)
    out.imag = g[:, :, second, :].transpose(0, 2, 1)
    return out


def encode_chirps(
    chirps: Complex[np.ndarray, "chirps rx samples"], lanes: Lanes = 2, iq_order: IqOrder = "iq"
) -> Int[np.ndarray, "chirps words"]:
    """complex [chirps, rx, samples] with integer parts -> int16 words [chirps, 2 * rx * samples].

    Values are rounded to the nearest integer and saturated to int16, as the ADC would.
    """
    _check_layout(lanes, iq_order)
    n_chirps, n_rx, n_samples = chirps.shape
    i16 = np.iinfo(np.int16)
    re = np.clip(np.rint(np.real(chirps)), i16.min, i16.max).astype(np.int16)
    im = np.clip(np.rint(np.imag(chirps)), i16.min, i16.max).astype(np.int16)
    first, second = (re, im) if iq_order == "iq" else (im, re)
    if lanes == 2:
        g = np.empty((n_chirps, n_rx * n_samples // 2, 2, 2), dtype=np.int16)
        g[:, :, 0, :] = first.reshape(n_chirps, -1, 2)
        g[:, :, 1, :] = second.reshape(n_chirps, -1, 2)
    else:
        g = np.empty((n_chirps, n_samples, 2, n_rx), dtype=np.int16)
        g[:, :, 0, :] = first.transpose(0, 2, 1)
        g[:, :, 1, :] = second.transpose(0, 2, 1)
    return g.reshape(n_chirps, -1)


def frame_to_words(
    frame: Complex[np.ndarray, "loops tx rx samples"], lanes: Lanes = 2, iq_order: IqOrder = "iq"
) -> Int[np.ndarray, " words"]:
    """complex [loops, tx, rx, samples] -> int16 words of one frame, in transmit order."""
    loops, n_tx, n_rx, n_samples = frame.shape
    return encode_chirps(frame.reshape(loops * n_tx, n_rx, n_samples), lanes, iq_order).ravel()


def words_to_frame(
    words: Int[np.ndarray, ...], cfg: RadarConfig, lanes: Lanes = 2, iq_order: IqOrder = "iq"
) -> Complex[np.ndarray, "loops tx rx samples"]:
    """int16 words of one frame -> complex64 [loops, tx, rx, samples]."""
    chirps = decode_chirps(words.reshape(cfg.n_loops * cfg.n_tx, -1), cfg.n_rx, cfg.n_samples, lanes, iq_order)
    return chirps.reshape(cfg.frame_shape)


# --------------------------------------------------------------------------- packet records
@dataclass(frozen=True)
class PacketIndex:
    """Where each packet's payload is: file offset, stream offset and length (int64 arrays), by stream offset."""

    file_offset: np.ndarray
    stream_offset: np.ndarray
    length: np.ndarray

    @property
    def stream_end(self) -> int:
        return int((self.stream_offset + self.length).max()) if self.length.size else 0

    def covered_bytes(self, start: np.ndarray, stop: np.ndarray) -> np.ndarray:
        """Bytes of the stream received in each interval [start, stop) (overlaps counted once)."""
        s, e = _merge_intervals(self.stream_offset, self.stream_offset + self.length)
        cum = np.concatenate([[0], np.cumsum(e - s)])

        def below(x: np.ndarray) -> np.ndarray:  # received bytes with stream offset < x
            i = np.searchsorted(s, x, side="right")  # intervals starting at or before x
            prev_end = np.where(i > 0, e[np.maximum(i - 1, 0)], 0)
            prev_start = np.where(i > 0, s[np.maximum(i - 1, 0)], 0)
            partial = np.where(i > 0, np.minimum(x, prev_end) - prev_start, 0)
            return cum[np.maximum(i - 1, 0)] * (i > 0) + partial

        return below(np.asarray(stop)) - below(np.asarray(start))


def _merge_intervals(start: np.ndarray, stop: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    order = np.argsort(start, kind="stable")
    s, e = start[order], stop[order]
    if s.size == 0:
        return s, e
    run_end = np.maximum.accumulate(e)
    new = np.concatenate([[True], s[1:] > run_end[:-1]])
    starts = s[new]
    group = np.cumsum(new) - 1
    ends = np.zeros(starts.size, dtype=e.dtype)
    np.maximum.at(ends, group, run_end)
    return starts, ends


def _read_header(buf, offset: int) -> tuple[int, int, int]:
    seq, length, bc_lo, bc_hi = PACKET_HEADER.unpack_from(buf, offset)
    return seq, length, bc_lo | (bc_hi << 16)


def looks_like_packet_records(buf) -> bool:
    """True when the file starts with two consistent DCA1000 packet records."""
    if len(buf) < PACKET_HEADER_BYTES:
        return False
    seq, length, count = _read_header(buf, 0)
    if not (0 < length <= 8192 and count == 0 and seq < 1 << 20):
        return False
    nxt = PACKET_HEADER_BYTES + length
    if len(buf) == nxt:
        return True
    if len(buf) < nxt + PACKET_HEADER_BYTES:
        return False
    seq2, length2, count2 = _read_header(buf, nxt)
    return seq2 == seq + 1 and count2 == length and 0 < length2 <= 8192


def index_packets(buf, source: str) -> PacketIndex:
    """Walk the packet records of a file; a truncated last packet keeps its received bytes."""
    size = len(buf)
    file_off, stream_off, lengths = [], [], []
    pos = 0
    while pos + PACKET_HEADER_BYTES <= size:
        _, length, count = _read_header(buf, pos)
        if length == 0 or length > 65536:
            raise CaptureError(f"{source}: corrupt packet record at byte {pos} (payload length {length})")
        payload = min(length, size - pos - PACKET_HEADER_BYTES)
        file_off.append(pos + PACKET_HEADER_BYTES)
        stream_off.append(count)
        lengths.append(payload)
        pos += PACKET_HEADER_BYTES + length
    order = np.argsort(np.asarray(stream_off, dtype=np.int64), kind="stable")
    return PacketIndex(
        file_offset=np.asarray(file_off, dtype=np.int64)[order],
        stream_offset=np.asarray(stream_off, dtype=np.int64)[order],
        length=np.asarray(lengths, dtype=np.int64)[order],
    )


# --------------------------------------------------------------------------- reader
def capture_parts(path: Path) -> list[Path]:
    """The files of one capture: `path` alone, or — for `NAME_0.bin` with a `NAME_1.bin` beside it —
    every consecutive part `NAME_0.bin`, `NAME_1.bin`, ... (mmWave Studio and TI's DCA1000 CLI split
    big captures, e.g. `adc_data_Raw_0.bin`, at their maximum file size)."""
    m = re.fullmatch(r"(.*_)0(\.bin)", path.name)
    if not m or not (path.parent / f"{m.group(1)}1{m.group(2)}").is_file():
        return [path]
    parts, k = [], 0
    while (part := path.parent / f"{m.group(1)}{k}{m.group(2)}").is_file():
        parts.append(part)
        k += 1
    return parts


class _Segments:
    """Read-only memory maps of one or more files, addressed as one byte sequence."""

    def __init__(self, files: list):
        self.maps = [
            mmap.mmap(f.fileno(), 0, access=mmap.ACCESS_READ) if os.fstat(f.fileno()).st_size else b"" for f in files
        ]
        sizes = [len(m) for m in self.maps]
        self.starts = np.concatenate([[0], np.cumsum(sizes)]).astype(np.int64)

    def __len__(self) -> int:
        return int(self.starts[-1])

    def read(self, offset: int, n: int) -> np.ndarray:
        """n bytes from `offset` (uint8, a copy), across file boundaries."""
        out = np.empty(n, np.uint8)
        done = 0
        while done < n:
            k = int(np.searchsorted(self.starts, offset + done, side="right")) - 1
            local = offset + done - int(self.starts[k])
            take = min(n - done, len(self.maps[k]) - local)
            out[done : done + take] = np.frombuffer(self.maps[k], np.uint8, count=take, offset=local)
            done += take
        return out

    def release_before(self, offset: int) -> None:
        """Let the kernel drop the pages before `offset` (memory stays flat on huge captures)."""
        if not hasattr(mmap, "MADV_DONTNEED"):
            return
        for k, m in enumerate(self.maps):
            end = min(offset - int(self.starts[k]), len(m)) // mmap.PAGESIZE * mmap.PAGESIZE
            if isinstance(m, mmap.mmap) and end > 0:
                m.madvise(mmap.MADV_DONTNEED, 0, end)

    def close(self) -> None:
        for m in self.maps:
            if isinstance(m, mmap.mmap):
                m.close()


class Dca1000File:
    """A raw capture read frame by frame through a read-only memory map.

    Args:
        path: the `.bin` file (`NAME_0.bin` of a capture split into parts reads all the parts as one).
        cfg: the radar configuration the capture was made with.
        lanes, iq_order: the sample layout (see module docstring).
        packet_records: "auto" (detect), True or False.

    Attributes:
        n_frames: frames in the file, a partial last one included (a capture stopped mid-frame).
        frame_complete: bool [n_frames]; False where packets were missing or the file ended.
        frame_received: float [n_frames]; the share of each frame's bytes present (the rest zero).
        tail_bytes: bytes of the partial last frame (0: the stream is whole frames); that frame
            is read zero-filled and flagged, never dropped.
    """

    def __init__(
        self,
        path: str | Path,
        cfg: RadarConfig,
        lanes: Lanes = 2,
        iq_order: IqOrder = "iq",
        packet_records: bool | str = "auto",
    ):
        _check_layout(lanes, iq_order)
        if not cfg.adc_complex:
            raise MmhriError("real ADC sampling is not supported by the DCA1000 reader; use adcCfg 2 1 (complex)")
        self.path = Path(path)
        self.cfg = cfg
        self.lanes: Lanes = lanes
        self.iq_order: IqOrder = iq_order
        self.frame_bytes = cfg.bytes_per_frame
        self.parts = capture_parts(self.path)
        self._files = []
        try:
            for part in self.parts:
                self._files.append(open(part, "rb"))
        except FileNotFoundError:
            self.close()
            raise MmhriError(f"{self.path}: no such file") from None
        except (IsADirectoryError, PermissionError) as e:
            self.close()
            raise MmhriError(f"{self.path}: cannot read ({e.strerror})") from None
        self._seg = _Segments(self._files)
        size = len(self._seg)
        if packet_records == "auto":
            packet_records = looks_like_packet_records(self._seg.maps[0])
        self.packet_records = bool(packet_records)
        if self.packet_records:
            try:  # records never span parts: each part is indexed, its offsets made global
                idx = [index_packets(m, str(part)) for m, part in zip(self._seg.maps, self.parts, strict=True)]
            except CaptureError:
                self.close()
                raise
            file_off = np.concatenate([i.file_offset + self._seg.starts[k] for k, i in enumerate(idx)])
            stream_off = np.concatenate([i.stream_offset for i in idx])
            order = np.argsort(stream_off, kind="stable")
            self._index = PacketIndex(
                file_off[order], stream_off[order], np.concatenate([i.length for i in idx])[order]
            )
            self._max_packet_bytes = int(self._index.length.max()) if self._index.length.size else 0
            stream_bytes = self._index.stream_end
        else:
            self._index = None
            stream_bytes = size
        whole = stream_bytes // self.frame_bytes
        self.tail_bytes = stream_bytes - whole * self.frame_bytes
        self.n_frames = whole + (self.tail_bytes > 0)
        self._stream_bytes = stream_bytes
        if whole == 0:
            self.close()
            raise CaptureError(
                f"{self.path}: {stream_bytes} bytes of samples, shorter than one frame of the config "
                f"({self.frame_bytes} bytes)"
            )
        if self._index is not None:  # packet records: what each frame received
            starts = np.arange(self.n_frames, dtype=np.int64) * self.frame_bytes
            got = self._index.covered_bytes(starts, starts + self.frame_bytes)
            self.frame_complete = got == self.frame_bytes
            self.frame_received = got / self.frame_bytes
        else:
            self.frame_received = np.ones(self.n_frames)
            self.frame_received[whole:] = self.tail_bytes / self.frame_bytes
            self.frame_complete = self.frame_received == 1.0

    # -- access
    def __len__(self) -> int:
        return self.n_frames

    def frame_words(self, i: int) -> np.ndarray:
        """int16 words of frame i (a copy; zero where packets were lost)."""
        if not 0 <= i < self.n_frames:
            raise IndexError(f"frame {i} out of range 0..{self.n_frames - 1}")
        a, b = i * self.frame_bytes, (i + 1) * self.frame_bytes
        if not self.packet_records:
            if b <= self._stream_bytes:
                return self._seg.read(a, self.frame_bytes).view("<i2")
            out = np.zeros(self.frame_bytes // 2, dtype="<i2")  # the partial last frame, zero-filled
            n = (self._stream_bytes - a) // 2
            out[:n] = self._seg.read(a, 2 * n).view("<i2")
            return out
        out = np.zeros(self.frame_bytes, dtype=np.uint8)
        idx = self._index
        assert idx is not None  # packet records (plain files returned above)
        lo = np.searchsorted(idx.stream_offset, a - self._max_packet_bytes, side="left")
        hi = np.searchsorted(idx.stream_offset, b, side="left")
        for k in range(lo, hi):
            s, n, f = int(idx.stream_offset[k]), int(idx.length[k]), int(idx.file_offset[k])
            s0, s1 = max(s, a), min(s + n, b)
            if s1 > s0:
                out[s0 - a : s1 - a] = self._seg.read(f + s0 - s, s1 - s0)
        return out.view("<i2")

    def frame(self, i: int) -> np.ndarray:
        """complex64 [loops, tx, rx, samples] of frame i."""
        return words_to_frame(self.frame_words(i), self.cfg, self.lanes, self.iq_order)

    def iter_frames(self, start: int = 0, stop: int | None = None) -> Iterator[np.ndarray]:
        """Frames in order; pages already read are released so memory stays flat on huge files."""
        stop = self.n_frames if stop is None else min(stop, self.n_frames)
        for i in range(start, stop):
            yield self.frame(i)
            self._release_before(i * self.frame_bytes)

    def _release_before(self, byte: int) -> None:
        if self._index is not None:
            byte = int(self._index.file_offset[max(np.searchsorted(self._index.stream_offset, byte) - 1, 0)])
        self._seg.release_before(byte)

    def close(self) -> None:
        if getattr(self, "_seg", None) is not None:
            self._seg.close()
        for f in self._files:
            f.close()

    def __enter__(self) -> Dca1000File:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def open_capture(path: str | Path, cfg: RadarConfig, **kw) -> Dca1000File:
    """Open a capture and warn (once) when its last frame is partial (read zero-filled, flagged)."""
    cap = Dca1000File(path, cfg, **kw)
    if cap.tail_bytes:
        warnings.warn(
            f"{cap.path}: the last frame is partial ({cap.tail_bytes} of {cap.frame_bytes} bytes): "
            f"zero-filled and flagged incomplete ({cap.n_frames} frames)",
            stacklevel=2,
        )
    return cap


# --------------------------------------------------------------------------- writers
class Dca1000Writer:
    """Appends frames to a plain capture file (the layout `Dca1000File` reads back bit-exactly)."""

    def __init__(self, path: str | Path, lanes: Lanes = 2, iq_order: IqOrder = "iq"):
        _check_layout(lanes, iq_order)
        self.path = Path(path)
        self.lanes: Lanes = lanes
        self.iq_order: IqOrder = iq_order
        self._f = open(self.path, "wb")
        self.n_frames = 0

    def write(self, frame: np.ndarray) -> None:
        """Append one frame, complex [loops, tx, rx, samples] (rounded to int16)."""
        self.write_words(frame_to_words(frame, self.lanes, self.iq_order))

    def write_words(self, words: np.ndarray) -> None:
        """Append one frame already in the file's int16 layout (e.g. as received from the board)."""
        np.asarray(words).astype("<i2", copy=False).tofile(self._f)
        self.n_frames += 1

    def flush(self) -> None:
        self._f.flush()

    def close(self) -> None:
        self._f.close()

    def __enter__(self) -> Dca1000Writer:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def capture_frames(path: str | Path, cfg: RadarConfig) -> Iterator[tuple[np.ndarray, float]]:
    """(frame, share of its bytes received) for every frame of a capture file, in order."""
    with open_capture(path, cfg) as cap:
        for i, frame in enumerate(cap.iter_frames()):
            yield frame, float(cap.frame_received[i])


def packetize(
    stream: bytes, payload_bytes: int = MAX_PAYLOAD_BYTES, first_seq: int = 1, bytes_before: int = 0
) -> list[tuple[int, int, bytes]]:
    """Split a byte stream as the DCA1000 does: [(sequence number, byte count before, payload)],
    numbered from `first_seq` and `bytes_before` (a stream sent in pieces, frame by frame)."""
    return [
        (first_seq + k, bytes_before + off, stream[off : off + payload_bytes])
        for k, off in enumerate(range(0, len(stream), payload_bytes))
    ]


def pack_record(seq: int, byte_count: int, payload: bytes) -> bytes:
    """One packet record of TI's DCA1000 CLI raw file: seq, length, 6-byte byte count, payload."""
    return PACKET_HEADER.pack(seq, len(payload), byte_count & 0xFFFF, byte_count >> 16) + payload


def write_packet_records(
    path: str | Path, stream: bytes, payload_bytes: int = MAX_PAYLOAD_BYTES, drop: Collection[int] = ()
) -> None:
    """Write `stream` as packet records, leaving out the packets whose sequence numbers are in `drop`."""
    with open(path, "wb") as f:
        for seq, count, payload in packetize(stream, payload_bytes):
            if seq not in drop:
                f.write(pack_record(seq, count, payload))
