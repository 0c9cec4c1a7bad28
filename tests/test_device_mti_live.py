"""An emulated MTi over a real pty and a loopback socket: the whole connect-and-record stack.

Every good packet the emulator sent (its send log: neither dropped nor corrupted) must be in
the recording exactly once, at its SampleTimeFine time, with the field exactly on the packets
that carried MagneticField; lost and corrupt packets are counted. Counts, never wall-clock.
"""

import subprocess
import sys

import numpy as np
import pytest

from magcal.device import EmulatedUnit, detect
from magcal.device.acquisition import Acquisition
from magcal.device.emulator import ptys_available
from magcal.device.writer import meta_path_for
from magcal.errors import InputError

PROTOCOL = "xsens-mtdata2"
TRANSPORTS = ["pty", "socket"] if ptys_available() else ["socket"]
MAGCAL = [sys.executable, "-m", "magcal"]


def read_rows(path):
    """The recording's rows, empty cells as NaN (read here, not with the code under test)."""
    lines = path.read_text().splitlines()
    header = [k for k, line in enumerate(lines) if not line.startswith("#")][0]
    meta = dict(line[2:].split(": ", 1) for line in lines[:header])
    table = np.array([[float(c) if c else np.nan for c in line.split(",")]
                      for line in lines[header + 1:]])
    return {k: v.strip() for k, v in meta.items()}, table


def events(acq):
    out = []
    while not acq.events.empty():
        out.append(acq.events.get_nowait())
    return out


@pytest.mark.parametrize("transport", TRANSPORTS)
@pytest.mark.parametrize("rate", [100, 400])
def test_every_good_packet_is_recorded_exactly(tmp_path, transport, rate):
    acq = Acquisition.simulated(PROTOCOL, rate, seconds=1.5, seed=6, transport=transport,
                                drop=0.03, bad_crc=0.03, garbage=0.02, log_send_times=True,
                                device_options={"streaming": False})
    output = tmp_path / "mti.csv"
    acq.record_to(output)
    with acq:
        assert acq.wait(10.0)
    unit, stats = acq.emulator, acq.stats
    good = np.array([index for index, _ in unit.send_log])
    assert unit.stats.dropped > 0 and unit.stats.corrupted > 0 and len(good) > rate
    meta, rows = read_rows(output)
    assert len(rows) == len(good) == stats.samples == unit.stats.sent - unit.stats.corrupted
    # Times are SampleTimeFine, first good packet at 0: the indices of the packets sent.
    np.testing.assert_array_equal(np.rint(rows[:, 0] * rate) + good[0], good)
    # Lost packets between the first and the last good one are gaps; corrupt ones are counted.
    assert stats.dropped == good[-1] - good[0] + 1 - len(good)
    assert stats.crc_errors == unit.stats.corrupted
    # The field is at 100 Hz: on every (rate/100)th packet and nowhere else.
    np.testing.assert_array_equal(np.isfinite(rows[:, 7:]).all(1), good % (rate // 100) == 0)
    assert np.isnan(rows[:, 7:]).all(1).sum() == np.sum(good % (rate // 100) != 0)
    assert meta["unit_id"] == "03880006" and meta["model"] == "MTi-630-8A1G6"
    assert (meta["rate_hz"], meta["mag_rate_hz"], meta["mag_unit"]) == (f"{rate}", "100", "a.u.")
    assert meta["protocol"] == PROTOCOL and meta["dropped_samples"] == str(stats.dropped)
    kinds = [e.kind for e in events(acq)]
    assert kinds[:5] == ["handshake"] * 5 and kinds[5] == "connected"


@pytest.mark.parametrize("transport", TRANSPORTS)
def test_a_unit_already_streaming_that_does_not_answer_is_recorded_as_it_streams(transport):
    acq = Acquisition.simulated(PROTOCOL, 100, seconds=2.5, seed=2, transport=transport,
                                device_options={"answers": False})
    with acq:
        assert acq.wait(10.0)
    assert acq.stats.samples > 50 and acq.stats.dropped == 0 and not acq.failure
    info = acq.device_info
    assert info["configured"].startswith("no") and "unit_id" not in info
    assert (info["rate_hz"], info["mag_rate_hz"]) == ("100", "100")  # told from the stream
    messages = [e.message for e in events(acq)]
    assert any("GoToConfig no answer" in m for m in messages)


def test_listen_only_does_not_write_to_the_unit():
    unit = EmulatedUnit(PROTOCOL, 100, seconds=2.0, seed=1).start(paused=True)
    acq = Acquisition(unit.port, PROTOCOL, configure=False)
    acq.start()
    unit.resume()
    assert acq.wait(10.0)
    unit.stop()
    assert acq.stats.samples > 50 and unit.stats.replies == 0


@pytest.mark.parametrize("transport", TRANSPORTS)
def test_a_silent_unit_fails_with_one_clear_message(transport):
    acq = Acquisition.simulated(PROTOCOL, 100, seconds=5.0, transport=transport,
                                device_options={"answers": False, "streaming": False})
    with acq:
        assert acq.wait(10.0)
    assert acq.failure and acq.stats.samples == 0
    for part in (acq.port, PROTOCOL, f"{acq.baudrate} baud", "no answer to",
                 "Check that the MTi"):
        assert part in acq.failure
    assert [e.kind for e in events(acq)][-1] == "failed"


@pytest.mark.parametrize("transport", TRANSPORTS)
def test_detect_finds_the_mti_in_config_mode_and_streaming(transport):
    for options in ({"streaming": False}, {}):
        with EmulatedUnit(PROTOCOL, 100, seconds=8, seed=3, transport=transport,
                          device_options=options) as unit:
            found = detect(unit.port)
        assert found.protocol == PROTOCOL, found.message
        assert found.device_info["unit_id"] == "03880003" and "MTi-630" in found.message


def test_unplugged_mid_packet_keeps_what_came(tmp_path):
    acq = Acquisition.simulated(PROTOCOL, 400, unplug_after=1.0, seed=4,
                                log_send_times=True, device_options={"streaming": False})
    acq.record_to(tmp_path / "cut.csv")
    with acq:
        assert acq.wait(10.0)
    _, rows = read_rows(tmp_path / "cut.csv")
    assert len(rows) == len(acq.emulator.send_log) and acq.stats.truncated == 1
    assert [e.kind for e in events(acq)][-1] == "disconnected"


@pytest.mark.skipif(not ptys_available(), reason="needs pseudo-terminals")
def test_cli_emulate_and_record_with_segment(tmp_path):
    link, output = tmp_path / "mti", tmp_path / "rec.csv"
    unit = subprocess.Popen([*MAGCAL, "emulate", "--protocol", PROTOCOL, "--rate", "100",
                             "--config-mode", "--seconds", "6", "--link", str(link),
                             "--drop", "0.02", "--seed", "9"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        assert unit.stdout.readline().strip() == str(link)
        done = subprocess.run([*MAGCAL, "record", "--port", str(link), "--protocol", PROTOCOL,
                               "--rate", "400", "--baud", "921600", "--segment", "left thigh",
                               "-o", str(output)], capture_output=True, text=True, timeout=60)
        _, err = unit.communicate(timeout=20)
    finally:
        unit.kill()
    assert done.returncode == 0, done.stderr
    meta, rows = read_rows(output)
    sent = int(err.split("sent ")[1].split()[0])
    assert len(rows) == sent  # --config-mode: every packet went to the recorder
    assert meta["segment"] == "left thigh" and meta["unit_id"] == "03880009"
    assert meta["rate_hz"] == "400" and meta["mag_rate_hz"] == "100"
    assert int(meta["dropped_samples"]) > 0
    assert np.isnan(rows[1:4, 7:]).all() and np.isfinite(rows[0, 7:]).all()
    assert meta_path_for(output).exists()


def test_cli_record_from_a_silent_port_is_one_line_exit_2(tmp_path):
    with EmulatedUnit(PROTOCOL, 100, seconds=8, device_options={
            "answers": False, "streaming": False}) as unit:
        done = subprocess.run([*MAGCAL, "record", "--port", unit.port, "--protocol", PROTOCOL,
                               "-o", str(tmp_path / "x.csv")], capture_output=True, text=True,
                              timeout=60)
    assert done.returncode == 2
    last = done.stderr.strip().splitlines()[-1]
    assert "no answer to" in last and unit.port in last and "Traceback" not in done.stderr
    assert not (tmp_path / "x.csv").exists()


def test_cli_segment_count_must_match_ports(tmp_path):
    done = subprocess.run([*MAGCAL, "record", "--port", "a", "--port", "b", "--protocol",
                           PROTOCOL, "--segment", "pelvis", "-o", str(tmp_path)],
                          capture_output=True, text=True, timeout=60)
    assert done.returncode == 2 and "--segment" in done.stderr


def test_a_rate_the_baud_rate_cannot_carry_is_refused_before_opening_the_port(tmp_path):
    """400 Hz packets with a 100 Hz field need 203000 bit/s: more than 115200 baud."""
    with pytest.raises(InputError, match="--baud 921600"):
        Acquisition("/dev/nonexistent-port", PROTOCOL, rate_hz=400)
    assert Acquisition("/dev/nonexistent-port", PROTOCOL, rate_hz=400, baudrate=921600)
    assert Acquisition("/dev/nonexistent-port", PROTOCOL, rate_hz=200)  # 109000 bit/s fits
    done = subprocess.run([*MAGCAL, "record", "--port", "/dev/nonexistent-port", "--protocol",
                           PROTOCOL, "--rate", "400", "-o", str(tmp_path / "x.csv")],
                          capture_output=True, text=True, timeout=60)
    assert done.returncode == 2 and "--baud 921600" in done.stderr
    assert len(done.stderr.strip().splitlines()) == 1


def test_cli_several_units_one_silent_the_others_recorded(tmp_path):
    good = EmulatedUnit(PROTOCOL, 100, seconds=30, seed=5, transport="socket",
                        device_options={"streaming": False}).start()
    silent = EmulatedUnit(PROTOCOL, 100, seconds=30, seed=6, transport="socket",
                          device_options={"answers": False, "streaming": False}).start()
    try:
        done = subprocess.run([*MAGCAL, "record", "--port", good.port, "--port", silent.port,
                               "--protocol", PROTOCOL, "--segment", "pelvis", "--segment",
                               "torso", "--seconds", "4", "-o", str(tmp_path)],
                              capture_output=True, text=True, timeout=60)
    finally:
        good.stop()
        silent.stop()
    assert done.returncode == 1, done.stderr
    assert sorted(p.name for p in tmp_path.glob("*.csv")) == ["03880005.csv"]
    meta, rows = read_rows(tmp_path / "03880005.csv")
    assert meta["segment"] == "pelvis" and len(rows) > 100
    assert "no answer to" in done.stderr and silent.port in done.stderr


def test_a_refused_configuration_fails_with_the_units_reason():
    acq = Acquisition.simulated(PROTOCOL, 400, seconds=5.0, device_options={
        "max_rate_hz": 100, "streaming": False})
    with acq:
        assert acq.wait(10.0)
    assert "refused SetOutputConfiguration" in acq.failure and "--rate 100" in acq.failure
    assert acq.port in acq.failure and acq.stats.samples == 0


def test_cli_detect_names_the_unit_and_the_record_command():
    with EmulatedUnit(PROTOCOL, 100, seconds=20, seed=8, transport="socket") as unit:
        done = subprocess.run([*MAGCAL, "detect", unit.port], capture_output=True, text=True,
                              timeout=60)
    assert done.returncode == 0, done.stderr
    assert "03880008" in done.stdout and f"--protocol {PROTOCOL}" in done.stdout
    with EmulatedUnit(PROTOCOL, 100, seconds=20, transport="socket", device_options={
            "answers": False, "streaming": False}) as unit:
        done = subprocess.run([*MAGCAL, "detect", unit.port, "--timeout", "2"],
                              capture_output=True, text=True, timeout=60)
    assert done.returncode == 1 and "nothing recognisable" in done.stdout


def test_cli_record_listen_keeps_the_units_own_rates(tmp_path):
    with EmulatedUnit(PROTOCOL, 400, seconds=30, seed=4, transport="socket") as unit:
        done = subprocess.run([*MAGCAL, "record", "--port", unit.port, "--protocol", PROTOCOL,
                               "--listen", "--seconds", "3", "-o", str(tmp_path / "l.csv")],
                              capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stderr
    assert unit.stats.replies == 0  # nothing was asked
    meta, rows = read_rows(tmp_path / "l.csv")
    assert (meta["rate_hz"], meta["mag_rate_hz"]) == ("400", "100")
    assert meta["configured"].startswith("no") and np.isnan(rows[:, 7:]).any()
