"""The command line as a user runs it (subprocesses: exit status, stderr, files)."""

import json
import subprocess
import sys

import numpy as np
import pytest

from magcal.recording import load_recording


def magcal(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "magcal", *map(str, args)], cwd=cwd,
                          capture_output=True, text=True, timeout=240)


@pytest.fixture(scope="module")
def simulated(tmp_path_factory):
    d = tmp_path_factory.mktemp("cli")
    out = magcal("simulate", d / "rec.csv", "--truth", d / "truth.json", "--seed", 4,
                 "--duration", 40)
    assert out.returncode == 0, out.stderr
    return d


def test_simulate_is_deterministic(simulated, tmp_path):
    assert magcal("simulate", tmp_path / "again.csv", "--seed", 4, "--duration", 40).returncode == 0
    assert (tmp_path / "again.csv").read_bytes() == (simulated / "rec.csv").read_bytes()
    truth = json.loads((simulated / "truth.json").read_text())
    assert truth["calibration"]["sensitivity"] == [236.0, 212.0, 258.0]
    assert len(load_recording(simulated / "rec.csv")) == 4000


@pytest.mark.parametrize("method", ["1", "2", "ellipsoid"])
def test_calibrate_then_apply(simulated, method):
    profile = simulated / f"p{method}.json"
    out = magcal("calibrate", simulated / "rec.csv", "--method", method, "-o", profile)
    assert out.returncode == 0, out.stderr
    assert "wrote" in out.stdout
    applied = simulated / f"applied{method}.csv"
    assert magcal("apply", profile, simulated / "rec.csv", "-o", applied).returncode == 0
    table = np.loadtxt(applied, delimiter=",", skiprows=1)
    header = applied.read_text().splitlines()[0]
    assert header == "time_s,mag_body_x,mag_body_y,mag_body_z"
    assert table.shape == (4000, 4)
    assert np.abs(np.linalg.norm(table[:, 1:], axis=1) - 1).mean() < 0.01


def test_nominal_init_from_sensor_description(simulated):
    out = magcal("calibrate", simulated / "rec.csv", "--method", "2", "--init", "nominal",
                 "--sensor", "kondo-paper", "-o", simulated / "nominal.json")
    assert out.returncode == 0, out.stderr
    doc = json.loads((simulated / "nominal.json").read_text())
    assert doc["sensor"]["model"].startswith("ITG-3200")
    np.testing.assert_allclose(doc["calibration"]["sensitivity"], [236, 212, 258], rtol=0.01)


def test_bad_input_exit_2_one_line(tmp_path, simulated):
    bad = tmp_path / "bad.csv"
    bad.write_text("time_s,foo\n0,1\n")
    for args in [("calibrate", bad, "--method", "1", "-o", tmp_path / "p.json"),
                 ("calibrate", tmp_path / "missing.csv", "--method", "1", "-o", tmp_path / "p.json"),
                 ("apply", tmp_path / "missing.json", simulated / "rec.csv", "-o", tmp_path / "o.csv"),
                 ("calibrate", simulated / "rec.csv", "--method", "1", "--sensor", "nope", "-o",
                  tmp_path / "p.json"),
                 ("calibrate", simulated / "rec.csv", "--method", "9", "-o", tmp_path / "p.json")]:
        out = magcal(*args)
        assert out.returncode == 2, (args, out.stderr)
        assert "Traceback" not in out.stderr
        assert out.stderr.strip().splitlines()[-1].startswith("magcal")
    assert not (tmp_path / "p.json").exists() and not (tmp_path / "o.csv").exists()


def test_degenerate_motion_exit_3(tmp_path):
    rec = tmp_path / "yaw.csv"
    assert magcal("simulate", rec, "--motion", "yaw-only", "--duration", 20).returncode == 0
    out = magcal("calibrate", rec, "--method", "2", "-o", tmp_path / "p.json")
    assert out.returncode == 3
    assert "one axis only" in out.stderr and "tilt" in out.stderr
    assert not (tmp_path / "p.json").exists()


def test_demo_prints_table1_and_version():
    out = magcal("demo")
    assert out.returncode == 0, out.stderr
    for word in ("Table 1", "without compensation", "method 2", "truth", "psi", "Gx"):
        assert word in out.stdout
    assert magcal("--version").stdout.startswith("magcal ")
