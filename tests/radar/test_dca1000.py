import warnings

import numpy as np
import pytest

from mmhri.errors import CaptureError
from mmhri.radar.dca1000 import (
    Dca1000File,
    Dca1000Writer,
    decode_chirps,
    encode_chirps,
    frame_to_words,
    open_capture,
    write_packet_records,
)


def _random_frames(cfg, n, rng):
    shape = (n, *cfg.frame_shape)
    re = rng.integers(-32768, 32768, size=shape, dtype=np.int64)
    im = rng.integers(-32768, 32768, size=shape, dtype=np.int64)
    return (re + 1j * im).astype(np.complex64)


def test_two_lane_layout_follows_the_design_formula(rng):
    n_rx, n_samples = 4, 8
    words = rng.integers(-32768, 32768, size=(1, 2 * n_rx * n_samples), dtype=np.int16)
    x = decode_chirps(words, n_rx, n_samples, lanes=2).reshape(-1)
    w = words.reshape(-1).astype(np.float32)
    k = np.arange(x.size // 2)
    np.testing.assert_array_equal(x[2 * k], w[4 * k] + 1j * w[4 * k + 2])
    np.testing.assert_array_equal(x[2 * k + 1], w[4 * k + 1] + 1j * w[4 * k + 3])
    # samples of RX0 first, then RX1
    assert decode_chirps(words, n_rx, n_samples)[0, 1, 0] == x[n_samples]


def test_four_lane_layout_interleaves_receivers_per_sample(rng):
    words = rng.integers(-32768, 32768, size=(1, 2 * 4 * 5), dtype=np.int16)
    x = decode_chirps(words, 4, 5, lanes=4)[0]  # [rx, samples]
    w = words[0].astype(np.float32).reshape(5, 2, 4)
    np.testing.assert_array_equal(x[2, 3], w[3, 0, 2] + 1j * w[3, 1, 2])


def test_iq_order_swaps_parts(rng):
    words = rng.integers(-32768, 32768, size=(2, 32), dtype=np.int16)
    iq = decode_chirps(words, 2, 8, iq_order="iq")
    qi = decode_chirps(words, 2, 8, iq_order="qi")
    np.testing.assert_array_equal(iq.real, qi.imag)


def test_samples_are_signed():
    words = np.array([[-1, -32768, 5, 32767]], dtype=np.int16)  # I0 I1 Q0 Q1
    x = decode_chirps(words, 1, 2)
    assert x[0, 0, 0] == -1 + 5j and x[0, 0, 1] == -32768 + 32767j


@pytest.mark.parametrize("lanes", [2, 4])
@pytest.mark.parametrize("iq_order", ["iq", "qi"])
def test_writer_reader_round_trip_is_bit_exact(tmp_path, small_cfg, rng, lanes, iq_order):
    frames = _random_frames(small_cfg, 3, rng)
    path = tmp_path / "adc_data.bin"
    with Dca1000Writer(path, lanes=lanes, iq_order=iq_order) as w:
        for f in frames:
            w.write(f)
    assert path.stat().st_size == 3 * small_cfg.bytes_per_frame
    with Dca1000File(path, small_cfg, lanes=lanes, iq_order=iq_order) as cap:
        assert cap.n_frames == 3 and not cap.packet_records
        got = np.stack(list(cap.iter_frames()))
    assert got.dtype == np.complex64
    np.testing.assert_array_equal(got, frames)
    # and the words themselves survive an encode/decode cycle
    chirps = frames[0].reshape(-1, small_cfg.n_rx, small_cfg.n_samples)
    np.testing.assert_array_equal(
        decode_chirps(encode_chirps(chirps, lanes, iq_order), small_cfg.n_rx, small_cfg.n_samples, lanes, iq_order),
        chirps,
    )


def _stream(cfg, n_frames, rng):
    frames = _random_frames(cfg, n_frames, rng)
    from mmhri.radar.dca1000 import frame_to_words

    return frames, b"".join(frame_to_words(f).astype("<i2").tobytes() for f in frames)


def test_dropped_packet_flags_exactly_its_frame(tmp_path, small_cfg, rng):
    fb = small_cfg.bytes_per_frame  # 16 * 3 * 4 * 64 * 4 = 49152 bytes
    frames, stream = _stream(small_cfg, 4, rng)
    payload = 1456
    # a packet wholly inside frame 2
    seq = next(
        k + 1 for k in range(len(stream) // payload) if k * payload >= 2 * fb + 100 and (k + 1) * payload <= 3 * fb
    )
    path = tmp_path / "adc_data_Raw_0.bin"
    write_packet_records(path, stream, payload, drop={seq})
    with Dca1000File(path, small_cfg) as cap:
        assert cap.packet_records
        assert cap.n_frames == 4
        assert cap.frame_complete.tolist() == [True, True, False, True]
        for i in (0, 1, 3):
            np.testing.assert_array_equal(cap.frame(i), frames[i])
        w = cap.frame_words(2).view(np.uint8)
        lo = (seq - 1) * payload - 2 * fb
        assert not w[lo : lo + payload].any()  # zero-filled gap
        np.testing.assert_array_equal(w[:lo], np.frombuffer(stream[2 * fb : 2 * fb + lo], np.uint8))


def test_packet_across_a_frame_boundary_flags_both_frames(tmp_path, small_cfg, rng):
    fb = small_cfg.bytes_per_frame
    _, stream = _stream(small_cfg, 3, rng)
    payload = 1456
    seq = fb // payload + 1  # the packet holding byte fb (fb is not a multiple of 1456)
    assert (seq - 1) * payload < fb < seq * payload
    path = tmp_path / "raw.bin"
    write_packet_records(path, stream, payload, drop={seq})
    with Dca1000File(path, small_cfg) as cap:
        assert cap.frame_complete.tolist() == [False, False, True]


def test_reordered_packets_land_where_they_belong(tmp_path, small_cfg, rng):
    from mmhri.radar.dca1000 import pack_record, packetize

    frames, stream = _stream(small_cfg, 2, rng)
    packets = packetize(stream)
    order = np.arange(len(packets))
    order[[3, 4]] = order[[4, 3]]
    order[[10, 17]] = order[[17, 10]]
    path = tmp_path / "raw.bin"
    path.write_bytes(b"".join(pack_record(*packets[i]) for i in order))
    with Dca1000File(path, small_cfg, packet_records=True) as cap:
        assert cap.frame_complete.all()
        np.testing.assert_array_equal(np.stack(list(cap.iter_frames())), frames)


def test_file_shorter_than_one_frame_is_an_error(tmp_path, small_cfg):
    path = tmp_path / "short.bin"
    path.write_bytes(b"\x00" * (small_cfg.bytes_per_frame - 4))
    with pytest.raises(CaptureError, match="shorter than one frame"):
        Dca1000File(path, small_cfg)
    empty = tmp_path / "empty.bin"
    empty.write_bytes(b"")
    with pytest.raises(CaptureError, match="0 bytes"):
        Dca1000File(empty, small_cfg)


def test_trailing_partial_frame_is_kept_zero_filled_and_flagged(tmp_path, small_cfg, rng):
    frames = _random_frames(small_cfg, 2, rng)
    path = tmp_path / "cut.bin"
    with Dca1000Writer(path) as w:
        for f in frames:
            w.write(f)
    with open(path, "ab") as f:
        f.write(b"\x01" * 1000)
    with pytest.warns(UserWarning, match=f"last frame is partial \\(1000 of {small_cfg.bytes_per_frame} bytes\\)"):
        cap = open_capture(path, small_cfg)
    with cap:
        assert cap.n_frames == 3 and cap.frame_complete.tolist() == [True, True, False]
        assert cap.frame_received[2] == pytest.approx(1000 / small_cfg.bytes_per_frame)
        np.testing.assert_array_equal(cap.frame(1), frames[1])
        words = cap.frame_words(2)
        assert (words[:500] == 0x0101).all() and (words[500:] == 0).all()  # what arrived, then zeros


def test_packet_record_capture_stopped_mid_frame_keeps_the_partial_frame(tmp_path, small_cfg, rng):
    frames = _random_frames(small_cfg, 2, rng)
    stream = np.concatenate([frame_to_words(f) for f in frames]).astype("<i2").tobytes()
    path = tmp_path / "rec.bin"
    write_packet_records(
        path, stream[: len(stream) - small_cfg.bytes_per_frame // 2]
    )  # Ctrl-C half way through frame 2
    with pytest.warns(UserWarning, match="last frame is partial"):
        cap = open_capture(path, small_cfg)
    with cap:
        assert cap.packet_records and cap.n_frames == 2 and cap.frame_complete.tolist() == [True, False]
        assert cap.frame_received[1] == pytest.approx(0.5)


def test_plain_file_is_not_mistaken_for_packet_records(tmp_path, small_cfg, rng):
    frames = _random_frames(small_cfg, 1, rng)
    path = tmp_path / "plain.bin"
    with Dca1000Writer(path) as w:
        w.write(frames[0])
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        with Dca1000File(path, small_cfg) as cap:
            assert not cap.packet_records


def test_a_capture_split_into_parts_reads_as_one(tmp_path, small_cfg, rng):
    """mmWave Studio and the DCA1000 CLI split big captures into NAME_0.bin, NAME_1.bin, ...:
    given the first part, the reader streams all of them (a frame may straddle two parts)."""
    frames = _random_frames(small_cfg, 3, rng)
    whole = tmp_path / "whole.bin"
    with Dca1000Writer(whole) as w:
        for f in frames:
            w.write(f)
    data = whole.read_bytes()
    cut = small_cfg.bytes_per_frame + 1000  # inside frame 1
    (tmp_path / "adc_data_Raw_0.bin").write_bytes(data[:cut])
    (tmp_path / "adc_data_Raw_1.bin").write_bytes(data[cut:])
    with Dca1000File(tmp_path / "adc_data_Raw_0.bin", small_cfg) as cap:
        assert len(cap.parts) == 2 and cap.n_frames == 3 and cap.frame_complete.all()
        np.testing.assert_array_equal(np.stack(list(cap.iter_frames())), frames)
    # packet records, split at a packet boundary: the same frames
    stream = b"".join(frame_to_words(f).astype("<i2").tobytes() for f in frames)
    write_packet_records(tmp_path / "rec.bin", stream)
    raw = (tmp_path / "rec.bin").read_bytes()
    first = 14 + 1456  # one whole record (header + payload)
    (tmp_path / "rec_0.bin").write_bytes(raw[: 3 * first])
    (tmp_path / "rec_1.bin").write_bytes(raw[3 * first :])
    with Dca1000File(tmp_path / "rec_0.bin", small_cfg) as cap:
        assert cap.packet_records and len(cap.parts) == 2 and cap.frame_complete.all()
        np.testing.assert_array_equal(np.stack(list(cap.iter_frames())), frames)
    # a later part given alone is read alone
    with Dca1000File(tmp_path / "adc_data_Raw_1.bin", small_cfg, packet_records=False) as cap:
        assert len(cap.parts) == 1
