"""``magcal ports / record / emulate`` as a user runs them: subprocesses on a real pty (or the
loopback socket transport)."""

import json
import re
import subprocess
import sys

import numpy as np
import pytest
import serial

from magcal.cli import main
from magcal.device.emulator import ptys_available
from magcal.device.protocols import make_decoder
from magcal.device.writer import meta_path_for
from magcal.recording import load_recording

MAGCAL = [sys.executable, "-m", "magcal"]


def emulate(link, *options):
    proc = subprocess.Popen([*MAGCAL, "emulate", "--link", str(link), *options],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    assert proc.stdout.readline().strip() == str(link)  # the port path comes first
    return proc


def record(port, output, *options, timeout=60):
    return subprocess.run([*MAGCAL, "record", "--port", str(port), "-o", str(output), *options],
                          capture_output=True, text=True, timeout=timeout)


def test_ports_lists_what_the_system_reports(monkeypatch, capsys):
    from serial.tools import list_ports
    from serial.tools.list_ports_common import ListPortInfo
    found = []
    for device, description in (("/dev/ttyUSB1", "CP2102 USB to UART"), ("/dev/ttyACM0", "IMU")):
        info = ListPortInfo(device, skip_link_detection=True)
        info.description = description
        found.append(info)
    monkeypatch.setattr(list_ports, "comports", lambda: found)
    assert main(["ports"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert [line.split("\t")[:2] for line in lines[:2]] == [
        ["/dev/ttyACM0", "IMU"], ["/dev/ttyUSB1", "CP2102 USB to UART"]]  # sorted by device
    monkeypatch.setattr(list_ports, "comports", lambda: [])
    assert main(["ports"]) == 0 and "no serial ports found" in capsys.readouterr().out


@pytest.mark.parametrize("transport", ["pty", "socket"])
def test_emulate_streams_decodable_frames_at_the_stated_rate(transport):
    """Read ``magcal emulate``'s port with plain pyserial (no magcal reader) until it closes."""
    if transport == "pty" and not ptys_available():
        pytest.skip("no pseudo-terminals on this system")
    rate, seconds = 250, 2.0
    proc = subprocess.Popen([*MAGCAL, "emulate", "--rate", str(rate), "--seconds", str(seconds),
                             "--unit-id", "shank R", "--seed", "6", "--transport", transport],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        port = proc.stdout.readline().strip()
        decoder = make_decoder("binary-v1")
        rows = np.vstack(list(read_until_closed(port, decoder)))
    finally:
        proc.terminate()
        _, err = proc.communicate(timeout=10)
    sent = int(re.search(r"sent (\d+) frames", err).group(1))
    # Frames before we connected are lost (socket) or flushed at open (pty): at most all.
    assert rate / 2 < len(rows) <= sent <= rate * seconds
    assert decoder.device_info == {"unit_id": "shank R"}
    assert decoder.stats.crc_errors == decoder.stats.malformed == decoder.stats.dropped == 0
    np.testing.assert_allclose(np.diff(rows[:, 0]), 1 / rate, atol=1e-6)  # the device clock


def read_until_closed(port, decoder):
    ser = serial.serial_for_url(port, timeout=0.02)  # short reads: the pty's buffer is small
    try:
        while True:
            data = ser.read(65536)
            if data:
                yield decoder.feed(data)
    except serial.SerialException:  # the unit closed its port: the end of the stream
        pass
    finally:
        ser.close()


def test_bad_port_path_is_one_line_and_exit_2(tmp_path):
    out = record("/dev/does-not-exist", tmp_path / "r.csv", "--protocol", "binary-v1",
                 "--seconds", "1")
    assert out.returncode == 2
    assert out.stderr.strip().count("\n") == 0
    assert "cannot open port /dev/does-not-exist" in out.stderr
    assert not (tmp_path / "r.csv").exists()


def test_unplug_during_record_leaves_a_complete_recording(tmp_path):
    link, output, rate = tmp_path / "unit", tmp_path / "rec.csv", 200
    unit = emulate(link, "--rate", str(rate), "--unplug-after", "6", "--seed", "3")
    out = record(link, output, "--protocol", "binary-v1", "--seconds", "30")
    unit.wait(10)
    assert out.returncode == 1 and "disconnected" in out.stderr
    recording = load_recording(output)
    side = json.loads(meta_path_for(output).read_text())
    stats = side["acquisition"]
    # Everything received was written, without holes, up to the half frame at the unplug.
    assert len(recording) == side["samples"] == stats["samples"] > rate
    assert stats["dropped"] == stats["crc_errors"] == 0 and stats["truncated"] == 1
    np.testing.assert_allclose(np.diff(recording.time), 1 / rate, atol=1e-6)
    assert side["ended"].startswith("disconnected")
    assert side["rate_hz"] == pytest.approx(rate, rel=1e-3)  # measured, not the description's


def test_emulate_then_record_with_faults_gives_a_loadable_recording(tmp_path):
    link, output = tmp_path / "unit", tmp_path / "rec.csv"
    unit = emulate(link, "--protocol", "motioncal", "--rate", "250", "--seconds", "12",
                   "--garbage", "0.01", "--bad-crc", "0.01")
    out = record(link, output, "--protocol", "motioncal", "--seconds", "5")
    unit.terminate()  # like Ctrl-C
    assert unit.wait(10) == 0
    assert out.returncode == 0, out.stderr
    assert "recorded" in out.stdout and "CRC errors" in out.stdout
    recording = load_recording(output)
    assert len(recording) >= 1000
    assert recording.meta["protocol"] == "motioncal" and recording.meta["mag_unit"] == "uT"


@pytest.mark.slow
def test_a_full_calibration_motion_recorded_from_the_emulator_calibrates(tmp_path):
    link, output = tmp_path / "unit", tmp_path / "rec.csv"
    # The 60 s motion played 5x faster: the unit's clock still counts 100 Hz.
    # Recorded until the unit closes its port (no --seconds: that is a complete recording).
    unit = emulate(link, "--rate", "100", "--time-scale", "5", "--seconds", "13")
    done = record(link, output, "--protocol", "binary-v1", timeout=90)
    assert done.returncode == 0, done.stderr
    _, err = unit.communicate(timeout=10)
    sent = int(re.search(r"sent (\d+) frames", err).group(1))
    # Sample counts, not elapsed time: how much a loaded machine streams in 13 wall seconds
    # varies (the unit's time scale is wall-clock paced); what arrived is consecutive on the
    # unit's 100 Hz clock, none beyond what the unit sent, and enough motion to calibrate.
    recording = load_recording(output)
    assert 2000 <= len(recording) <= sent
    np.testing.assert_allclose(np.diff(recording.time), 0.01, atol=1e-9)
    profile = tmp_path / "p.json"
    out = subprocess.run([*MAGCAL, "calibrate", str(output), "--method", "1", "-o", str(profile)],
                         capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    offset = json.loads(profile.read_text())["calibration"]["offset"]
    np.testing.assert_allclose(offset, [-1003, -872, -1098], atol=10)  # the simulated unit's
