"""The DCA1000EVM Ethernet protocol (as TI's DCA1000 CLI and mmWave Studio speak it).

Config (UDP, host port 4096 <-> FPGA port 4096), little-endian:

    request:  0xA55A | command u16 | payload length u16 | payload | 0xEEAA
    reply:    0xA55A | command u16 | status u16 (0: success)     | 0xEEAA

Data (UDP, FPGA -> host port 4098), one packet per datagram:

    sequence number u32 (from 1) | byte count u48 (stream bytes sent before this one) | payload

Frames are not packet-aligned: a frame is the byte range [f * frame_bytes, (f + 1) * frame_bytes)
of the stream. Default addresses: FPGA 192.168.33.180, host 192.168.33.30.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass
from enum import IntEnum

HEADER, FOOTER = 0xA55A, 0xEEAA
CONFIG_PORT, DATA_PORT = 4096, 4098
FPGA_IP, HOST_IP = "192.168.33.180", "192.168.33.30"
DATA_HEADER_BYTES = 10
MAX_PAYLOAD_BYTES = 1456
REPLY = struct.Struct("<HHHH")


class Command(IntEnum):
    RESET_FPGA = 0x01
    RESET_AR_DEVICE = 0x02
    CONFIG_FPGA = 0x03
    CONFIG_EEPROM = 0x04
    START_RECORD = 0x05
    STOP_RECORD = 0x06
    START_PLAYBACK = 0x07
    STOP_PLAYBACK = 0x08
    SYSTEM_ALIVENESS = 0x09
    SYSTEM_ERROR = 0x0A
    CONFIG_RECORD = 0x0B  # "CONFIG_PACKET_DATA": packet size and inter-packet delay
    CONFIG_AR_DEVICE_DATA_MODE = 0x0C
    INIT_FPGA_PLAYBACK = 0x0D
    READ_FPGA_VERSION = 0x0E


# CONFIG_FPGA payload values
LOG_RAW, LOG_MULTI = 1, 2
LVDS_4_LANE, LVDS_2_LANE = 1, 2
TRANSFER_CAPTURE, TRANSFER_PLAYBACK = 1, 2
CAPTURE_SD_CARD, CAPTURE_ETHERNET = 1, 2
FORMAT_12_BIT, FORMAT_14_BIT, FORMAT_16_BIT = 1, 2, 3


class ProtocolError(ValueError):
    pass


def request(cmd: Command, payload: bytes = b"") -> bytes:
    return struct.pack("<HHH", HEADER, int(cmd), len(payload)) + payload + struct.pack("<H", FOOTER)


def parse_request(data: bytes) -> tuple[Command, bytes]:
    if len(data) < 8:
        raise ProtocolError(f"config packet of {len(data)} bytes is too short")
    head, cmd, n = struct.unpack_from("<HHH", data)
    if head != HEADER or len(data) != 8 + n or struct.unpack_from("<H", data, 6 + n)[0] != FOOTER:
        raise ProtocolError("config packet without the 0xA55A header / 0xEEAA footer or with a wrong length")
    try:
        return Command(cmd), data[6 : 6 + n]
    except ValueError:
        raise ProtocolError(f"unknown command 0x{cmd:02x}") from None


def reply(cmd: Command, status: int = 0) -> bytes:
    return REPLY.pack(HEADER, int(cmd), status, FOOTER)


def parse_reply(data: bytes) -> tuple[Command, int]:
    if len(data) != REPLY.size:
        raise ProtocolError(f"reply of {len(data)} bytes (expected {REPLY.size})")
    head, cmd, status, foot = REPLY.unpack(data)
    if head != HEADER or foot != FOOTER:
        raise ProtocolError("reply without the 0xA55A header / 0xEEAA footer")
    return Command(cmd), status


def fpga_config_payload(lanes: int = 2, log_mode: int = LOG_RAW, timeout_s: int = 30) -> bytes:
    """CONFIG_FPGA: raw logging, 2 (xWR18xx) or 4 LVDS lanes, LVDS capture, over Ethernet, 16-bit."""
    return bytes(
        [
            log_mode,
            LVDS_2_LANE if lanes == 2 else LVDS_4_LANE,
            TRANSFER_CAPTURE,
            CAPTURE_ETHERNET,
            FORMAT_16_BIT,
            timeout_s,
        ]
    )


def record_config_payload(packet_bytes: int = MAX_PAYLOAD_BYTES + DATA_HEADER_BYTES + 6, delay_us: int = 25) -> bytes:
    """CONFIG_RECORD: the data packet size (bytes, TI's default 1472 incl. headers) and the inter-packet delay."""
    return struct.pack("<HHH", packet_bytes, delay_us, 0)


@dataclass(frozen=True)
class FpgaVersion:
    major: int
    minor: int
    playback: bool

    @classmethod
    def from_status(cls, status: int) -> FpgaVersion:
        return cls(status & 0x7F, (status >> 7) & 0x7F, bool(status & 0x4000))

    def to_status(self) -> int:
        return (self.major & 0x7F) | ((self.minor & 0x7F) << 7) | (0x4000 if self.playback else 0)

    def __str__(self) -> str:
        return f"{self.major}.{self.minor}{' (playback)' if self.playback else ''}"


def data_packet(seq: int, byte_count: int, payload: bytes) -> bytes:
    return struct.pack("<I", seq) + (byte_count & 0xFFFFFFFFFFFF).to_bytes(6, "little") + payload


def parse_data_header(buf) -> tuple[int, int]:
    """(sequence number, byte count) of a data packet."""
    seq = int.from_bytes(buf[0:4], "little")
    return seq, int.from_bytes(buf[4:10], "little")
