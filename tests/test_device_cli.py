"""``magcal ports / record / emulate`` as a user runs them: subprocesses on a real pty."""

import json
import subprocess
import sys
import time

import numpy as np
import pytest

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


def test_ports_explains_virtual_ports():
    out = subprocess.run([*MAGCAL, "ports"], capture_output=True, text=True, timeout=30)
    assert out.returncode == 0 and "type them with --port" in out.stdout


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
    unit = emulate(link, "--rate", "100", "--seconds", "64")
    assert record(link, output, "--protocol", "binary-v1", "--seconds", "61",
                  timeout=120).returncode == 0
    unit.wait(10)
    profile = tmp_path / "p.json"
    out = subprocess.run([*MAGCAL, "calibrate", str(output), "--method", "1", "-o", str(profile)],
                         capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    offset = json.loads(profile.read_text())["calibration"]["offset"]
    np.testing.assert_allclose(offset, [-1003, -872, -1098], atol=10)  # the simulated unit's
