"""Shared fixtures: simulated recordings (built once) and the real recordings in shared/data."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from magcal.calibration.model import Calibration
from magcal.simulate import SimulationConfig, simulate

REPO = Path(__file__).resolve().parents[1]


def shared_data_dir() -> Path:
    """``../shared/data`` beside the checkout (CI lays it there), or $MAGCAL_SHARED_DATA."""
    return Path(os.environ.get("MAGCAL_SHARED_DATA", REPO.parent / "shared" / "data"))


@pytest.fixture(scope="session")
def data_dir() -> Path:
    path = shared_data_dir()
    if not path.is_dir():
        pytest.skip(f"real recordings not found at {path} (set MAGCAL_SHARED_DATA)")
    return path


@pytest.fixture(scope="session")
def paper_sim():
    """The default simulated calibration recording (60 s, 100 Hz) and its truth."""
    recording, truth = simulate(SimulationConfig(), seed=1)
    return recording, truth, Calibration.from_dict(truth.calibration_dict(), method="truth")
