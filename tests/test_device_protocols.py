"""Wire protocol decoders and encoders (CONTRACTS.md section 5), without a port."""

import numpy as np
import pytest

from magcal.device.emulator import simulation_config
from magcal.device.protocols import (
    FRAME_LEN,
    STREAMING_PROTOCOLS,
    crc16_ccitt_false,
    make_decoder,
    make_encoder,
)
from magcal.recording import ACC, GYR, MAG, TIME
from magcal.simulate import Simulator


def stream(protocol, n=300, seed=0, **encoder_options):
    """``n`` simulated samples of ``protocol``'s unit, as (frames, expected decoded rows)."""
    encoder = make_encoder(protocol, **encoder_options)
    sim = Simulator(simulation_config(encoder.sensor, 100.0), seed)
    t = np.arange(n) / 100.0
    s = sim.sample(t)
    frames = encoder.encode(t, s["gyr"], s["acc"], s["mag"])
    return frames, np.column_stack([t, s["gyr"], s["acc"], s["mag"]])


def feed_in_chunks(decoder, data, seed, max_chunk=64):
    rng = np.random.default_rng(seed)
    cuts = np.cumsum(rng.integers(1, max_chunk, len(data)))
    pieces = np.split(np.frombuffer(data, np.uint8), cuts[cuts < len(data)])
    return np.vstack([decoder.feed(p.tobytes()) for p in pieces])


def resolution(decoder):
    """One wire count in recording units (gyr, acc, mag), for comparing quantised values."""
    s = decoder.sensor
    return np.repeat([s.gyro_rad_s_per_lsb, s.accel_m_s2_per_lsb, 1 / s.mag_lsb_per_unit], 3)


def test_crc_is_ccitt_false():
    assert crc16_ccitt_false(b"123456789") == 0x29B1


def test_binary_frame_layout():
    frame = stream("binary-v1", n=1)[0][0]
    assert len(frame) == FRAME_LEN
    assert frame[:4] == bytes([0xA5, 0x5A, 24, 0x01])
    assert int.from_bytes(frame[28:30], "little") == crc16_ccitt_false(frame[2:28])


@pytest.mark.parametrize("protocol", STREAMING_PROTOCOLS)
@pytest.mark.parametrize("seed", [1, 2, 3])
def test_round_trip_with_random_chunking(protocol, seed):
    frames, expected = stream(protocol, seed=seed)
    decoder = make_decoder(protocol)
    rows = feed_in_chunks(decoder, b"".join(frames), seed)
    assert len(rows) == len(expected) == decoder.stats.frames
    np.testing.assert_allclose(rows[:, 1:], expected[:, 1:], rtol=1e-6,
                               atol=0.5 * resolution(decoder).max())
    if decoder.has_device_time:
        np.testing.assert_allclose(rows[:, 0], expected[:, 0], atol=1e-6)
    else:
        assert np.isnan(rows[:, 0]).all()
    assert decoder.stats.skipped_bytes == decoder.stats.malformed == decoder.stats.crc_errors == 0


def test_binary_is_exact_for_the_paper_unit():
    frames, expected = stream("binary-v1")
    rows = make_decoder("binary-v1").feed(b"".join(frames))
    np.testing.assert_allclose(rows, expected, rtol=0, atol=1e-9)


@pytest.mark.parametrize("line_end", [b"\r", b"\n", b"\r\n"])
@pytest.mark.parametrize("kind", ["Raw", "Uni"])
def test_motioncal_line_endings_and_kinds(line_end, kind):
    frames, expected = stream("motioncal", n=100, kind=kind, line_end=line_end)
    decoder = make_decoder("motioncal")
    rows = feed_in_chunks(decoder, b"".join(frames), seed=7, max_chunk=5)
    assert len(rows) == 100 and decoder.stats.malformed == 0
    atol = resolution(decoder) if kind == "Raw" else 1e-5 * np.abs(expected[:, 1:]).max(0)
    np.testing.assert_allclose(rows[:, 1:], expected[:, 1:], atol=atol.max(), rtol=1e-5)


def test_motioncal_keeps_one_kind_per_sample():
    raw, _ = stream("motioncal", n=10, kind="Raw")
    uni, _ = stream("motioncal", n=10, kind="Uni")
    decoder = make_decoder("motioncal")
    rows = decoder.feed(b"".join(r + u for r, u in zip(raw, uni, strict=False)))
    assert len(rows) == 10 and decoder.stats.ignored == 10 and decoder.stats.malformed == 0


@pytest.mark.parametrize("line", [b"Raw:1,2,3\n", b"Raw:1,2,3,4,5,6,7,8,x\n",
                                  b"Uni:nan,0,0,0,0,0,0,0,0\n", b"Cal1:0,0,0,0,0,0,0,0,0\n",
                                  b"hello\r\n"])
def test_motioncal_rejects_malformed_lines(line):
    good, _ = stream("motioncal", n=2)
    decoder = make_decoder("motioncal")
    rows = decoder.feed(good[0] + line + good[1])
    assert len(rows) == 2 and decoder.stats.malformed == 1


def test_csv_ignores_header_and_rejects_backward_time():
    frames, _ = stream("csv", n=3)
    decoder = make_decoder("csv")
    header = (",".join([TIME, *GYR, *ACC, *MAG]) + "\n").encode()
    rows = decoder.feed(header + frames[0] + frames[1] + frames[0] + frames[2])
    assert len(rows) == 3 and decoder.stats.ignored == 1 and decoder.stats.malformed == 1


@pytest.mark.parametrize("protocol", STREAMING_PROTOCOLS)
def test_garbage_and_corrupt_frames_are_counted_and_good_frames_kept(protocol):
    frames, expected = stream(protocol, n=400)
    encoder, rng = make_encoder(protocol), np.random.default_rng(5)
    corrupt = rng.random(len(frames)) < 0.1
    noisy = rng.random(len(frames)) < 0.1
    data = b"".join((encoder.garbage(rng) if n else b"") + (encoder.corrupt(f) if c else f)
                    for f, c, n in zip(frames, corrupt, noisy, strict=False))
    decoder = make_decoder(protocol)
    rows = feed_in_chunks(decoder, data, seed=5)
    np.testing.assert_allclose(rows[:, 1:], expected[~corrupt, 1:], rtol=1e-6,
                               atol=resolution(decoder).max())
    if protocol == "binary-v1":
        assert decoder.stats.crc_errors == corrupt.sum()
        assert decoder.stats.skipped_bytes >= 30 * corrupt.sum()
    else:  # each garbage burst is one rejected line (or a CSV comment, by chance)
        assert decoder.stats.malformed + decoder.stats.ignored == corrupt.sum() + noisy.sum()


def test_sequence_gaps_are_dropped_samples():
    frames, _ = stream("binary-v1", n=50)
    keep = np.ones(50, bool)
    keep[[3, 10, 11, 12, 40]] = False
    decoder = make_decoder("binary-v1")
    rows = decoder.feed(b"".join(f for f, k in zip(frames, keep, strict=False) if k))
    assert len(rows) == 45 and decoder.stats.dropped == 5
    np.testing.assert_allclose(rows[:, 0], np.flatnonzero(keep) / 100.0, atol=1e-6)


def test_sequence_and_clock_wrap_around():
    frames, expected = stream("binary-v1", n=40, first_seq=65530, first_t_us=2**32 - 150_000)
    del frames[8]  # a gap right across the u16 wrap (seq 65530 + 8 = 2)
    decoder = make_decoder("binary-v1")
    rows = decoder.feed(b"".join(frames))
    assert len(rows) == 39 and decoder.stats.dropped == 1 and decoder.stats.malformed == 0
    np.testing.assert_allclose(rows[:, 0], np.delete(expected[:, 0], 8), atol=1e-6)


def test_repeated_frame_is_rejected():
    frames, _ = stream("binary-v1", n=3)
    decoder = make_decoder("binary-v1")
    rows = decoder.feed(frames[0] + frames[1] + frames[1] + frames[2])
    assert len(rows) == 3 and decoder.stats.malformed == 1 and decoder.stats.dropped == 0


@pytest.mark.parametrize("protocol", STREAMING_PROTOCOLS)
def test_stream_that_stops_mid_frame(protocol):
    frames, _ = stream(protocol, n=20)
    data = b"".join(frames)
    decoder = make_decoder(protocol)
    rows = decoder.feed(data[: len(data) - len(frames[-1]) // 2])
    assert len(rows) == 19
    decoder.finish()
    assert decoder.stats.truncated == 1


def known_noise(protocol, rng, bursts):
    """Noise that cannot start a frame or a line of its own: letters only for text protocols
    (each burst a rejected line), bytes without 0xA5 (no sync) for binary-v1."""
    if protocol == "binary-v1":
        noise = [rng.integers(0, 0xA5, rng.integers(1, 60), dtype=np.uint8).tobytes()
                 for _ in range(bursts)]
        return noise, noise
    letters = [bytes(rng.choice(list(b"qwertzuiopasdfghjklyxcvbnm"), rng.integers(1, 60)))
               for _ in range(bursts)]
    return [w + b"\n" for w in letters], letters


@pytest.mark.parametrize("protocol", STREAMING_PROTOCOLS)
def test_injected_noise_is_accounted_for_byte_by_byte(protocol):
    frames, expected = stream(protocol, n=200)
    rng = np.random.default_rng(21)
    noise, counted = known_noise(protocol, rng, bursts=len(frames))
    where = rng.random(len(frames)) < 0.3
    data = b"".join((burst if w else b"") + f
                    for f, burst, w in zip(frames, noise, where, strict=True))
    decoder = make_decoder(protocol)
    rows = feed_in_chunks(decoder, data, seed=21)
    assert decoder.stats.frames == len(rows) == 200
    np.testing.assert_allclose(rows[:, 1:], expected[:, 1:], rtol=1e-6,
                               atol=resolution(decoder).max())
    injected = sum(len(c) for c, w in zip(counted, where, strict=False) if w)
    assert decoder.stats.skipped_bytes == injected
    if protocol != "binary-v1":
        assert decoder.stats.malformed == where.sum()


@pytest.mark.parametrize("protocol", STREAMING_PROTOCOLS)
def test_random_bytes_never_raise_and_the_stream_resynchronises(protocol):
    noise = np.random.default_rng(11).integers(0, 256, 200_000, dtype=np.uint8).tobytes()
    frames, expected = stream(protocol, n=50)
    decoder = make_decoder(protocol)
    rows = feed_in_chunks(decoder, noise + b"\n" + b"".join(frames), seed=11, max_chunk=4096)
    decoder.finish()
    # A valid frame inside the noise by chance is astronomically unlikely; all 50 after it.
    assert len(rows) == 50 and decoder.stats.truncated == 0
    np.testing.assert_allclose(rows[:, 1:], expected[:, 1:], rtol=1e-6,
                               atol=resolution(decoder).max())
    if protocol == "binary-v1":  # every byte is in a good frame or counted as skipped
        assert decoder.stats.skipped_bytes == len(noise) + 1


@pytest.mark.parametrize("protocol", STREAMING_PROTOCOLS)
def test_identification_between_samples_is_kept_and_counted(protocol):
    frames, expected = stream(protocol, n=60)
    encoder = make_encoder(protocol)
    hello = encoder.identify({"unit_id": "thigh L-03"})
    data = hello + b"".join(f + (hello if i % 20 == 19 else b"") for i, f in enumerate(frames))
    decoder = make_decoder(protocol)
    rows = feed_in_chunks(decoder, data, seed=3, max_chunk=7)  # splits every frame
    assert decoder.device_info == {"unit_id": "thigh L-03"}
    assert decoder.stats.info == 4 and len(rows) == 60
    assert decoder.stats.malformed == decoder.stats.crc_errors == decoder.stats.skipped_bytes == 0


def test_a_damaged_info_frame_is_rejected_and_the_samples_kept():
    frames, _ = stream("binary-v1", n=3)
    hello = bytearray(make_encoder("binary-v1").identify({"unit_id": "X1"}))
    hello[6] ^= 0x01  # one payload bit: the CRC must catch it
    decoder = make_decoder("binary-v1")
    rows = decoder.feed(frames[0] + bytes(hello) + frames[1] + frames[2])
    assert len(rows) == 3 and decoder.device_info == {} and decoder.stats.crc_errors == 1


def test_binary_info_frame_layout():
    frame = make_encoder("binary-v1").identify({"unit_id": "SIM-0003"})
    payload = b"unit_id=SIM-0003"
    assert frame[:4] == bytes([0xA5, 0x5A, len(payload), 0x02]) and frame[4:-2] == payload
    assert int.from_bytes(frame[-2:], "little") == crc16_ccitt_false(frame[2:-2])
