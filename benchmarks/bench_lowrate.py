"""Lower-rate magnetometers (issue 17): the same motion with a slower field than the gyro.

    python benchmarks/bench_lowrate.py [--quick] [--seeds N]

Tables:
1. simulation, per scenario, rate pair (inertial / field) and method: median direction error
   (magcal.accuracy, 2000 directions) with every sensor at the field's rate ("F/F") and with
   the inertial sensors at their own rate and the field every k-th row ("I/F"), median over
   seeds, and the paired difference (I/F - F/F, median over seeds [largest]). Both come from
   one simulated recording at the inertial rate: F/F keeps every k-th row
   (``simulate.decimate``), I/F every row and every k-th field sample
   (``simulate.decimate_field``), so the field samples are the same ones and only the
   inertial rate differs. The issue's requirement: at 400/100 Hz every method within
   0.05 deg of 100/100 Hz (the difference of the medians);
2. real data: BROAD trial 02 with its known distortion (285.7 Hz), its field decimated
   (every 4th field sample kept, 71.4 Hz) against the whole recording at 71.4 Hz, and the
   original; and the heading RMSE of VQF with one refined profile on each; the iPhone 4S
   calibration motion and walking trial with the field every row or every 4th (heading RMSE
   against the motion capture);
3. posture: heading RMSE of VQF with the true calibration on the simulated validation motion
   at 400 Hz, the field at 400, 100 and 20 Hz: magcal's hold (the last field sample turned by
   the gyro, :func:`magcal.posture.hold_field`) against feeding VQF zeros where there is no
   field (what its real-time filter skips).
Real data: BROAD (Laidig et al. 2021, CC BY 4.0).
"""

from __future__ import annotations

import argparse
import json
from dataclasses import replace

import numpy as np
import vqf
from _data import shared_data_dir  # benchmarks/_data.py: the one data locator

from magcal.accuracy import direction_error_summary
from magcal.calibration import calibrate
from magcal.calibration.model import Calibration
from magcal.calibration.refined import split_correction
from magcal.errors import CalibrationRefused
from magcal.geometry import rotation_from_wxyz, wxyz
from magcal.posture import PostureEstimate, fuse_vqf, reference_quaternions
from magcal.recording import load_recording
from magcal.simulate import SCENARIOS, decimate, decimate_field, simulate
from magcal.validation import moving_mask, score, validation_table

DATA = shared_data_dir()
METHODS = {"ellipsoid": "ellipsoid", "method 1": "1", "method 2": "2", "refined": "refined"}
#: (inertial rate, field rate) in Hz; the field rate divides the inertial rate.
PAIRS = ((400.0, 100.0), (200.0, 50.0), (204.8, 102.4), (100.0, 20.0))
REQUIREMENT = ((400.0, 100.0), 0.05)  # the issue's pair and its limit (deg)


def median_error(recording, method: str, truth: Calibration) -> float:
    try:
        return direction_error_summary(calibrate(recording, method), truth)["median_deg"]
    except CalibrationRefused:
        return float("nan")


def truth_calibration(truth) -> Calibration:
    return Calibration("truth", truth.offset, truth.soft_iron, truth.alignment)


def simulation_table(seeds: int, duration: float, pairs) -> bool:
    print(f"Direction error (deg, median over 2000 directions), {seeds} seeds of {duration:.0f} "
          "s: median over seeds; difference I/F - F/F paired by seed: median [largest]")
    print(f"{'scenario':9}{'I/F Hz':>13}  {'method':11}{'F/F':>8}{'I/F':>8}"
          f"{'difference':>22}")
    met = True
    for scenario, config in SCENARIOS.items():
        for rate, mag_rate in pairs:
            factor = int(round(rate / mag_rate))
            errors = {name: [] for name in METHODS}  # per seed: (F/F, I/F)
            for seed in range(seeds):
                recording, truth = simulate(replace(config, duration_s=duration, rate_hz=rate),
                                            seed)
                both = (decimate(recording, factor), decimate_field(recording, factor))
                for name, method in METHODS.items():
                    errors[name].append([median_error(r, method, truth_calibration(truth))
                                         for r in both])
            for name, pairs_of_seeds in errors.items():
                e = np.array(pairs_of_seeds)
                diff = e[:, 1] - e[:, 0]
                gap = np.median(e[:, 1]) - np.median(e[:, 0])
                flag = ""
                if (rate, mag_rate) == REQUIREMENT[0]:
                    ok = abs(gap) <= REQUIREMENT[1]
                    met &= bool(ok)
                    flag = f"  {'within' if ok else 'NOT within'} {REQUIREMENT[1]} deg"
                print(f"{scenario:9}{f'{rate:g}/{mag_rate:g}':>13}  {name:11}"
                      f"{np.median(e[:, 0]):>8.3f}{np.median(e[:, 1]):>8.3f}"
                      f"{np.median(diff):>+12.3f} [{diff[np.argmax(np.abs(diff))]:+.3f}]{flag}")
    return met


def broad_table() -> None:
    recording = load_recording(DATA / "broad_02_distorted.csv.gz")
    truth = json.loads((DATA / "broad_02_distorted.truth.json").read_text())
    field = np.median(np.linalg.norm(load_recording(
        DATA / "broad_02_slow_rotation_B.csv.gz").mag, axis=1))
    soft_iron, alignment = split_correction(field * np.array(truth["T"]))
    truth_cal = Calibration("truth", truth["b"], soft_iron, alignment)
    rate = recording.rate_hz
    variants = {f"all at {rate:.1f} Hz": recording,
                f"all at {rate / 4:.1f} Hz": decimate(recording, 4),
                f"{rate:.1f} Hz, field {rate / 4:.1f} Hz": decimate_field(recording, 4)}
    print(f"\nBROAD trial 02, distorted ({recording.duration:.0f} s): direction error (deg, "
          "median) against the known distortion")
    print(f"{'recording':28}" + "".join(f"{name:>11}" for name in METHODS)
          + f"{'heading RMSE':>14}")
    profile = calibrate(recording, "refined")  # one profile: the posture rows differ by input
    for label, variant in variants.items():
        heading = validation_table(variant, {"refined": profile}).row("fusion + refined")
        print(f"{label:28}" + "".join(f"{median_error(variant, m, truth_cal):>11.3f}"
                                      for m in METHODS.values())
              + f"{heading.heading_rmse_deg:>10.2f} deg")
    print("heading RMSE: VQF offline with the refined profile of the whole recording against "
          "the motion capture (rejection off)")


def phone_table() -> None:
    calibration_motion = load_recording(DATA / "phone_iPhone4S_calibration_d2.csv.gz")
    trial = load_recording(DATA / "phone_iPhone4S_trial_phoning.csv.gz")
    print("\niPhone 4S (real, 100 Hz): heading RMSE (deg) of VQF on the walking trial against "
          "the motion capture, field every row or every 4th (25 Hz) in the calibration motion "
          "and in the trial")
    print(f"{'calibration / trial field':28}" + "".join(f"{name:>11}" for name in METHODS))
    for cal_factor in (1, 4):
        motion = decimate_field(calibration_motion, cal_factor)
        profiles = {name: calibrate(motion, m) for name, m in METHODS.items()}
        for trial_factor in (1, 4):
            report = validation_table(decimate_field(trial, trial_factor), profiles)
            label = f"{100 / cal_factor:.0f} Hz / {100 / trial_factor:.0f} Hz"
            print(f"{label:28}" + "".join(
                f"{report.row(f'fusion + {name}').heading_rmse_deg:>11.2f}" for name in METHODS))


def zeros_for_missing(recording, calibration, variant: str) -> PostureEstimate:
    """VQF fed zeros on the rows without a field (the convention its real-time filter skips)."""
    mag = np.where(recording.has_field[:, None], calibration.apply(recording.mag), 0.0)
    gyr, acc, mag = (np.ascontiguousarray(a, dtype=float) for a in (recording.gyr,
                                                                     recording.acc, mag))
    params = {"magDistRejectionEnabled": False}
    out = (vqf.offlineVQF(gyr, acc, mag, recording.sample_period, params) if variant == "offline"
           else vqf.VQF(recording.sample_period, **params).updateBatch(gyr, acc, mag))
    return PostureEstimate(recording.time, wxyz(rotation_from_wxyz(out["quat9D"])), {})


def posture_table(seeds: int) -> None:
    print("\nPosture: heading RMSE (deg, median over seeds) of VQF with the true calibration, "
          "simulated validation motion at 400 Hz, rejection off")
    print(f"{'field':>9}{'VQF':>11}{'hold (magcal)':>16}{'zeros fed':>12}")
    for mag_rate in (400.0, 100.0, 20.0):
        rows = {"offline": [], "real-time": []}
        for seed in range(seeds):
            full, truth = simulate(replace(SCENARIOS["paper"], motion="validation",
                                           rate_hz=400.0), 100 + seed)
            recording = decimate_field(full, int(round(400.0 / mag_rate)))
            cal = truth_calibration(truth)
            q_ref, scored = reference_quaternions(recording), moving_mask(recording)
            for variant, values in rows.items():
                held = fuse_vqf(recording, cal, mag_rejection=False, variant=variant)
                zeros = zeros_for_missing(recording, cal, variant)
                values.append([score("", est, q_ref, scored).heading_rmse_deg
                               for est in (held, zeros)])
        for variant, values in rows.items():
            held, zeros = np.median(np.array(values), axis=0)
            print(f"{mag_rate:>6.0f} Hz{variant:>11}{held:>16.3f}{zeros:>12.3f}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true",
                        help="2 seeds of 30 s, the 400/100 pair only, no real data")
    parser.add_argument("--seeds", type=int, default=None)
    args = parser.parse_args()
    seeds = args.seeds or (2 if args.quick else 5)
    met = simulation_table(seeds, 30.0 if args.quick else 60.0,
                           PAIRS[:1] if args.quick else PAIRS)
    print(f"requirement (400 Hz inertial, 100 Hz field within {REQUIREMENT[1]} deg of 100 Hz, "
          f"every method and scenario): {'met' if met else 'NOT met'}")
    if not args.quick:
        broad_table()
        phone_table()
    posture_table(seeds)


if __name__ == "__main__":
    main()
