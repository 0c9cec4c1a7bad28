"""Several units at once: emulated units side by side, identified in their streams, recorded
by ``magcal record --port ... --port ... -o DIR`` (in-process) over ptys and over the loopback
socket transport that systems without ptys use."""

import json
import math
import threading

import numpy as np
import pytest

from magcal.cli import main
from magcal.device import emulator as emulator_module
from magcal.device.emulator import (
    TRANSPORT_ENV,
    EmulatedUnit,
    SampleSource,
    default_transport,
    unit_config,
)
from magcal.device.protocols import make_decoder, make_encoder, sensor_for_protocol
from magcal.device.writer import meta_path_for
from magcal.errors import InputError
from magcal.recording import load_recording
from magcal.simulate import SCENARIOS

RATE = 200.0
TRANSPORT_CASES = ["pty", "socket"]


@pytest.fixture
def units():
    """Start emulated units (``units(seed=..., ...)``); all are stopped after the test, and no
    emulator or reader thread may outlive it."""
    started = []

    def start(**options):
        unit = EmulatedUnit("binary-v1", RATE, **options).start()
        started.append(unit)
        return unit

    yield start
    for unit in started:
        unit.stop()
    leftover = [t.name for t in threading.enumerate()
                if t.name.startswith(("emulated-unit", "acquisition"))]
    assert not leftover, f"threads outlived the test: {leftover}"


@pytest.fixture(params=TRANSPORT_CASES)
def transport(request, monkeypatch):
    """Each transport, chosen the way the library chooses it: the environment forces it."""
    if request.param == "pty" and not emulator_module.ptys_available():
        pytest.skip("no pseudo-terminals on this system")
    monkeypatch.setenv(TRANSPORT_ENV, request.param)
    return request.param


def expected_rows(seed: int, n: int) -> np.ndarray:
    """The first ``n`` samples unit ``seed`` sends, as a decoder sees them (no port)."""
    sensor = sensor_for_protocol("binary-v1")
    frames = make_encoder("binary-v1", sensor).encode(*SampleSource(sensor, RATE, seed).take(n))
    return make_decoder("binary-v1", sensor).feed(b"".join(frames))[:, 1:]


def where_in_stream(recording, seed: int, made: int) -> int:
    """The index in unit ``seed``'s stream of the recording's first sample, after checking that
    the recording is a contiguous, intact run of that stream (no sample lost, none repeated)."""
    expected = expected_rows(seed, made)
    got = np.column_stack([recording.gyr, recording.acc, recording.mag])
    # The file keeps 10 significant digits: the same samples, to that precision.
    first = np.flatnonzero(np.isclose(expected, got[0], rtol=1e-9, atol=0).all(axis=1))
    assert len(first) >= 1, f"the recording is not unit {seed}'s stream"
    start = int(first[0])
    np.testing.assert_allclose(got, expected[start:start + len(got)], rtol=1e-9, atol=0)
    np.testing.assert_allclose(np.diff(recording.time), 1 / RATE, atol=1e-6)
    return start


def record(*args) -> int:
    return main(["record", "--protocol", "binary-v1", *map(str, args)])


def ports_args(*units) -> list[str]:
    return [arg for unit in units for arg in ("--port", unit.port)]


def test_three_units_recorded_at_once(units, transport, tmp_path, capsys):
    seconds = 1.5
    made = math.ceil(seconds * RATE)
    three = [units(seed=seed, seconds=seconds) for seed in (1, 2, 3)]
    assert all(u.port.startswith("socket://127.0.0.1:") == (transport == "socket") for u in three)
    status = record(*ports_args(*three), "-o", tmp_path / "session")
    assert status == 0  # every unit ended its stream; no --seconds asked for more
    assert sorted(p.name for p in (tmp_path / "session").glob("*.csv")) == [
        "SIM-0001.csv", "SIM-0002.csv", "SIM-0003.csv"]
    for unit in three:
        path = tmp_path / "session" / f"{unit.unit_id}.csv"
        recording = load_recording(path)
        start = where_in_stream(recording, unit.seed, made)
        # Everything from the moment the port was open to the unit's last frame is there.
        assert start + len(recording) == made and len(recording) > RATE / 2
        assert recording.meta["unit_id"] == unit.unit_id and recording.meta["port"] == unit.port
        side = json.loads(meta_path_for(path).read_text())
        assert side["acquisition"]["dropped"] == side["acquisition"]["crc_errors"] == 0
        assert side["samples"] == len(recording)
    assert capsys.readouterr().out.count("recorded ") == 3


def test_unplugged_unit_keeps_its_file_and_the_others_go_on(units, transport, tmp_path, capsys):
    first, lost, third = (units(seed=1), units(seed=2, unplug_after=1.5), units(seed=3))
    status = record(*ports_args(first, lost, third), "--seconds", 2.5, "-o", tmp_path)
    err = capsys.readouterr().err
    assert status == 1
    assert f"unit SIM-0002 on {lost.port} disconnected" in err and "the other units go on" in err
    assert err.count(" disconnected (") == err.count("stopped after") == 1  # only that one
    kept = load_recording(tmp_path / "SIM-0002.csv")
    start = where_in_stream(kept, seed=2, made=int(RATE * 1.5))
    assert start + len(kept) == RATE * 1.5  # up to the unplug, nothing lost
    side = json.loads(meta_path_for(tmp_path / "SIM-0002.csv").read_text())
    assert side["ended"].startswith("disconnected") and side["acquisition"]["truncated"] == 1
    for unit in (first, third):
        path = tmp_path / f"{unit.unit_id}.csv"
        recording = load_recording(path)
        where_in_stream(recording, unit.seed, made=int(RATE * 10))
        assert len(recording) > len(kept) + RATE / 2  # they went on after the unplug
        assert json.loads(meta_path_for(path).read_text())["ended"] == "stopped"


def test_recordings_are_named_by_unit_id_then_by_port(units, tmp_path):
    # Streams longer than the identification interval (0.5 s): a unit says its id in time.
    twins = [units(seed=5, unit_id="LAB 7", seconds=1.2), units(seed=6, unit_id="LAB 7",
                                                                 seconds=1.2)]
    anonymous = units(seed=7, unit_id="", seconds=1.2)
    assert record(*ports_args(*twins, anonymous), "-o", tmp_path) == 0
    names = sorted(p.name for p in tmp_path.glob("*.csv"))
    port = anonymous.port
    port_file = (port.replace("socket://", "socket-").replace(":", "-") if "://" in port
                 else "-".join(port.split("/")[2:]))
    assert names == sorted(["LAB-7.csv", "LAB-7-2.csv", f"{port_file}.csv"])
    assert load_recording(tmp_path / "LAB-7.csv").meta["unit_id"] == "LAB 7"
    assert "unit_id" not in load_recording(tmp_path / f"{port_file}.csv").meta


def test_unit_id_on_the_command_line_wins(units, tmp_path):
    unit = units(seed=4, seconds=1.0)
    assert record("--port", unit.port, "--unit-id", "thigh-L", "-o", tmp_path / "r.csv") == 0
    assert load_recording(tmp_path / "r.csv").meta["unit_id"] == "thigh-L"


@pytest.mark.parametrize("protocol", ["binary-v1", "motioncal", "csv"])
def test_single_port_recording_takes_the_unit_id_from_the_stream(protocol, tmp_path):
    with EmulatedUnit(protocol, RATE, seed=8, unit_id="pelvis 02", seconds=1.2) as unit:
        status = main(["record", "--port", unit.port, "--protocol", protocol,
                       "-o", str(tmp_path / "r.csv")])
    recording = load_recording(tmp_path / "r.csv")
    assert status == 0 and recording.meta["unit_id"] == "pelvis 02" and len(recording) > RATE / 2


def test_a_port_that_cannot_open_records_nothing(units, tmp_path, capsys):
    good = units(seed=1)
    status = record("--port", good.port, "--port", "/nonexistent/tty", "-o", tmp_path / "s")
    assert status == 2 and "cannot open port /nonexistent/tty" in capsys.readouterr().err
    assert list((tmp_path / "s").iterdir()) == []


def test_output_folder_that_is_a_file_is_refused(units, tmp_path, capsys):
    (tmp_path / "taken").write_text("x")
    status = record("--port", "/dev/a", "--port", "/dev/b", "-o", tmp_path / "taken")
    assert status == 2 and "is a file" in capsys.readouterr().err


def test_distinct_seeds_are_distinct_units_each_true_to_its_stream():
    sensor = sensor_for_protocol("binary-v1")
    sources = {seed: SampleSource(sensor, 100.0, seed) for seed in (0, 1, 2)}
    streams = {seed: source.take(3000) for seed, source in sources.items()}  # 30 s
    truths = {seed: source.truth for seed, source in sources.items()}
    paper = SCENARIOS["paper"]
    np.testing.assert_array_equal(truths[0].offset, paper.mag_offset)  # seed 0: the paper's
    for a, b in ((0, 1), (1, 2), (0, 2)):
        assert np.abs(truths[a].offset - truths[b].offset).max() > 50
        assert not np.allclose(streams[a][1], streams[b][1], atol=0.05)  # gyro: other motion
    for seed, (_, _, _, mag) in streams.items():
        for other, truth in truths.items():
            field = (truth.alignment @ np.linalg.solve(truth.soft_iron, (mag - truth.offset).T))
            error = np.abs(np.linalg.norm(field, axis=0) - 1).mean()
            # Its own truth calibrates its stream to the unit field (noise 0.5 %); another's not.
            assert (error < 0.02) == (other == seed), (seed, other, error)


def test_unit_config_draws_within_its_documented_ranges():
    paper = SCENARIOS["paper"]
    for seed in range(1, 40):
        config = unit_config(seed)
        ratio = np.asarray(config.mag_sensitivity) / paper.mag_sensitivity
        assert np.all((0.79 < ratio) & (ratio < 1.21))
        assert np.abs(config.mag_offset).max() <= 6 * np.mean(config.mag_sensitivity) + 1
        assert 50 <= config.duration_s <= 70 and 2 <= config.still_s <= 4
        assert config.dip_deg == paper.dip_deg  # one lab, one field


def test_transport_is_chosen_where_ptys_are_missing(monkeypatch):
    monkeypatch.delenv(TRANSPORT_ENV, raising=False)
    monkeypatch.setattr(emulator_module, "ptys_available", lambda: False)
    assert default_transport() == "socket"
    with pytest.raises(InputError, match="no pseudo-terminals"):
        EmulatedUnit("binary-v1", RATE, transport="pty")
    monkeypatch.setenv(TRANSPORT_ENV, "carrier-pigeon")
    with pytest.raises(InputError, match=TRANSPORT_ENV):
        default_transport()


def test_socket_transport_serves_loopback_only(units):
    unit = units(transport="socket")
    server = unit._link._server.getsockname()
    assert server[0] == "127.0.0.1" and unit.port == f"socket://127.0.0.1:{server[1]}"
