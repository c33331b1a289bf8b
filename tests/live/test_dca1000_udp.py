"""DCA1000 over UDP on loopback: protocol, client, emulator, receiver, loss, reordering, overflow, recording."""

import socket
import time

import numpy as np
import pytest

from mmhri.radar import dca1000_protocol as p
from mmhri.radar.dca1000 import open_capture
from mmhri.radar.emulator import Dca1000Emulator
from mmhri.radar.profiles import load_profile
from mmhri.radar.udp_capture import Dca1000Client, Dca1000Error, UdpFrameReceiver

CFG = load_profile().replace(n_loops=4)  # 4 x 3 x 4 x 256 complex int16: 49152 bytes, 34 packets a frame
FRAME_BYTES = CFG.bytes_per_frame


def frames(n, seed=0):
    rng = np.random.default_rng(seed)
    return [rng.integers(-3000, 3000, FRAME_BYTES // 2, dtype=np.int16).tobytes() for _ in range(n)]


def stream(data, period=0.02, loss=0.0, reorder=0.0, seed=0, rcvbuf=16 << 20, burst_s=None, record=None, hold=2):
    rx = UdpFrameReceiver(
        FRAME_BYTES, "127.0.0.1", 0, rcvbuf_bytes=rcvbuf, hold_frames=hold, record=record, queue_frames=1000
    ).start()
    emu = Dca1000Emulator(
        iter(data), period, host_data_port=rx.address[1], loss=loss, reorder=reorder, seed=seed, burst_s=burst_s
    ).start()
    client = Dca1000Client("127.0.0.1", "127.0.0.1", 0, emu.config_address[1], timeout_s=1.0)
    version = client.setup()
    client.start_record()
    assert emu.finished.wait(30)
    time.sleep(0.2)
    client.stop_record()
    rx.stop(flush=True)
    got = []
    while (f := rx.get(0)) is not None:
        got.append(f)
    emu.close(), client.close()
    return got, rx.stats, emu, version


def test_protocol_packets_round_trip():
    cmd, payload = p.parse_request(p.request(p.Command.CONFIG_FPGA, p.fpga_config_payload(2)))
    assert cmd == p.Command.CONFIG_FPGA and payload == bytes(
        [1, 2, 1, 2, 3, 30]
    )  # raw, 2 lanes, capture, Ethernet, 16-bit
    assert p.parse_reply(p.reply(p.Command.START_RECORD, 0)) == (p.Command.START_RECORD, 0)
    v = p.FpgaVersion(2, 9, True)
    assert p.FpgaVersion.from_status(v.to_status()) == v
    pkt = p.data_packet(7, 123456789012, b"abc")
    assert p.parse_data_header(pkt) == (7, 123456789012) and pkt[10:] == b"abc"
    for bad in (
        b"\x5a\xa5\x03\x00\x00\x00\xab\xee",
        b"\x5a\xa5\x77\x00\x00\x00\xaa\xee",
        p.request(p.Command.RESET_FPGA)[:-1],
        b"xx",
    ):
        with pytest.raises(p.ProtocolError):
            p.parse_request(bad)


def test_client_setup_sequence_and_exact_frames_without_loss():
    data = frames(12)
    got, stats, emu, version = stream(data)
    assert str(version) == "2.9"
    assert emu.commands == [
        "SYSTEM_ALIVENESS",
        "READ_FPGA_VERSION",
        "RESET_FPGA",
        "CONFIG_FPGA",
        "CONFIG_RECORD",
        "START_RECORD",
        "STOP_RECORD",
    ]
    assert [f.index for f in got] == list(range(12)) and all(f.complete for f in got)
    assert all(f.words.tobytes() == data[f.index] for f in got)
    assert stats.lost_packets == 0 and stats.frames_complete == 12 and stats.packets == emu.sent_packets


def test_five_percent_loss_flags_frames_and_keeps_them_aligned():
    data = frames(30, seed=1)
    got, stats, emu, _ = stream(data, loss=0.05, seed=3)
    assert [f.index for f in got] == list(range(30))  # every frame handed over, in order
    assert stats.lost_packets == emu.dropped_packets > 0
    for f in got:
        ref = np.frombuffer(data[f.index], np.int16)
        received = f.words != 0
        assert np.array_equal(f.words[received], ref[received])  # no misaligned byte anywhere
        assert f.complete == (f.missing_bytes == 0) and (f.missing_bytes > 0) == (np.count_nonzero(f.words == 0) > 100)
    assert 0 < sum(not f.complete for f in got) < 30


def test_reordered_packets_land_where_they_belong():
    data = frames(15, seed=2)
    got, stats, _, _ = stream(data, reorder=0.1, seed=4)
    assert stats.reordered_packets > 10 and stats.lost_packets == 0
    assert all(f.complete and f.words.tobytes() == data[f.index] for f in got) and len(got) == 15


def _queued_bytes(sock: socket.socket) -> int:
    """Bytes of the next datagram waiting in the socket's kernel queue (0: none)."""
    import array
    import fcntl
    import termios

    buf = array.array("i", [0])
    fcntl.ioctl(sock.fileno(), termios.FIONREAD, buf)
    return buf[0]


def test_a_burst_larger_than_the_receive_buffer_is_counted():
    """20 frames in one unpaced burst while the receiver is not reading: the kernel keeps what its
    small buffer holds and drops the rest, and a frame sent once the receiver has drained the
    buffer shows the gap. Each step waits for the one before, so a loaded machine changes nothing."""
    import threading

    burst_sent, drained = threading.Event(), threading.Event()

    def frames():
        yield np.zeros(FRAME_BYTES * 20 // 2, np.int16).tobytes()
        burst_sent.set()  # asked for the next frame: the burst has left
        drained.wait(10)
        yield bytes(p.MAX_PAYLOAD_BYTES)  # one packet: the buffer the receiver drained holds it

    rx = UdpFrameReceiver(FRAME_BYTES, "127.0.0.1", 0, rcvbuf_bytes=4096, queue_frames=100)  # bound, not reading
    emu = Dca1000Emulator(frames(), 0.01, host_data_port=rx.address[1], burst_s=0.0).start()
    client = Dca1000Client("127.0.0.1", "127.0.0.1", 0, emu.config_address[1])
    client.start_record()
    assert burst_sent.wait(10)
    rx.start()
    deadline = time.monotonic() + 10
    while _queued_bytes(rx.sock) and time.monotonic() < deadline:
        time.sleep(0.01)
    drained.set()
    assert emu.finished.wait(10)
    while rx.stats.packets + rx.stats.kernel_dropped < emu.sent_packets and time.monotonic() < deadline + 10:
        time.sleep(0.01)  # every packet sent is received or counted dropped by the kernel
    rx.stop(flush=True)
    emu.close(), client.close()
    s = rx.stats
    assert s.lost_packets > 0 and s.frames_incomplete > 0
    assert s.kernel_dropped == s.lost_packets  # the kernel's own count of what it dropped agrees


def test_silent_board_and_busy_port_are_clear_errors():
    quiet = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    quiet.bind(("127.0.0.1", 0))
    client = Dca1000Client("127.0.0.1", "127.0.0.1", 0, quiet.getsockname()[1], timeout_s=0.2)
    with pytest.raises(Dca1000Error, match="no reply from the DCA1000 .* SYSTEM_ALIVENESS"):
        client.aliveness()
    client.close()
    with pytest.raises(Dca1000Error, match="cannot bind the DCA1000 config port"):
        Dca1000Client("127.0.0.1", "127.0.0.1", quiet.getsockname()[1], 1)
    quiet.close()


def test_recorded_packets_read_back_as_the_live_frames(tmp_path):
    data = frames(10, seed=5)
    rec = tmp_path / "adc_data.bin"
    got, stats, _, _ = stream(data, loss=0.03, seed=6, record=rec)
    with open_capture(rec, CFG) as cap:
        assert cap.n_frames == 10
        assert list(cap.frame_complete) == [f.complete for f in got]
        from mmhri.radar.dca1000 import frame_to_words

        for i, frame in enumerate(cap.iter_frames()):
            assert np.array_equal(frame_to_words(frame), got[i].words)


def _feed(rx, data, first_seq=1, first_frame=0, t=1.0):
    """Hand the packets of `data` (frames) to the receiver directly, as its thread would."""
    from mmhri.radar.dca1000 import packetize

    base = first_frame * FRAME_BYTES
    for seq, count, payload in packetize(b"".join(data)):
        rx._packet(memoryview(p.data_packet(first_seq + seq - 1, base + count, payload)), t)
    return first_seq + len(packetize(b"".join(data)))


def _drain(rx):
    out = []
    while (f := rx.get(0)) is not None:
        out.append(f)
    return out


def test_spoofed_packets_are_ignored_and_the_stream_goes_on():
    rx = UdpFrameReceiver(FRAME_BYTES, "127.0.0.1", 0, queue_frames=1000)
    try:
        data = frames(8)
        seq = _feed(rx, data[:4])
        t_before = rx.last_packet_s
        for spoof in (
            p.data_packet(seq, 2**47, b"\0" * 1456),
            p.data_packet(2**31, 5 * FRAME_BYTES, b"\0" * 64),
            b"\0" * 1600,
        ):
            rx._packet(memoryview(spoof), 99.0)
        assert rx.last_packet_s == t_before  # strays never keep the stall detector quiet
        _feed(rx, data[4:], first_seq=seq, first_frame=4)
        got = _drain(rx)
        assert [f.index for f in got] == list(range(8)) and all(f.complete for f in got)
        assert all(f.words.tobytes() == data[f.index] for f in got)
        assert rx.stats.malformed == 3 and rx.stats.lost_packets == 0 and rx.stats.frames_incomplete == 0
    finally:
        rx.stop(flush=False)


def test_receiver_locks_on_mid_stream_and_follows_a_restarted_board():
    rx = UdpFrameReceiver(FRAME_BYTES, "127.0.0.1", 0, queue_frames=1000, resync_packets=40)
    try:
        data = frames(10)
        _feed(rx, data[:6], first_seq=50_001, first_frame=3000)  # started long after the board
        got = _drain(rx)
        assert [f.index for f in got] == list(range(3000, 3006)) and rx.stats.lost_packets == 0
        _feed(rx, data[6:], first_seq=1, first_frame=0)  # the board restarted: counts from 0 again
        rx.stop(flush=True)
        got = _drain(rx)
        # 34 packets a frame: the 40th packet (frame 1) is where the receiver follows the new stream
        assert rx.stats.resyncs == 1 and rx.stats.malformed == 39 and [f.index for f in got] == [1, 2, 3]
        assert (
            not got[0].complete
            and got[0].received < 1
            and all(f.complete and f.words.tobytes() == data[6 + f.index] for f in got[1:])
        )
    finally:
        if rx.sock.fileno() >= 0:
            rx.stop(flush=False)


def test_partial_frames_carry_the_share_received():
    rx = UdpFrameReceiver(FRAME_BYTES, "127.0.0.1", 0, queue_frames=1000)
    try:
        from mmhri.radar.dca1000 import packetize

        data = frames(6)
        for seq, count, payload in packetize(b"".join(data)):
            if seq != 40:  # one packet of frame 1 lost
                rx._packet(memoryview(p.data_packet(seq, count, payload)), 1.0)
        got = {f.index: f for f in _drain(rx)}
        assert not got[1].complete and got[1].received == pytest.approx(1 - 1456 / FRAME_BYTES)
        assert got[0].received == 1.0 and got[2].received == 1.0 and rx.stats.lost_packets == 1
    finally:
        rx.stop(flush=False)
