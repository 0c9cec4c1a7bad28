"""Degenerate motions are refused for every method, with the cause and the fixing motion."""

import subprocess
import sys
from dataclasses import replace

import numpy as np
import pytest

from magcal.calibration import calibrate
from magcal.calibration.excitation import check_conditioning, check_excitation
from magcal.calibration.model import Calibration
from magcal.errors import CalibrationRefused
from magcal.simulate import SCENARIOS, simulate

REFUSED = {"yaw-only": ("single-axis-rotation", "rotation about one axis only (body z): the z "
                        "offset and gain are unobservable; also tilt the segment"),
           "single-plane": ("single-axis-rotation", "rotation about one axis only (body y)"),
           "static": ("static", "the segment hardly moved")}


def recording_of(motion: str):
    return simulate(replace(SCENARIOS["paper"], motion=motion, duration_s=20.0), seed=1)[0]


@pytest.mark.parametrize("method", ["ellipsoid", "1", "2", "refined"])
@pytest.mark.parametrize("motion", sorted(REFUSED))
def test_degenerate_motion_is_refused(motion, method):
    cause, message = REFUSED[motion]
    with pytest.raises(CalibrationRefused) as refused:
        calibrate(recording_of(motion), method)
    assert refused.value.cause == cause
    assert message in str(refused.value)


def test_planar_field_is_refused():
    recording = recording_of("calibration")
    recording.mag[:, 2] = recording.mag[0, 2]  # the z reading never changes
    with pytest.raises(CalibrationRefused, match="field direction stayed in one plane") as refused:
        check_excitation(recording)
    assert refused.value.cause == "planar-field"


def test_rich_motion_passes_and_is_summarised():
    summary = check_excitation(recording_of("calibration"))
    assert summary["rotation_axes_seen"] == 3
    assert summary["total_rotation_deg"] > 1000
    assert summary["field_thickness"] > 0.5


def test_ill_conditioned_estimate_is_refused():
    estimate = Calibration("kondo-2", [0, 0, 0], np.eye(3) * 200.0,
                           uncertainty={"offset": [0.1, 0.1, 9.0], "sensitivity": [0.1] * 3})
    with pytest.raises(CalibrationRefused, match="the z offset is determined only to 4.5 %"):
        check_conditioning(estimate)
    estimate.uncertainty["offset"][2] = 0.1
    check_conditioning(estimate)


@pytest.mark.parametrize("motion", ["yaw-only", "static", "single-plane"])
def test_cli_exits_3_and_writes_no_profile(motion, tmp_path):
    recording_of(motion).save(tmp_path / "rec.csv")
    out = subprocess.run([sys.executable, "-m", "magcal", "calibrate", str(tmp_path / "rec.csv"),
                          "--method", "refined", "-o", str(tmp_path / "p.json")],
                         capture_output=True, text=True, timeout=240)
    assert out.returncode == 3
    assert REFUSED[motion][1].split(":")[0] in out.stderr
    assert len(out.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "p.json").exists()
