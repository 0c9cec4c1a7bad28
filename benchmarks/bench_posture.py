"""Posture and the paper's Table 2 on simulated and real recordings (issue 3).

    python benchmarks/bench_posture.py            # everything (a few minutes on 2 cores)
    python benchmarks/bench_posture.py --skip-real

Every table gives heading and inclination RMSE (deg, BROAD metrics, constant heading offset
removed) with VQF's magnetic disturbance rejection off (the validate default: the table then
measures the calibration) and on. Real data: /work/shared/data (BROAD, CC BY 4.0, Laidig et
al. 2021; Inria smartphone benchmark, CeCILL 2.1, Michel et al. 2017).
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from magcal.calibration.model import Calibration
from magcal.errors import CalibrationRefused
from magcal.posture import fuse_vqf, integrate_gyro
from magcal.recording import Recording, load_recording
from magcal.simulate import SimulationConfig, simulate
from magcal.validation import validation_table

try:
    from magcal.calibration import METHODS, calibrate
except ImportError:  # calibration methods not available: the truth rows still run
    METHODS, calibrate = (), None

DATA = Path(__file__).resolve().parents[2] / "shared" / "data"
SIM_CALIBRATION_SEED, SIM_VALIDATION_SEED = 1, 2
HEADING_LIMIT_DEG, TRUTH_MARGIN_DEG = 1.0, 0.15


def calibrations_for(recording: Recording) -> dict[str, Calibration]:
    """Every importable method on ``recording``; refusals are printed, not fatal."""
    out = {}
    for method in METHODS:
        start = time.perf_counter()
        try:
            out[_row_name(method)] = calibrate(recording, method=method)
        except CalibrationRefused as exc:
            print(f"  {_row_name(method)} refused ({exc.cause}): {exc}")
            continue
        print(f"  {_row_name(method)}: calibrated in {time.perf_counter() - start:.1f} s")
    return out


def _row_name(method: str) -> str:
    return f"method {method}" if method.isdigit() else method


def print_table(title: str, recording: Recording, calibrations: dict[str, Calibration]) -> dict:
    """Table 2 with rejection off and on; returns the heading RMSE per row (rejection off)."""
    off, on = (validation_table(recording, calibrations, mag_rejection=flag)
               for flag in (False, True))
    print(f"\n{title}\n  ({off.moving_samples} scored samples of {off.samples}; "
          "heading / inclination RMSE in deg; rejection = VQF magnetic disturbance rejection)")
    width = max(len(r.name) for r in off.rows) + 2
    print(f"  {'':{width}}{'rejection off':>22}{'rejection on':>22}{'offset':>9}")
    for a, b in zip(off.rows, on.rows):
        print(f"  {a.name:{width}}{a.heading_rmse_deg:>12.2f} /{a.inclination_rmse_deg:>6.2f}"
              f"   {b.heading_rmse_deg:>12.2f} /{b.inclination_rmse_deg:>6.2f}"
              f"{a.heading_offset_deg:>9.1f}")
    for c in off.consistency:
        print(f"  consistency {c.name}: |m| spread {c.field_norm_spread_pct:.2f} %, dip "
              f"{c.dip_mean_deg:.2f} +- {c.dip_spread_deg:.2f} deg ({c.still_samples} still)")
    return {r.name: r.heading_rmse_deg for r in off.rows}


def simulated_table() -> None:
    config = SimulationConfig()
    print(f"Simulated ('paper' scenario: gyro bias {config.gyro_bias_deg_s} deg/s, lever arm "
          f"{config.lever_arm_m} m): calibration motion seed {SIM_CALIBRATION_SEED}, "
          f"validation motion seed {SIM_VALIDATION_SEED}, {config.duration_s:.0f} s each")
    cal_rec, truth = simulate(config, SIM_CALIBRATION_SEED)
    val_rec, _ = simulate(SimulationConfig(motion="validation"), SIM_VALIDATION_SEED)
    calibrations = calibrations_for(cal_rec)
    calibrations["simulator truth"] = Calibration.from_dict(truth.calibration_dict(),
                                                            method="truth")
    heading = print_table("Table 2 analogue, simulated validation motion", val_rec, calibrations)
    if "fusion + method 2" in heading:
        m2, best = heading["fusion + method 2"], heading["fusion + simulator truth"]
        verdict = m2 <= HEADING_LIMIT_DEG and m2 - best <= TRUTH_MARGIN_DEG
        print(f"  method 2: {m2:.2f} deg (limit {HEADING_LIMIT_DEG}), {m2 - best:+.2f} deg from "
              f"the true calibration (limit {TRUTH_MARGIN_DEG}): {'PASS' if verdict else 'FAIL'}")


def broad_truth() -> Calibration:
    """The known distortion's inverse, ``mag_broad = T^-1 (M - b)``: BROAD's own calibration
    (in uT, not unit field: VQF and the consistency numbers do not depend on the scale)."""
    truth = json.loads((DATA / "broad_02_distorted.truth.json").read_text())
    return Calibration("broad-own", truth["b"], truth["T"])


def real_tables() -> None:
    broad = load_recording(DATA / "broad_02_distorted.csv.gz")
    print(f"\nBROAD trial 02 distorted ({broad.rate_hz:.1f} Hz, {broad.duration:.0f} s):")
    calibrations = {**calibrations_for(broad), "BROAD's own calibration": broad_truth()}
    print_table("broad_02_distorted: calibrate and validate on the whole recording",
                broad, calibrations)
    first, second = broad.split(0.5)
    print("\nSplit: first half calibrates")
    calibrations = {**calibrations_for(first), "BROAD's own calibration": broad_truth()}
    print_table("broad_02_distorted: validate on the second half", second, calibrations)

    phone_cal = load_recording(DATA / "phone_iPhone4S_calibration_d2.csv.gz")
    phone_trial = load_recording(DATA / "phone_iPhone4S_trial_phoning.csv.gz")
    print(f"\niPhone 4S: calibrate on {phone_cal.name} ({phone_cal.duration:.0f} s)")
    print_table(f"iPhone 4S: validate on {phone_trial.name} (room frame not aligned with "
                "north: offset removed)", phone_trial, calibrations_for(phone_cal))


def speed() -> None:
    recording, truth = simulate(SimulationConfig(motion="validation", duration_s=60), 3)
    calibration = Calibration.from_dict(truth.calibration_dict(), method="truth")
    jobs = {"gyro integration": lambda: integrate_gyro(recording),
            "VQF offline 9D": lambda: fuse_vqf(recording, calibration),
            "VQF real-time 9D": lambda: fuse_vqf(recording, calibration, variant="real-time"),
            "validation_table (3 rows)": lambda: validation_table(recording,
                                                                  {"truth": calibration})}
    print(f"\nSpeed, {recording.duration:.0f} s at {recording.rate_hz:.0f} Hz "
          f"({len(recording)} samples), best of 5:")
    for name, job in jobs.items():
        best = min(_timed(job) for _ in range(5))
        print(f"  {name:28}{1e3 * best:8.1f} ms")


def _timed(job) -> float:
    start = time.perf_counter()
    job()
    return time.perf_counter() - start


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--skip-real", action="store_true", help="simulated rows and speed only")
    args = parser.parse_args()
    print(f"Calibration methods importable: {', '.join(METHODS) or 'none'}")
    simulated_table()
    if not args.skip_real:
        real_tables()
    speed()


if __name__ == "__main__":
    main()
