"""Sensor-unit descriptions: scale factors, protocol and nominal magnetometer values.

Descriptions are JSON files in ``resources/sensors/``; ``--sensor`` takes either the id of a
shipped description (``kondo-paper``, ``adafruit-9dof``) or a path to a JSON file.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .errors import InputError
from .resources import resource_path

DEFAULT_SENSOR = "kondo-paper"
G0 = 9.80665  # standard gravity, m/s^2 per g


@dataclass(frozen=True)
class SensorDescription:
    id: str
    model: str
    protocol: str
    rate_hz: float
    gyro_lsb_per_deg_s: float
    accel_lsb_per_g: float
    mag_unit: str
    nominal_sensitivity: np.ndarray
    nominal_offset: np.ndarray
    mag_lsb_per_unit: float = 1.0
    description: str = ""
    extra: dict = field(default_factory=dict)

    @property
    def gyro_rad_s_per_lsb(self) -> float:
        return np.deg2rad(1.0) / self.gyro_lsb_per_deg_s

    @property
    def accel_m_s2_per_lsb(self) -> float:
        return G0 / self.accel_lsb_per_g


def available_sensors() -> list[str]:
    return sorted(p.stem for p in resource_path("sensors").glob("*.json"))


def load_sensor(spec: str | Path | None = None) -> SensorDescription:
    """Load a description by shipped id or by path; ``None`` gives the paper's unit."""
    spec = DEFAULT_SENSOR if spec is None else str(spec)
    path = Path(spec)
    if not path.suffix:
        path = resource_path("sensors", f"{spec}.json")
    if not path.is_file():
        raise InputError(
            f"sensor description '{spec}' not found: use one of {', '.join(available_sensors())} "
            "or the path of a JSON description"
        )
    try:
        raw = json.loads(path.read_text(encoding="utf-8"))
        nominal = raw.pop("mag_nominal")
        return SensorDescription(
            id=raw.pop("id"),
            model=raw.pop("model"),
            protocol=raw.pop("protocol"),
            rate_hz=float(raw.pop("rate_hz")),
            gyro_lsb_per_deg_s=float(raw.pop("gyro_lsb_per_deg_s")),
            accel_lsb_per_g=float(raw.pop("accel_lsb_per_g")),
            mag_unit=raw.pop("mag_unit"),
            nominal_sensitivity=np.asarray(nominal["sensitivity"], dtype=float),
            nominal_offset=np.asarray(nominal["offset"], dtype=float),
            mag_lsb_per_unit=float(raw.pop("mag_lsb_per_unit", 1.0)),
            description=raw.pop("description", ""),
            extra=raw,
        )
    except (ValueError, KeyError, TypeError) as exc:
        raise InputError(
            f"sensor description {path} is malformed ({exc!r}): compare it with "
            f"{resource_path('sensors', DEFAULT_SENSOR + '.json')}"
        ) from None
