"""Accuracy of every method on every scenario, side by side (issue 6).

    python benchmarks/bench_accuracy.py [--quick] [--seeds N]

Tables:
1. simulation, per scenario and method: median/max direction error over 2000 directions
   against the truth (magcal.accuracy), median over seeds (worst seed in brackets), and speed;
2. honesty of the refined method's 1-sigma: NEES of its 16 global parameters per seed against
   the chi-square 95 % band;
3. real data: BROAD trial 02 with a known distortion (truth T, b relative to BROAD's own
   calibration), the phone pair (no truth: field-norm spread, and heading RMSE on the
   phone's motion-capture trial).
Speed is warm (each compiled kernel is run once before timing). Real data: BROAD (Laidig et
al. 2021, CC BY 4.0); Inria smartphone benchmark (Michel et al. 2017, CeCILL 2.1).
"""

from __future__ import annotations

import argparse
import json
import time
from dataclasses import replace

import numpy as np
from _data import shared_data_dir  # benchmarks/_data.py: the one data locator
from scipy.stats import chi2

from magcal.accuracy import direction_error_summary
from magcal.calibration import calibrate
from magcal.calibration.model import Calibration
from magcal.calibration.refined import split_correction
from magcal.errors import CalibrationRefused
from magcal.recording import load_recording
from magcal.simulate import SCENARIOS, simulate
from magcal.validation import validation_table

DATA = shared_data_dir()
ROWS = {"ellipsoid": ("ellipsoid", "auto"), "method 1": ("1", "auto"),
        "method 2": ("2", "auto"), "method 2 (nominal init)": ("2", "nominal"),
        "refined": ("refined", "auto")}


def timed(recording, method, init):
    start = time.perf_counter()
    result = calibrate(recording, method, init=init)
    return result, time.perf_counter() - start


def warm_up() -> None:
    recording, _ = simulate(replace(SCENARIOS["paper"], duration_s=10.0), seed=99)
    for method, init in ROWS.values():
        calibrate(recording, method, init=init)


def true_parameters(truth) -> np.ndarray:
    k = truth.soft_iron @ truth.alignment.T
    return np.concatenate([k.ravel(), truth.offset, truth.gyro_bias, [truth.config.mag_lag_s]])


def nees(result: Calibration, truth) -> float:
    error = np.array(list(result.diagnostics["parameters"].values())) - true_parameters(truth)
    return float(error @ np.linalg.solve(np.array(result.diagnostics["parameter_covariance"]),
                                         error))


def simulation_tables(seeds: int, duration: float):
    nees_rows = []
    print(f"Direction error (deg) over 2000 directions, {seeds} seeds, {duration:.0f} s at "
          "100 Hz: median over seeds [worst seed]")
    print(f"{'scenario':9}{'method':26}{'median':>16}{'max':>16}{'samples/s':>12}")
    for scenario, config in SCENARIOS.items():
        config = replace(config, duration_s=duration)
        errors = {name: {} for name in ROWS}  # seed -> summary
        speed = {name: [] for name in ROWS}
        refusals = {name: [] for name in ROWS}
        for seed in range(seeds):
            recording, truth = simulate(config, seed)
            truth_cal = Calibration("truth", truth.offset, truth.soft_iron, truth.alignment)
            for name, (method, init) in ROWS.items():
                try:
                    result, elapsed = timed(recording, method, init)
                except CalibrationRefused as refused:
                    refusals[name].append(refused.cause)
                    continue
                errors[name][seed] = direction_error_summary(result, truth_cal)
                speed[name].append(len(recording) / elapsed)
                if method == "refined":
                    nees_rows.append((scenario, seed, nees(result, truth),
                                      result.diagnostics["time_offset_s"]))
        for name in ROWS:
            if refusals[name]:
                print(f"{scenario:9}{name:26}refused in {len(refusals[name])} of {seeds} seeds "
                      f"({', '.join(sorted(set(refusals[name])))})")
            if not errors[name]:
                continue
            med = [e["median_deg"] for e in errors[name].values()]
            mx = [e["max_deg"] for e in errors[name].values()]
            print(f"{scenario:9}{name:26}{np.median(med):>8.3f} [{max(med):5.3f}]"
                  f"{np.median(mx):>8.3f} [{max(mx):5.3f}]{np.median(speed[name]):>12.0f}")
        both = sorted(set(errors["method 2"]) & set(errors["refined"]))
        ratio = np.array([errors["method 2"][s]["median_deg"] / errors["refined"][s]["median_deg"]
                          for s in both])
        print(f"{scenario:9}{'method 2 / refined':26}{np.median(ratio):>8.1f}x "
              f"(lowest seed {ratio.min():.1f}x, "
              f"{len(both)} seeds both accepted)")
    return nees_rows


def nees_table(rows) -> None:
    low, high = chi2.ppf([0.025, 0.975], df=16)
    print(f"\nRefined: NEES of the 16 global parameters (K, b, gyro bias, lag); "
          f"95 % band [{low:.1f}, {high:.1f}]")
    print(f"{'scenario':9}{'seed':>5}{'NEES':>8}{'in band':>9}{'lag (ms)':>10}")
    for scenario, seed, value, lag in rows:
        print(f"{scenario:9}{seed:>5}{value:>8.1f}{'yes' if low <= value <= high else 'no':>9}"
              f"{1e3 * lag:>10.2f}")
    inside = sum(low <= r[2] <= high for r in rows)
    print(f"in band: {inside} of {len(rows)}")


def broad_table() -> None:
    recording = load_recording(DATA / "broad_02_distorted.csv.gz")
    truth = json.loads((DATA / "broad_02_distorted.truth.json").read_text())
    # mag_raw = T mag_broad + b: in profile terms K = S A^T = |F| T (unit field)
    field = np.median(np.linalg.norm(load_recording(
        DATA / "broad_02_slow_rotation_B.csv.gz").mag, axis=1))
    k_true = field * np.array(truth["T"])
    soft_iron, alignment = split_correction(k_true)
    truth_cal = Calibration("truth", truth["b"], soft_iron, alignment)
    print(f"\nBROAD trial 02, distorted ({len(recording)} samples, {recording.rate_hz:.0f} Hz; "
          f"|F| = {field:.1f} uT from the undistorted trial). T error: max |T_est - T| with "
          "T_est = K / |F|")
    print(f"{'method':26}{'T err':>8}{'b err (uT)':>11}{'dir. median':>12}{'dir. max':>9}"
          f"{'heading RMSE':>13}{'lag (ms)':>9}{'time (s)':>9}")
    calibrations = {}
    for name, (method, init) in ROWS.items():
        if init == "nominal":
            continue  # the nominal values describe the paper's unit, not BROAD's
        result, elapsed = timed(recording, method, init)
        calibrations[name] = result
        k_est = result.soft_iron @ result.alignment.T
        t_err = np.abs(k_est / field - truth["T"]).max()
        b_err = np.linalg.norm(result.offset - truth["b"])
        err = direction_error_summary(result, truth_cal)
        lag = result.diagnostics.get("time_offset_s")
        calibrations[name] = result
        print(f"{name:26}{t_err:>8.4f}{b_err:>11.2f}{err['median_deg']:>12.2f}"
              f"{err['max_deg']:>9.2f}{'':>13}{'' if lag is None else f'{1e3 * lag:.1f}':>9}"
              f"{elapsed:>9.2f}")
    report = validation_table(recording, calibrations)
    print("heading RMSE after calibration (VQF fusion vs motion capture):")
    for row in report.rows:
        print(f"  {row.name:30}{row.heading_rmse_deg:>8.2f} deg")


def phone_table() -> None:
    calibration = load_recording(DATA / "phone_iPhone4S_calibration_d2.csv.gz")
    trial = load_recording(DATA / "phone_iPhone4S_trial_phoning.csv.gz")
    print(f"\niPhone 4S: calibrate on the calibration motion ({len(calibration)} samples), "
          "score on the phoning trial (motion capture)")
    calibrations = {}
    for name, (method, init) in ROWS.items():
        if init == "nominal":
            continue
        result, elapsed = timed(calibration, method, init)
        calibrations[name] = result
        lag = result.diagnostics.get("time_offset_s")
        print(f"  {name:26}|m| spread {100 * result.quality['field_norm_spread']:.2f} %"
              f"{'' if lag is None else f', lag {1e3 * lag:.1f} ms'}, {elapsed:.2f} s")
    report = validation_table(trial, calibrations)
    print(report.to_text())


def speed_table() -> None:
    recording, _ = simulate(SCENARIOS["hard"], seed=0)
    print(f"\nSpeed on 60 s at 100 Hz ({len(recording)} samples), warm:")
    for name in ("method 2", "refined"):
        method, init = ROWS[name]
        _, elapsed = timed(recording, method, init)
        print(f"  {name:12}{elapsed:>7.2f} s  ({len(recording) / elapsed:,.0f} samples/s)")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="5 seeds of 30 s, no real data")
    parser.add_argument("--seeds", type=int, default=None)
    args = parser.parse_args()
    seeds = args.seeds or 5
    warm_up()
    speed_table()
    nees_table(simulation_tables(seeds, 30.0 if args.quick else 60.0))
    if not args.quick:
        broad_table()
        phone_table()


if __name__ == "__main__":
    main()
