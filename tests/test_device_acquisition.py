"""Acquisition, recording and the emulated unit over a real pseudo-terminal (no mocks)."""

import json
import time

import numpy as np
import pytest

from magcal.device.acquisition import Acquisition, NominalClock, SampleBuffer
from magcal.device.emulator import EmulatedUnit, SampleSource
from magcal.device.protocols import STREAMING_PROTOCOLS, make_decoder, make_encoder
from magcal.device.writer import meta_path_for
from magcal.errors import InputError
from magcal.recording import load_recording

RATE = 200.0


def expected_stream(acq: Acquisition, n: int, seed: int) -> np.ndarray:
    """What the emulated unit sent, decoded: the same source, encoder and decoder, no port."""
    encoder = make_encoder(acq.protocol, acq.sensor)
    frames = encoder.encode(*SampleSource(acq.sensor, acq.rate_hz, seed).take(n))
    return make_decoder(acq.protocol, acq.sensor).feed(b"".join(frames))


def events(acq: Acquisition) -> list:
    out = []
    while not acq.events.empty():
        out.append(acq.events.get_nowait())
    return out


@pytest.mark.parametrize("protocol", STREAMING_PROTOCOLS)
def test_every_sample_arrives_intact_over_a_pty(protocol):
    acq = Acquisition.simulated(protocol, RATE, seconds=1.0, seed=4)
    with acq:
        assert acq.wait(5.0)
    samples, unit = acq.buffer.drain(), acq.emulator
    assert len(samples) == unit.stats.sent == RATE and acq.stats.samples == RATE
    expected = expected_stream(acq, len(samples), seed=4)
    got = np.column_stack([samples.gyr, samples.acc, samples.mag])
    np.testing.assert_array_equal(got, expected[:, 1:])
    np.testing.assert_allclose(samples.time, np.arange(len(samples)) / RATE, atol=1e-6)
    assert acq.stats.crc_errors == acq.stats.malformed == acq.stats.dropped == 0
    kinds = [e.kind for e in events(acq)]
    assert kinds == ["connected", "disconnected"]


def test_injected_faults_are_counted_and_good_frames_kept():
    acq = Acquisition.simulated("binary-v1", 500.0, seconds=1.0, seed=9, garbage=0.05,
                                drop=0.05, bad_crc=0.05)
    with acq:
        assert acq.wait(5.0)
    unit, stats = acq.emulator.stats, acq.stats
    assert unit.corrupted > 0 and unit.dropped > 0 and unit.garbage_bursts > 0
    assert stats.samples == unit.sent - unit.corrupted
    assert stats.crc_errors == unit.corrupted
    # Sequence gaps: frames never sent plus frames rejected; one before the first or after
    # the last good frame leaves no gap.
    assert 0 <= unit.dropped + unit.corrupted - stats.dropped <= 2
    assert stats.skipped_bytes >= unit.garbage_bytes


def test_recording_survives_an_unplug(tmp_path):
    path = tmp_path / "rec.csv"
    acq = Acquisition.simulated("binary-v1", RATE, unplug_after=1.0, seed=2)
    acq.record_to(path)
    acq.start()
    assert acq.wait(5.0)
    acq.stop()
    (event,) = [e for e in events(acq) if e.kind == "disconnected"]
    assert event.cause
    recording = load_recording(path)
    assert len(recording) == acq.emulator.stats.sent == acq.stats.samples
    np.testing.assert_array_equal(recording.mag, acq.buffer.latest(len(recording)).mag)
    side = json.loads(meta_path_for(path).read_text())
    assert side["ended"].startswith("disconnected") and side["samples"] == len(recording)
    assert side["acquisition"]["truncated"] == 1  # the half frame sent at the unplug
    assert recording.meta["protocol"] == "binary-v1" and recording.meta["sensor"] == "kondo-paper"


def test_recording_is_loadable_while_it_is_written(tmp_path):
    path = tmp_path / "live.csv"
    acq = Acquisition.simulated("motioncal", RATE, seed=1)
    acq.record_to(path)
    with acq:
        deadline = time.monotonic() + 5.0
        while acq.stats.samples < 1.5 * RATE and time.monotonic() < deadline:
            time.sleep(0.05)
        time.sleep(1.1)  # longer than the writer's flush interval
        live = load_recording(path)
        assert len(live) >= 1.5 * RATE
        assert json.loads(meta_path_for(path).read_text())["ended"] is None
    assert json.loads(meta_path_for(path).read_text())["ended"] == "stopped"
    assert [e.kind for e in events(acq)] == ["connected", "stopped"]


def test_reconnect_after_unplug(tmp_path):
    link = tmp_path / "unit"
    with EmulatedUnit("csv", RATE, seconds=0.3, link=link):
        acq = Acquisition(str(link), "csv", rate_hz=RATE)
        acq.start()
        assert acq.wait(5.0)
    assert [e.kind for e in events(acq)] == ["connected", "disconnected"]
    first = acq.stats.samples
    with EmulatedUnit("csv", RATE, seconds=0.3, link=link, seed=1):
        acq.start()
        assert acq.wait(5.0)
    assert first > 0 and acq.stats.samples > 0
    assert [e.kind for e in events(acq)] == ["connected", "disconnected"]
    assert not link.exists()


def test_bad_port_is_one_clear_error():
    with pytest.raises(InputError, match="cannot open port /nonexistent/tty"):
        Acquisition("/nonexistent/tty", "binary-v1").start()


def test_sample_buffer_keeps_the_latest_and_counts_overruns():
    buffer = SampleBuffer(10)
    rows = np.arange(13 * 11, dtype=float).reshape(13, 11)
    buffer.push(rows[:7])
    np.testing.assert_array_equal(buffer.latest(3).time, rows[4:7, 0])
    buffer.push(rows[7:])
    drained = buffer.drain()
    np.testing.assert_array_equal(drained.time, rows[3:, 0])
    np.testing.assert_array_equal(drained.mag, rows[3:, 7:10])
    assert buffer.overruns == 3 and len(buffer.drain()) == 0 and buffer.total == 13


def test_nominal_clock_reanchors_after_a_stall():
    clock = NominalClock(100.0, stall_s=0.5)
    first = clock.stamp(10, arrival=50.0)
    np.testing.assert_allclose(first, np.arange(10) / 100)
    steady = clock.stamp(10, arrival=50.1)
    np.testing.assert_allclose(steady, np.arange(10, 20) / 100)
    after_stall = clock.stamp(2, arrival=53.0)
    np.testing.assert_allclose(after_stall, [3.08, 3.09])
    assert np.all(np.diff(np.concatenate([first, steady, after_stall])) > 0)
