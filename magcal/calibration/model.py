"""The calibration every method produces: ``m_body = A S^-1 (M - b)`` (CONTRACTS.md 1)."""

from __future__ import annotations

import copy
from dataclasses import dataclass, field

import numpy as np

from ..geometry import zyz_deg
from .methods import aligning_names

#: Methods that estimate the alignment A; the others fix it to the identity.
ALIGNING_METHODS = aligning_names() | {"truth"}


@dataclass
class Calibration:
    """A magnetometer calibration and what is known about its quality.

    ``offset`` b (raw units), ``soft_iron`` S (raw units per unit field), ``alignment`` A
    (rotation magnetometer frame -> body frame). ``uncertainty`` holds 1-sigma values per
    parameter where the method gives them; ``quality`` the numbers of
    :mod:`magcal.calibration.quality`; ``history`` the convergence of every parameter
    (time axis plus one array per parameter), ``diagnostics`` everything else a method reports.
    ``gyro_bias_rad_s`` and ``time_offset_s`` (magnetometer behind the gyro) where the method
    estimates them (the refined method).
    """

    method: str
    offset: np.ndarray
    soft_iron: np.ndarray
    alignment: np.ndarray = field(default_factory=lambda: np.eye(3))
    uncertainty: dict = field(default_factory=dict)
    quality: dict = field(default_factory=dict)
    history: dict = field(default_factory=dict)
    diagnostics: dict = field(default_factory=dict)
    gyro_bias_rad_s: np.ndarray | None = None
    time_offset_s: float | None = None

    def __post_init__(self):
        self.offset = np.asarray(self.offset, dtype=float).reshape(3)
        self.soft_iron = np.asarray(self.soft_iron, dtype=float).reshape(3, 3)
        self.alignment = np.asarray(self.alignment, dtype=float).reshape(3, 3)

    @property
    def sensitivity(self) -> np.ndarray:
        return np.diag(self.soft_iron).copy()

    @property
    def estimates_alignment(self) -> bool:
        return self.method in ALIGNING_METHODS

    @property
    def alignment_zyz_deg(self) -> np.ndarray:
        return zyz_deg(self.alignment)

    @property
    def correction_matrix(self) -> np.ndarray:
        """``A S^-1``: raw (offset removed) to calibrated body-frame field."""
        return self.alignment @ np.linalg.inv(self.soft_iron)

    def apply(self, mag: np.ndarray) -> np.ndarray:
        """Calibrated unit field in the body frame for raw readings (rows)."""
        return (np.asarray(mag, dtype=float) - self.offset) @ self.correction_matrix.T

    def raw_from_body(self, m_body: np.ndarray) -> np.ndarray:
        """The inverse model: raw readings for body-frame fields (rows)."""
        return np.asarray(m_body) @ (self.soft_iron @ self.alignment.T).T + self.offset

    def calibration_dict(self, with_paper_fields: bool = True) -> dict:
        out = {"offset": self.offset.tolist(), "soft_iron": self.soft_iron.tolist(),
               "alignment": self.alignment.tolist()}
        if with_paper_fields:
            out["sensitivity"] = self.sensitivity.tolist()
            out["alignment_zyz_deg"] = self.alignment_zyz_deg.tolist()
        if self.gyro_bias_rad_s is not None:
            out["gyro_bias_rad_s"] = np.asarray(self.gyro_bias_rad_s, dtype=float).tolist()
        if self.time_offset_s is not None:
            out["time_offset_s"] = float(self.time_offset_s)
        return out

    def copy(self) -> Calibration:
        return copy.deepcopy(self)

    @classmethod
    def from_dict(cls, calibration: dict, method: str = "unknown", **kw) -> Calibration:
        return cls(method, calibration["offset"], calibration["soft_iron"],
                   calibration.get("alignment", np.eye(3)),
                   gyro_bias_rad_s=calibration.get("gyro_bias_rad_s"),
                   time_offset_s=calibration.get("time_offset_s"), **kw)

    @classmethod
    def identity(cls, offset=(0.0, 0.0, 0.0), scale: float = 1.0) -> Calibration:
        """No calibration: readings taken as they are (scaled to about unit field)."""
        return cls("none", offset, np.eye(3) * scale)
