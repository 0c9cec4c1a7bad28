"""Recordings with a known truth for judging verdicts (issue 18, item 4).

Two kinds, each a :class:`World` (a recording, the calibration that is true for it, and what
was drawn):

- :func:`simulated_world`: a random simulated recording off every default: 6-60 s, 2-90 deg
  swing about each axis, gyro bias 0-2 deg/s per axis, soft iron 0-5 % off-diagonal, gains
  +-15 %, misalignment 0-3 deg about a random axis, 50-200 Hz, a low or a high noise level.
- :func:`distorted_real_world`: a real calibration recording from the shared data, calibrated
  by the refined method; its calibrated field (body frame, unit size) is turned back into new
  counts through a known soft iron, offset and misalignment (:func:`distort`), which is the
  truth of the new recording.

Both make their counts with :func:`distort`, the calibration contract inverted
(``M = S A^T m_body + b``, integer counts). :func:`median_error_deg` scores a calibration or a
profile against a truth (median direction error over the sphere, :mod:`magcal.accuracy`).

Real data: BROAD (Laidig et al. 2021, CC BY 4.0); Inria smartphone benchmark (Michel et al.
2017, CeCILL 2.1).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cache
from pathlib import Path

import numpy as np
from _data import shared_data_dir  # benchmarks/_data.py: the one data locator
from scipy.spatial.transform import Rotation

from magcal.accuracy import direction_errors_deg
from magcal.calibration import calibrate
from magcal.calibration.model import Calibration
from magcal.recording import Recording, load_recording
from magcal.simulate import MOTIONS, SimulationConfig, cut, simulate

#: A recording the verdict must never refuse with method 2 or refined (issue 18).
GOOD_DURATION_S, GOOD_SWING_DEG = 30.0, 40.0
#: (magnetometer noise, fraction of the field; gyro noise, rad/s)
NOISE_LEVELS = {"low": (0.003, 0.003), "high": (0.01, 0.015)}
#: Peak roll / pitch / yaw amplitude (deg) of the simulator's calibration motion: a drawn
#: swing per axis scales it to that size.
_PEAK_DEG = np.max([amp for _, amp, _ in MOTIONS["calibration"]], axis=0)


@dataclass
class World:
    name: str
    recording: Recording
    truth: Calibration
    good: bool           # >= 30 s and every axis swung >= 40 deg
    drawn: dict = field(default_factory=dict)


def random_distortion(rng: np.random.Generator, soft_iron_max: float = 0.05,
                      misalignment_max_deg: float = 3.0) -> Calibration:
    """A unit's magnetometer: gain 150-600 counts per field (+-15 % per axis), symmetric soft
    iron off-diagonals up to ``soft_iron_max`` of the gain, offset up to 4 fields per axis,
    misalignment up to ``misalignment_max_deg`` about a random axis."""
    gain = np.exp(rng.uniform(np.log(150.0), np.log(600.0)))
    off = rng.uniform(-1.0, 1.0, (3, 3)) * rng.uniform(0.0, soft_iron_max)
    off = np.triu(off, 1) + np.triu(off, 1).T
    soft_iron = gain * (np.diag(rng.uniform(0.85, 1.15, 3)) + off)
    axis = rng.normal(size=3)
    angle = np.radians(rng.uniform(0.0, misalignment_max_deg))
    alignment = Rotation.from_rotvec(angle * axis / np.linalg.norm(axis)).as_matrix()
    return Calibration("truth", gain * rng.uniform(-4.0, 4.0, 3), soft_iron, alignment)


def distort(recording: Recording, field_body: np.ndarray, truth: Calibration) -> Recording:
    """The recording with counts ``M = S A^T m_body + b`` (rounded) for the body-frame field
    ``field_body`` (rows; NaN rows stay NaN)."""
    out = recording.slice(0)
    out.mag = np.round(truth.raw_from_body(field_body))
    out.meta = {**recording.meta, "mag_unit": "counts"}
    return out


def misalignment_deg(truth: Calibration) -> float:
    return float(np.degrees(np.linalg.norm(Rotation.from_matrix(truth.alignment).as_rotvec())))


def simulated_world(seed: int) -> World:
    """One random simulated recording (see the module's docstring for what is drawn)."""
    rng = np.random.default_rng(10_000 + seed)
    swing = rng.uniform(2.0, 90.0, 3)
    noise = ("low", "high")[seed % 2]
    mag_noise, gyro_noise = NOISE_LEVELS[noise]
    config = SimulationConfig(
        duration_s=float(rng.uniform(6.0, 60.0)), rate_hz=float(rng.uniform(50.0, 200.0)),
        motion_amplitude_scale=tuple(swing / _PEAK_DEG), heading_deg=float(rng.uniform(0, 360)),
        dip_deg=float(rng.uniform(20.0, 70.0)),
        # the simulator's magnetometer reads the body-frame field itself; distort() below
        # makes the counts, as for the real recordings
        mag_sensitivity=(1.0, 1.0, 1.0), mag_offset=(0.0, 0.0, 0.0),
        mag_alignment_zyz_deg=(0.0, 0.0, 0.0), mag_noise_rel=mag_noise, mag_quantise=False,
        gyro_noise=gyro_noise, gyro_bias_deg_s=tuple(rng.uniform(-2.0, 2.0, 3)))
    recording, _ = simulate(config, seed=seed)
    truth = random_distortion(rng)
    drawn = {"duration_s": config.duration_s, "rate_hz": config.rate_hz,
             "swing_deg": swing.tolist(), "noise": noise,
             "gyro_bias_deg_s": list(config.gyro_bias_deg_s),
             "misalignment_deg": misalignment_deg(truth)}
    good = config.duration_s >= GOOD_DURATION_S and bool(np.all(swing >= GOOD_SWING_DEG))
    return World(f"sim {seed}", distort(recording, recording.mag, truth), truth, good, drawn)


def swing_deg(recording: Recording) -> np.ndarray:
    """Half the range of the gyro-integrated angle about each body axis (a constant gyro
    bias's drift removed as a linear trend): the swing a real recording shows."""
    dt = np.diff(recording.time, prepend=recording.time[0])
    angle = np.degrees(np.cumsum(recording.gyr * dt[:, None], axis=0))
    t = recording.time - recording.time[0]
    trend = np.polynomial.polynomial.polyfit(t, angle, 1)
    detrended = angle - np.polynomial.polynomial.polyval(t, trend).T
    return (detrended.max(axis=0) - detrended.min(axis=0)) / 2


def real_sources(data: Path | None = None) -> list[Path]:
    """The real calibration recordings of the shared data (phones, BROAD's trial 02)."""
    data = data or shared_data_dir()
    return (sorted(data.glob("phone*calibration*.csv.gz"))
            + sorted(data.glob("phone_more/*calibration*.csv.gz"))
            + sorted(data.glob("broad_02_distorted.csv.gz")))


@cache
def _calibrated_source(path: Path) -> tuple[Recording, np.ndarray]:
    """A real recording and its field calibrated by the refined method (body frame)."""
    recording = load_recording(path)
    return recording, calibrate(recording, "refined").apply(recording.mag)


def distorted_real_world(path: Path, seed: int, length_s: float | None = None) -> World:
    """A real recording with a known distortion (see the module's docstring); ``length_s``
    cuts it to that length around its middle first."""
    rng = np.random.default_rng(20_000 + seed)
    recording, field_body = _calibrated_source(Path(path))
    if length_s is not None and length_s < recording.duration:
        start = (recording.duration - length_s) * rng.uniform(0.2, 0.8)
        t = recording.time - recording.time[0]
        keep = (t >= start) & (t < start + length_s)
        recording, field_body = cut(recording, start, length_s), field_body[keep]
    truth = random_distortion(rng)
    swing = swing_deg(recording)
    good = recording.duration >= GOOD_DURATION_S and bool(np.all(swing >= GOOD_SWING_DEG))
    name = Path(path).name.removesuffix(".csv.gz") + (f" {length_s:.0f} s" if length_s else "")
    drawn = {"duration_s": recording.duration, "rate_hz": recording.rate_hz,
             "swing_deg": swing.tolist(), "misalignment_deg": misalignment_deg(truth)}
    return World(f"{name} #{seed}", distort(recording, field_body, truth), truth, good, drawn)


def real_worlds(copies: int = 2, cut_s: float | None = 24.0,
                data: Path | None = None) -> list[World]:
    """``copies`` distorted copies of every real calibration recording, and as many of a
    ``cut_s`` cut of each (None: no cuts)."""
    worlds = []
    for index, path in enumerate(real_sources(data)):
        for copy in range(copies):
            seed = 100 * index + copy
            worlds.append(distorted_real_world(path, seed))
            if cut_s:
                worlds.append(distorted_real_world(path, seed + 50, cut_s))
    return worlds


def as_calibration(estimate: Calibration | dict) -> Calibration:
    """A calibration, or a profile document's (CONTRACTS.md 3)."""
    if isinstance(estimate, Calibration):
        return estimate
    return Calibration.from_dict(estimate["calibration"], estimate.get("method", "profile"))


def median_error_deg(estimate: Calibration | dict, truth: Calibration) -> float:
    """Median direction error (deg) over the sphere of a calibration or profile."""
    return float(np.median(direction_errors_deg(as_calibration(estimate), truth)))
