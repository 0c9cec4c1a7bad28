"""Posture and the paper's Table 2 on simulated and real recordings (issue 3).

    python benchmarks/bench_posture.py            # everything (a few minutes on 2 cores)
    python benchmarks/bench_posture.py --skip-real
    python benchmarks/bench_posture.py --rejection-only   # rejection settings, before/after

Every table gives heading and inclination RMSE (deg, BROAD metrics, constant heading offset
removed) with VQF's magnetic disturbance rejection off (the validate default: the table then
measures the calibration) and on. The rejection tables compare, with rejection on, VQF's
defaults ("before") with the settings a good profile allows (magcal.posture.rejection_settings,
"after"), on clean motions and with a simulated magnet. Real data: ../shared/data beside the
checkout or $MAGCAL_SHARED_DATA (BROAD, CC BY 4.0, Laidig et al. 2021; Inria smartphone
benchmark, CeCILL 2.1, Michel et al. 2017).
"""

from __future__ import annotations

import argparse
import csv
import json
import time
from dataclasses import replace

import numpy as np
from _data import shared_data_dir  # benchmarks/_data.py: the one data locator

from magcal.calibration.model import Calibration
from magcal.errors import CalibrationRefused
from magcal.geometry import rotation_from_wxyz
from magcal.posture import fuse_vqf, integrate_gyro, reference_quaternions
from magcal.recording import Recording, load_recording
from magcal.simulate import SCENARIOS, SimulationConfig, simulate
from magcal.validation import (
    error_angles,
    heading_offset,
    moving_mask,
    remove_heading_offset,
    score,
    validation_table,
)

try:
    from magcal.calibration import METHODS, calibrate
except ImportError:  # calibration methods not available: the truth rows still run
    METHODS, calibrate = (), None




DATA = shared_data_dir()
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
    for a, b in zip(off.rows, on.rows, strict=True):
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


# --- Rejection settings: VQF's defaults (before) against a good profile's (after) ----------

#: The simulated magnet: a world-fixed extra field (units of the earth field) switched on over
#: MAGNET_RAMP_S at MAGNET_START_S for MAGNET_LENGTH_S; scored until MAGNET_AFTER_S after it.
MAGNET_START_S, MAGNET_LENGTH_S, MAGNET_RAMP_S, MAGNET_AFTER_S = 25.0, 8.0, 0.5, 10.0
MAGNETS = {"magnet 0.6 east": (0.6, 0.0, 0.0), "magnet 0.6 up": (0.0, 0.0, 0.6)}
REJECTION_METHODS = ("2", "ellipsoid")
SETTINGS = {"off": {"mag_rejection": False}, "on, VQF defaults": {"profile_settings": False},
            "on, profile settings": {}}


def with_magnet(recording: Recording, calibration: Calibration, field_world) -> Recording:
    """``recording`` with a magnet-like world-fixed field added to the raw magnetometer."""
    t = recording.time
    start, end = MAGNET_START_S, MAGNET_START_S + MAGNET_LENGTH_S
    weight = np.clip(np.minimum(t - start, end - t) / MAGNET_RAMP_S, 0.0, 1.0)
    body = rotation_from_wxyz(recording.ref_quat).inv().apply(field_world) * weight[:, None]
    out = recording.slice(0)
    out.mag = recording.mag + body @ (calibration.soft_iron @ calibration.alignment.T).T
    return out


def heading_rmse(recording: Recording, calibration: Calibration, **options) -> float:
    q_ref = reference_quaternions(recording)
    scored = moving_mask(recording) & np.isfinite(q_ref[:, 0])
    return score("", fuse_vqf(recording, calibration, **options), q_ref, scored).heading_rmse_deg


def magnet_rmse(recording: Recording, truth: Calibration, calibration: Calibration,
                field_world, **options) -> float:
    """Heading RMSE during the magnet and MAGNET_AFTER_S after it; the heading offset is the
    clean recording's, so a heading the magnet pulled away counts in full."""
    q_ref = reference_quaternions(recording)
    scored = moving_mask(recording)
    clean = fuse_vqf(recording, calibration, **options)
    offset = heading_offset(clean.quat[scored], q_ref[scored])
    disturbed = fuse_vqf(with_magnet(recording, truth, field_world), calibration, **options)
    t = recording.time
    window = (t >= MAGNET_START_S) & (t <= MAGNET_START_S + MAGNET_LENGTH_S + MAGNET_AFTER_S)
    heading, _ = error_angles(remove_heading_offset(disturbed.quat, offset)[window],
                              q_ref[window])
    return float(np.degrees(np.sqrt(np.mean(heading ** 2))))


def quiet_calibrations(recording: Recording, methods=REJECTION_METHODS) -> dict[str, Calibration]:
    out = {}
    for method in methods:
        try:
            out[_row_name(method)] = calibrate(recording, method=method)
        except CalibrationRefused as exc:
            print(f"    {_row_name(method)} refused on {recording.name}: {exc.cause}")
    return out


def _spread(calibration: Calibration) -> str:
    q = calibration.quality
    if "field_norm_spread" not in q:
        return "   -"
    return f"{100 * max(q['field_norm_spread'], q['residual_rms']):4.1f}"


def _row(label: str, calibration: Calibration, numbers: list[float]) -> None:
    print(f"  {label:46}{_spread(calibration):>6}" + "".join(f"{x:>10.2f}" for x in numbers))


def _header(title: str) -> None:
    print(f"\n{title}\n  {'':46}{'r %':>6}" + "".join(f"{n[:9]:>10}" for n in
                                                      ("off", "defaults", "profile")))


def simulated_rejection_table(seeds=(2, 3, 4), rates=(50.0, 100.0, 200.0)) -> None:
    _header("Rejection settings, simulated validation motions (heading RMSE deg; r: the "
            "profile's field-norm residual)")
    magnets = []
    for name, config in SCENARIOS.items():
        for rate in rates:
            cal_rec, truth = simulate(replace(config, rate_hz=rate), SIM_CALIBRATION_SEED)
            truth_cal = Calibration.from_dict(truth.calibration_dict(), method="truth")
            profiles = quiet_calibrations(cal_rec)
            for seed in seeds:
                val_rec, _ = simulate(replace(config, motion="validation", rate_hz=rate), seed)
                for label, cal in profiles.items():
                    _row(f"{name} {rate:.0f} Hz seed {seed} {label}", cal,
                         [heading_rmse(val_rec, cal, **o) for o in SETTINGS.values()])
                    if rate == 100.0 and seed == seeds[0]:
                        magnets.append((f"{name} {label}", val_rec, truth_cal, cal))
    _header(f"Simulated magnet ({MAGNET_LENGTH_S:.0f} s from t = {MAGNET_START_S:.0f} s; heading "
            f"RMSE deg during it and {MAGNET_AFTER_S:.0f} s after)")
    for label, val_rec, truth_cal, cal in magnets:
        for magnet, field_world in MAGNETS.items():
            _row(f"{label}, {magnet}", cal, [magnet_rmse(val_rec, truth_cal, cal, field_world, **o)
                                             for o in SETTINGS.values()])


def real_rejection_table() -> None:
    _header("Rejection settings, real recordings (heading RMSE deg)")
    broad = load_recording(DATA / "broad_02_distorted.csv.gz")
    for label, cal in {**quiet_calibrations(broad), "BROAD's own": broad_truth()}.items():
        _row(f"broad_02_distorted {label}", cal,
             [heading_rmse(broad, cal, **o) for o in SETTINGS.values()])
    pairs = [("phone_iPhone4S_trial_phoning", "phone_iPhone4S_calibration_d2", DATA)]
    with open(DATA / "phone_more" / "pairs.csv", newline="") as handle:
        pairs += [(r["trial"], r["calibration"], DATA / "phone_more")
                  for r in csv.DictReader(handle)]
    totals: dict[str, list[float]] = {}
    for trial_name, cal_name, folder in pairs:
        trial = load_recording(folder / f"{trial_name}.csv.gz")
        for label, cal in quiet_calibrations(load_recording(folder / f"{cal_name}.csv.gz")).items():
            numbers = [heading_rmse(trial, cal, **o) for o in SETTINGS.values()]
            totals.setdefault(label, []).append(numbers)
            _row(f"{trial_name.replace('phone_', '')[:36]} {label}", cal, numbers)
    for label, rows in totals.items():
        _row(f"phone trials, mean of {len(rows)} ({label})", Calibration.identity(),
             list(np.mean(rows, axis=0)))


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
    parser.add_argument("--rejection-only", action="store_true",
                        help="only the rejection-settings tables (before/after)")
    args = parser.parse_args()
    print(f"Calibration methods importable: {', '.join(METHODS) or 'none'}")
    if not args.rejection_only:
        simulated_table()
    simulated_rejection_table()
    if not args.skip_real:
        if not args.rejection_only:
            real_tables()
        real_rejection_table()
    if not args.rejection_only:
        speed()


if __name__ == "__main__":
    main()
