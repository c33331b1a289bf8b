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
    rx = UdpFrameReceiver(FRAME_BYTES, "127.0.0.1", 0, rcvbuf_bytes=rcvbuf, hold_frames=hold, record=record, queue_frames=1000).start()
    emu = Dca1000Emulator(iter(data), period, host_data_port=rx.address[1], loss=loss, reorder=reorder, seed=seed, burst_s=burst_s).start()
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
    assert cmd == p.Command.CONFIG_FPGA and payload == bytes([1, 2, 1, 2, 3, 30])  # raw, 2 lanes, capture, Ethernet, 16-bit
    assert p.parse_reply(p.reply(p.Command.START_RECORD, 0)) == (p.Command.START_RECORD, 0)
    v = p.FpgaVersion(2, 9, True)
    assert p.FpgaVersion.from_status(v.to_status()) == v
    pkt = p.data_packet(7, 123456789012, b"abc")
    assert p.parse_data_header(pkt) == (7, 123456789012) and pkt[10:] == b"abc"
    for bad in (b"\x5a\xa5\x03\x00\x00\x00\xab\xee", b"\x5a\xa5\x77\x00\x00\x00\xaa\xee", p.request(p.Command.RESET_FPGA)[:-1], b"xx"):
        with pytest.raises(p.ProtocolError):
            p.parse_request(bad)


def test_client_setup_sequence_and_exact_frames_without_loss():
    data = frames(12)
    got, stats, emu, version = stream(data)
    assert str(version) == "2.9"
    assert emu.commands == ["SYSTEM_ALIVENESS", "READ_FPGA_VERSION", "RESET_FPGA", "CONFIG_FPGA", "CONFIG_RECORD", "START_RECORD", "STOP_RECORD"]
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


def test_a_burst_larger_than_the_receive_buffer_is_counted():
    big = [np.zeros(FRAME_BYTES * 20 // 2, np.int16).tobytes()]  # 20 frames in one unpaced burst
    rx = UdpFrameReceiver(FRAME_BYTES, "127.0.0.1", 0, rcvbuf_bytes=4096, queue_frames=100).start()
    emu = Dca1000Emulator(iter(big), 0.01, host_data_port=rx.address[1], burst_s=0.0).start()
    client = Dca1000Client("127.0.0.1", "127.0.0.1", 0, emu.config_address[1])
    client.start_record()
    assert emu.finished.wait(10)
    time.sleep(0.2)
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
