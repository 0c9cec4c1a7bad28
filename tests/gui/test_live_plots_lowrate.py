"""The live plots with a lower-rate magnetometer: rows without a field (NaN) must not cut the
magnetometer's curves apart nor reach the gyro's and accelerometer's."""

from __future__ import annotations

import numpy as np
import pytest

from magcal.calibration import calibrate
from magcal.device import Samples
from magcal.simulate import SimulationConfig, simulate
from magcal_studio.unit_set.buffer import recording_of
from magcal_studio.widgets.live_plots import LivePlots


def test_live_plots_draw_the_field_samples_only(qtbot):
    recording, _ = simulate(SimulationConfig(duration_s=3, rate_hz=400, mag_rate_hz=100), 0)
    samples = Samples(recording.time, recording.gyr, recording.acc, recording.mag,
                      np.zeros(len(recording)))
    plots = LivePlots(lambda seconds: samples)
    qtbot.addWidget(plots)
    plots.redraw()
    assert plots.redraws == 1
    for key in ("gyr", "acc"):
        x, y = plots.curves[key][0].getOriginalDataset()
        assert len(x) == len(recording) and np.isfinite(y).all()
    for axis, curve in enumerate(plots.curves["mag"]):
        x, y = curve.getOriginalDataset()
        assert len(x) == recording.has_field.sum() and np.isfinite(y).all()
        np.testing.assert_array_equal(y, recording.field_mag[:, axis])


def test_the_set_windows_live_recording_keeps_field_samples():
    recording, _ = simulate(SimulationConfig(duration_s=20, rate_hz=400, mag_rate_hz=100), 0)
    part = recording.slice(1)  # starts on a row without a field: a plain stride misses all
    blocks = [Samples(part.time, part.gyr, part.acc, part.mag, np.zeros(len(part)))]
    live = recording_of(blocks, 50.0)
    assert live.has_field.sum() == pytest.approx(part.has_field.sum() / 2, abs=1)
    assert len(live) <= len(part) / 8 + live.has_field.sum() + 1
    assert calibrate(live, "1").quality["verdict"] in ("pass", "warn")
