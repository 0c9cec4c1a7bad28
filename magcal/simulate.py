"""The paper's experiment in software: a body-worn unit on a segment rotating about a joint.

The segment performs reciprocating rotations about its three axes (the paper's manual 3-axis
back-and-forth motion), the unit sits on a lever arm from the joint (so the accelerometer sees
centripetal and tangential acceleration), and the sensors have the imperfections a real unit
has: gyro noise and bias, a magnetometer with per-axis sensitivity, offset, optional soft-iron
off-diagonals, misalignment to the gyro, noise, integer quantisation and an optional time lag.

The magnetometer model is the calibration contract inverted:
``M = S A^T m_body + b``, ``m_body = R(t - lag)^T m_world``, ``|m_world| = 1``.

:func:`simulate` gives a whole recording and its truth; :class:`Simulator` produces samples
for any times in sequence, which is what the emulated sensor unit streams.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from . import __version__
from .geometry import euler_deg, from_zyz_deg, wxyz
from .recording import Recording
from .sensors import G0

#: Each phase: (relative duration, amplitudes roll/pitch/yaw in degrees, frequencies in Hz).
Phase = tuple[float, tuple[float, float, float], tuple[float, float, float]]
_F = (0.40, 0.40, 0.35)
MOTIONS: dict[str, list[Phase]] = {
    # Hold still, then back and forth about x, y, z in turn, then all three together.
    "calibration": [(1, (70, 0, 0), _F), (1, (0, 60, 0), _F), (1, (0, 0, 80), _F),
                    (1.75, (90, 70, 170), (0.31, 0.43, 0.23))],
    # A second, different motion for validating posture (slower, heading wanders).
    "validation": [(1, (35, 30, 100), (0.21, 0.27, 0.07)), (1, (55, 20, 60), (0.33, 0.17, 0.11))],
    # Degenerate motions the excitation check must refuse.
    "yaw-only": [(1, (0, 0, 90), _F)],
    "single-plane": [(1, (0, 70, 0), _F)],
    "static": [],
}


_SOFT_IRON_PATTERN = np.array([[0.0, 1.0, -0.6], [1.0, 0.0, 0.8], [-0.6, 0.8, 0.0]])


@dataclass
class SimulationConfig:
    duration_s: float = 60.0
    rate_hz: float = 100.0
    #: A lower-rate magnetometer (None: a field sample on every row): the rows without a
    #: field sample hold NaN, as a unit's recording does (CONTRACTS.md 2).
    mag_rate_hz: float | None = None
    motion: str = "calibration"
    still_s: float = 3.0  # still period at the start (the "hold still" step)
    lever_arm_m: tuple[float, float, float] = (0.0, 0.0, -0.25)  # joint -> unit, body frame
    heading_deg: float = 30.0
    #: Scales every phase's rotation amplitudes (1.0: the paper-like motion; "other worlds":
    #: a gentler or brisker operator).
    motion_amplitude_scale: float = 1.0
    dip_deg: float = 50.0  # magnetic inclination (Akita: ~50 deg)
    # Magnetometer (counts), resembling the paper's Table 1.
    mag_sensitivity: tuple[float, float, float] = (236.0, 212.0, 258.0)
    mag_offset: tuple[float, float, float] = (-1003.0, -872.0, -1098.0)
    mag_soft_iron_offdiag: float = 0.0  # relative size of symmetric off-diagonal soft iron
    mag_alignment_zyz_deg: tuple[float, float, float] = (-1.57, -0.83, 0.23)  # psi, theta, phi
    mag_noise_rel: float = 0.005  # 1-sigma noise as a fraction of the field
    mag_quantise: bool = True
    mag_lag_s: float = 0.0
    # Gyroscope (rad/s) and accelerometer (m/s^2), body frame.
    gyro_noise: float = 0.01
    gyro_bias_deg_s: tuple[float, float, float] = (0.08, -0.05, 0.06)
    gyro_lsb_per_deg_s: float | None = 14.375
    acc_noise: float = 0.03
    acc_lsb_per_g: float | None = 256.0

    def with_overrides(self, **kw) -> SimulationConfig:
        return replace(self, **{k: v for k, v in kw.items() if v is not None})


SCENARIOS: dict[str, SimulationConfig] = {
    "paper": SimulationConfig(),
    # METHOD.md / issue 6: what breaks the paper's assumptions on real body-worn units.
    "hard": SimulationConfig(mag_soft_iron_offdiag=0.03, gyro_bias_deg_s=(0.5, -0.4, 0.3),
                             mag_lag_s=0.010, mag_alignment_zyz_deg=(25.0, 1.6, -23.8)),
}


@dataclass
class Truth:
    """What the simulator knows: the calibration in profile form, and the nuisances."""

    offset: np.ndarray
    soft_iron: np.ndarray
    alignment: np.ndarray
    gyro_bias: np.ndarray
    field_world: np.ndarray
    config: SimulationConfig
    seed: int
    extra: dict = field(default_factory=dict)

    @property
    def sensitivity(self) -> np.ndarray:
        return np.diag(self.soft_iron).copy()

    def calibration_dict(self) -> dict:
        from .geometry import zyz_deg
        return {"offset": self.offset.tolist(), "soft_iron": self.soft_iron.tolist(),
                "alignment": self.alignment.tolist(), "sensitivity": self.sensitivity.tolist(),
                "alignment_zyz_deg": zyz_deg(self.alignment).tolist()}

    def to_dict(self) -> dict:
        return {"format": "magcal-truth", "software": f"magcal {__version__}",
                "model": "M = soft_iron @ alignment.T @ m_body + offset, |m_world| = 1",
                "calibration": self.calibration_dict(),
                "gyro_bias_rad_s": self.gyro_bias.tolist(),
                "mag_lag_s": self.config.mag_lag_s, "field_world_enu": self.field_world.tolist(),
                "seed": self.seed, "config": asdict(self.config)}

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), indent=1) + "\n"

    def save(self, path: str | Path) -> None:
        from .outputs import write_atomic

        write_atomic(Path(path), self.to_json())


class Simulator:
    """Deterministic per seed; :meth:`sample` draws noise in call order."""

    def __init__(self, config: SimulationConfig | None = None, seed: int = 0):
        self.config = cfg = config or SimulationConfig()
        if cfg.motion not in MOTIONS:
            raise ValueError(f"unknown motion '{cfg.motion}': one of {', '.join(MOTIONS)}")
        self.seed = seed
        self.rng = np.random.default_rng(seed)
        # A fixed off-diagonal pattern: the seed changes the noise and not the unit, so a
        # validation recording with another seed is the same unit.
        off = cfg.mag_soft_iron_offdiag * np.mean(cfg.mag_sensitivity) * _SOFT_IRON_PATTERN
        dip = np.radians(cfg.dip_deg)
        self.truth = Truth(
            offset=np.array(cfg.mag_offset, float),
            soft_iron=np.diag(cfg.mag_sensitivity) + off,
            alignment=from_zyz_deg(cfg.mag_alignment_zyz_deg),
            gyro_bias=np.radians(cfg.gyro_bias_deg_s),
            field_world=np.array([0.0, np.cos(dip), -np.sin(dip)]),
            config=cfg, seed=seed)
        self._phases = self._schedule()

    def _schedule(self) -> list[tuple[float, float, np.ndarray, np.ndarray]]:
        cfg = self.config
        phases = MOTIONS[cfg.motion]
        total = sum(p[0] for p in phases) or 1.0
        moving = max(cfg.duration_s - cfg.still_s, 0.0)
        t0, out = cfg.still_s, []
        for weight, amp, freq in phases:
            length = moving * weight / total
            if length <= 0:  # shorter than the still start: no motion at all
                continue
            out.append((t0, length, np.radians(amp) * cfg.motion_amplitude_scale, np.asarray(freq)))
            t0 += length
        return out

    def angles(self, t: np.ndarray) -> np.ndarray:
        """Roll, pitch, yaw (rad) of the segment at times ``t``, smooth in time."""
        t = np.atleast_1d(np.asarray(t, float))
        out = np.zeros((len(t), 3))
        for start, length, amp, freq in self._phases:
            u = np.clip((t - start) / length, 0.0, 1.0)
            ramp = min(1.0, length / 4) / length  # 1 s raised-cosine taper at both ends
            window = np.sin(np.pi / 2 * np.clip(np.minimum(u, 1 - u) / ramp, 0, 1)) ** 2
            out += window[:, None] * amp * np.sin(2 * np.pi * freq * (t - start)[:, None])
        out[:, 2] += np.radians(self.config.heading_deg)
        return out

    def orientation(self, t: np.ndarray) -> Rotation:
        a = self.angles(t)
        return Rotation.from_euler("ZYX", a[:, ::-1])

    def sample(self, t: np.ndarray) -> dict[str, np.ndarray]:
        """Sensor readings at times ``t`` (s): gyr, acc, mag (raw counts) and the truth."""
        cfg, truth, rng = self.config, self.truth, self.rng
        t = np.atleast_1d(np.asarray(t, float))
        h = 1e-4
        rot = self.orientation(t)
        omega = (self.orientation(t - h).inv() * self.orientation(t + h)).as_rotvec() / (2 * h)
        lever = np.asarray(cfg.lever_arm_m)
        hh = 1e-3
        pos = [self.orientation(t + k * hh).apply(lever) for k in (-1, 0, 1)]
        accel_world = (pos[0] - 2 * pos[1] + pos[2]) / hh**2
        specific_force = rot.inv().apply(accel_world + [0.0, 0.0, G0])
        m_body = self.orientation(t - cfg.mag_lag_s).inv().apply(truth.field_world)
        m_mag = m_body @ truth.alignment  # rows: A^T m_body
        noise = cfg.mag_noise_rel * np.mean(cfg.mag_sensitivity)
        mag = m_mag @ truth.soft_iron.T + truth.offset + rng.normal(0, noise, m_mag.shape)
        gyr = omega + truth.gyro_bias + rng.normal(0, cfg.gyro_noise, omega.shape)
        acc = specific_force + rng.normal(0, cfg.acc_noise, omega.shape)
        if cfg.mag_quantise:
            mag = np.round(mag)
        if cfg.gyro_lsb_per_deg_s:
            q = np.radians(1.0) / cfg.gyro_lsb_per_deg_s
            gyr = np.round(gyr / q) * q
        if cfg.acc_lsb_per_g:
            q = G0 / cfg.acc_lsb_per_g
            acc = np.round(acc / q) * q
        return {"gyr": gyr, "acc": acc, "mag": mag, "quat": wxyz(rot), "omega": omega,
                "euler_deg": euler_deg(rot)}

    def recording(self) -> Recording:
        cfg = self.config
        t = np.arange(int(round(cfg.duration_s * cfg.rate_hz))) / cfg.rate_hz
        s = self.sample(t)
        meta = {"source": f"magcal simulate (seed {self.seed}, motion {cfg.motion})",
                "mag_unit": "counts", "unit_id": f"SIM-{self.seed:04d}"}
        mag = s["mag"]
        if cfg.mag_rate_hz:
            mag[~field_rows(t, cfg.mag_rate_hz)] = np.nan
            meta["mag_rate_hz"] = f"{cfg.mag_rate_hz:g}"
        return Recording(t, s["gyr"], s["acc"], mag, ref_quat=s["quat"],
                         ref_euler_deg=s["euler_deg"], meta=meta)


def field_rows(time: np.ndarray, mag_rate_hz: float) -> np.ndarray:
    """Rows a magnetometer at ``mag_rate_hz`` fills: the first inertial sample at or after each
    of its own samples (a unit sends the latest field with the next inertial packet). The
    field value is the one at the row's time: the simulated lag stays ``mag_lag_s``."""
    ticks = np.floor((time - time[0]) * mag_rate_hz + 1e-9)
    return np.diff(ticks, prepend=-1.0) > 0


def simulate(config: SimulationConfig | None = None, seed: int = 0) -> tuple[Recording, Truth]:
    sim = Simulator(config, seed)
    return sim.recording(), sim.truth


# --- Perturbations of a recording (real or simulated): the "other worlds" of the robustness
# benchmark and tests. Each returns a new recording; the input is left as it is.

def cut(recording: Recording, start_s: float, length_s: float) -> Recording:
    """``length_s`` seconds from ``start_s`` after the recording's first sample."""
    t = recording.time - recording.time[0]
    keep = np.flatnonzero((t >= start_s) & (t < start_s + length_s))
    return recording.slice(int(keep[0]), int(keep[-1]) + 1)


def decimate(recording: Recording, factor: int) -> Recording:
    """Every ``factor``-th sample (a slower unit sampling the same motion)."""
    s = np.s_[::factor]

    def opt(a):
        return None if a is None else a[s]

    out = Recording(recording.time[s], recording.gyr[s], recording.acc[s], recording.mag[s],
                    opt(recording.ref_quat), opt(recording.ref_euler_deg),
                    {k: v[s] for k, v in recording.extra.items()}, dict(recording.meta),
                    recording.source)
    return _restate_mag_rate(out)


def decimate_field(recording: Recording, factor: int) -> Recording:
    """Every ``factor``-th field sample, the others left NaN, every inertial row kept (the
    same motion seen by a magnetometer ``factor`` times slower than the gyro)."""
    rows = np.flatnonzero(recording.has_field)
    out = recording.slice(0)
    out.mag = recording.mag.copy()
    out.mag[rows[np.arange(len(rows)) % factor != 0]] = np.nan
    return _restate_mag_rate(out)


def _restate_mag_rate(recording: Recording) -> Recording:
    """A ``mag_rate_hz`` metadata line measured again (decimation changed the field's rate)."""
    recording.meta.pop("mag_rate_hz", None)
    if not recording.has_field.all():
        recording.meta["mag_rate_hz"] = f"{recording.mag_rate_hz:.6g}"
    return recording


def _noise_level(signal: np.ndarray) -> np.ndarray:
    """Per-axis white-noise 1-sigma from second differences (robust to the motion)."""
    second = np.diff(signal, n=2, axis=0)
    return 1.4826 * np.median(np.abs(second - np.median(second, axis=0)), axis=0) / np.sqrt(6)


def add_still(recording: Recording, seconds: float, seed: int = 0) -> Recording:
    """A still stretch before the motion: the first reading held, with the recording's noise."""
    rng = np.random.default_rng(seed)
    n = round(seconds / recording.sample_period)
    still_time = recording.time[0] - recording.sample_period * np.arange(n, 0, -1)
    held = {}
    for name in ("gyr", "acc", "mag"):
        values = getattr(recording, name)
        samples = recording.field_mag if name == "mag" else values
        level = samples[0] * (name != "gyr")  # a still gyro reads zero (plus its noise)
        held[name] = np.vstack([level + rng.normal(0, _noise_level(samples), (n, 3)), values])
    if not recording.has_field.all():  # the still stretch's field at the field's rate
        held["mag"][:n][~field_rows(still_time, recording.mag_rate_hz)] = np.nan

    def pad(a):
        return None if a is None else np.vstack([np.repeat(a[:1], n, axis=0), a])

    return Recording(np.concatenate([still_time, recording.time]), held["gyr"], held["acc"],
                     held["mag"], pad(recording.ref_quat), pad(recording.ref_euler_deg),
                     meta=dict(recording.meta), source=recording.source)


def add_disturbance(recording: Recording, start_s: float, length_s: float = 2.0,
                    strength: float = 0.5, direction=(0.6, -0.48, 0.64)) -> Recording:
    """A magnet-like field passing by: a fixed sensor-frame vector of ``strength`` times the
    field's size, raised-cosine in time over ``length_s`` seconds from ``start_s``."""
    t = recording.time - recording.time[0]
    u = np.clip((t - start_s) / length_s, 0.0, 1.0)
    bump = np.where((u > 0) & (u < 1), np.sin(np.pi * u) ** 2, 0.0)
    field = recording.field_mag
    field_size = np.median(np.linalg.norm(field - np.median(field, axis=0), axis=1))
    out = recording.slice(0)
    out.mag = recording.mag + strength * field_size * bump[:, None] * np.asarray(direction)
    return out
