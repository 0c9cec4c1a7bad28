"""The paper's methods through a MEMS gyro bias (issue 18, items 2 and 5).

    python benchmarks/bench_gyro_bias.py [--quick] [--section N ...]

Tables:
1. simulated recordings, paper and hard scenarios, 0-2 deg/s of bias about a random axis, at
   50, 100 and 200 Hz, with the simulator's 3 s still start and without any still stretch:
   median direction error (deg) of methods 1 and 2 against the truth with the bias estimated
   and removed (as they run now) and without (the paper's model as printed), refusals, and the
   error of the estimated bias (deg/s, norm of estimated minus applied);
   1b. random simulated worlds (benchmarks/_worlds.py: 6-60 s, 2-90 deg swing per axis, bias
   0-2 deg/s per axis, soft iron 0-5 %, misalignment 0-3 deg, 50-200 Hz, two noise levels):
   methods 1 and 2 with the bias removed and as printed, against the refined method;
2. every real calibration recording in the shared data and its 20, 25 and 30 s cuts, with
   1.5 deg/s added to the gyro about x, y or z: refusals of methods 1 and 2, the direction
   difference to the same method on the recording without the added bias, and how well the
   added bias is found (the estimate's change against the 1.5 deg/s added);
3. distorted real copies (benchmarks/_worlds.py: a real recording calibrated by the refined
   method, then a known soft iron, offset and misalignment applied to its field in counts):
   method 2 against its model's floor (the best diagonal-gain, offset and rotation model of
   the true distortion, fitted over the sphere) and against the ellipsoid fit, whose exact fit
   is off by the misalignment it cannot see;
4. rest at the ends, with the bias removed: methods 1 and 2 on BROAD trial 02 distorted (vs its
   truth) as recorded, its first 90 s, and those with 10 s more rest, with the rest longer
   than 3 s at either end left out of their filters (as they run) and kept.
Real data: BROAD (Laidig et al. 2021, CC BY 4.0); Inria smartphone benchmark (Michel et al.
2017, CeCILL 2.1).
"""

from __future__ import annotations

import argparse
import sys
import time
from dataclasses import replace

import numpy as np
from _data import shared_data_dir  # benchmarks/_data.py: the one data locator
from _worlds import misalignment_deg, real_sources, real_worlds, simulated_world
from scipy.optimize import least_squares
from scipy.spatial.transform import Rotation

from magcal.accuracy import direction_errors_deg
from magcal.calibration import calibrate, prepare
from magcal.calibration.gyro_bias import GyroBias
from magcal.calibration.model import Calibration
from magcal.calibration.quality import motion_span
from magcal.errors import CalibrationRefused
from magcal.geometry import angle_between_deg, fibonacci_sphere
from magcal.recording import load_recording
from magcal.simulate import SCENARIOS, add_still, cut, simulate

BIASES_DEG_S = (0.0, 0.5, 1.0, 1.5, 2.0)
RATES = (50.0, 100.0, 200.0)
ADDED_DEG_S = 1.5
CUTS_S = (20.0, 25.0, 30.0)
PAPER = ("1", "2")


def run(recording, method, prepared=None):
    try:
        return calibrate(recording, method, prepared=prepared), None
    except CalibrationRefused as refused:
        return None, refused


def median_deg(estimate: Calibration, truth: Calibration) -> float:
    return float(np.median(direction_errors_deg(estimate, truth)))


def without_removal(prepared):
    """The preparation with a zero bias: the paper's methods as printed."""
    zero = GyroBias(np.zeros(3), np.zeros(3), "none")
    return replace(prepared, gyro_bias=zero)


def random_axis(rng) -> np.ndarray:
    axis = rng.normal(size=3)
    return axis / np.linalg.norm(axis)


def cell(errors: list, refused: int) -> str:
    shown = f"{np.median(errors):.3f} [{np.max(errors):.3f}]" if errors else "-"
    return f"{shown:>16}{refused:>4}"


def simulated(seeds: int, duration: float) -> None:
    print(f"1. Simulated, {seeds} seeds per row, {duration:.0f} s; direction error (deg) vs "
          "truth, median [worst] over seeds, refusals; bias error: |estimated - applied| "
          "(deg/s), median [worst]")
    print(f"{'scenario':9}{'still':>6}{'Hz':>5}{'bias':>6} {'method':8}"
          f"{'bias removed':>16}{'ref':>4}{'paper as printed':>18}{'ref':>4}"
          f"{'bias error':>16}")
    rng = np.random.default_rng(18)
    for scenario in SCENARIOS:
        for still_s in (3.0, 0.0):
            for rate in RATES:
                for bias in BIASES_DEG_S:
                    rows = {m: ([], 0, [], 0) for m in PAPER}
                    bias_errors = []
                    for seed in range(seeds):
                        applied = bias * random_axis(rng)
                        config = replace(SCENARIOS[scenario], duration_s=duration,
                                         rate_hz=rate, still_s=still_s,
                                         gyro_bias_deg_s=tuple(applied))
                        recording, truth = simulate(config, seed=seed)
                        true = Calibration("truth", truth.offset, truth.soft_iron,
                                           truth.alignment)
                        prepared = prepare(recording)
                        bias_errors.append(float(np.linalg.norm(
                            np.degrees(prepared.gyro_bias.rad_s) - applied)))
                        for m in PAPER:
                            now, now_ref, printed, printed_ref = rows[m]
                            result, _ = run(recording, m, prepared)
                            old, _ = run(recording, m, without_removal(prepared))
                            rows[m] = (now + ([median_deg(result, true)] if result else []),
                                       now_ref + (result is None),
                                       printed + ([median_deg(old, true)] if old else []),
                                       printed_ref + (old is None))
                    for m in PAPER:
                        now, now_ref, printed, printed_ref = rows[m]
                        errors = f"{np.median(bias_errors):.3f} [{np.max(bias_errors):.3f}]"
                        print(f"{scenario:9}{still_s:>5.0f}s{rate:>5.0f}{bias:>6.1f} "
                              f"method {m} {cell(now, now_ref)}  {cell(printed, printed_ref)}"
                              f"{errors:>16}", flush=True)


def random_worlds(count: int) -> None:
    print(f"\n1b. Random simulated worlds ({count}), median direction error (deg) vs truth: "
          "median and worst over the worlds a method calibrated, refusals")
    print(f"{'method':24}{'calibrated':>11}{'refused':>8}{'median':>8}{'worst':>8}")
    errors = {name: [] for name in ("method 1", "method 1 as printed", "method 2",
                                    "method 2 as printed", "refined")}
    refused = dict.fromkeys(errors, 0)
    motion_refused = 0
    for seed in range(count):
        world = simulated_world(seed)
        try:
            prepared = prepare(world.recording)
        except CalibrationRefused:
            motion_refused += 1
            continue
        for name in errors:
            method = name.split()[-1] if "printed" not in name else name.split()[1]
            variant = without_removal(prepared) if "printed" in name else prepared
            result, _ = run(world.recording, method, variant)
            if result is None:
                refused[name] += 1
            else:
                errors[name].append(median_deg(result, world.truth))
    for name, values in errors.items():
        print(f"{name:24}{len(values):>11}{refused[name]:>8}{np.median(values):>8.2f}"
              f"{np.max(values):>8.2f}")
    print(f"({motion_refused} worlds refused up front by the motion check)")


def with_added_bias(recording, axis: int):
    out = recording.slice(0)
    out.gyr = recording.gyr + np.radians(ADDED_DEG_S) * np.eye(3)[axis]
    return out


def cuts(recording, starts: int):
    """20-30 s cuts at ``starts`` evenly spread starts within the motion (BROAD's 30-40 s of
    rest at either end are no calibration recording; the motion check refuses them)."""
    first, stop = motion_span(recording)
    begin, end = (recording.time[[first, stop - 1]] - recording.time[0])
    out = {}
    for length in CUTS_S:
        if length >= end - begin:
            continue
        for start in np.linspace(begin, end - length, starts):
            out[f"{length:.0f} s from {start:.0f} s"] = cut(recording, float(start), length)
    return out


def real(starts: int, quick: bool) -> None:
    sources = real_sources()
    if quick:
        sources = sources[:2]
    print(f"\n2. Real calibration recordings ({len(sources)}) and their cuts "
          f"({', '.join(f'{c:.0f}' for c in CUTS_S)} s at {starts} starts within the motion), "
          f"{ADDED_DEG_S} deg/s added about x, y or z (in turn): refusals and median direction "
          "difference (deg) to the same method without the added bias, median [worst]; "
          "bias removed (as they run) and as printed")
    print(f"{'recording':36}{'cases':>6} {'method':9}{'refused':>8}{'difference':>17}"
          f"{'printed: refused':>17}{'difference':>17}{'added bias found':>18}")
    totals = {(m, printed): 0 for m in PAPER for printed in (False, True)}
    cases = 0
    for path in sources:
        recording = load_recording(path)
        variants = {"as recorded": recording, **cuts(recording, starts)}
        cases += len(variants)
        outcome = {key: ([], 0) for key in totals}
        found = []
        for index, variant in enumerate(variants.values()):
            axis = index % 3
            base_prep, biased = prepare(variant), with_added_bias(variant, axis)
            prepared = prepare(biased)
            found.append(np.degrees(prepared.gyro_bias.rad_s - base_prep.gyro_bias.rad_s)[axis])
            for (m, printed), (diffs, refused) in outcome.items():
                before, after = ((without_removal(base_prep), without_removal(prepared))
                                 if printed else (base_prep, prepared))
                base, _ = run(variant, m, before)
                result, _ = run(biased, m, after)
                if result and base:
                    diffs.append(float(np.median(angle_between_deg(
                        result.apply(variant.mag), base.apply(variant.mag)))))
                outcome[m, printed] = (diffs, refused + (result is None))
        for m in PAPER:
            cells = []
            for printed in (False, True):
                diffs, refused = outcome[m, printed]
                totals[m, printed] += refused
                shown = f"{np.median(diffs):.3f} [{np.max(diffs):.3f}]" if diffs else "-"
                cells.append(f"{refused:>8}{shown:>17}" if not printed else
                             f"{refused:>17}{shown:>17}")
            print(f"{path.name.removesuffix('.csv.gz'):36}{len(variants):>6} method {m} "
                  f"{cells[0]}{cells[1]}{np.min(found):>11.3f} - {np.max(found):.3f}", flush=True)
    for m in PAPER:
        print(f"method {m}: {totals[m, False]} refusals in {cases} real recordings and cuts with "
              f"{ADDED_DEG_S} deg/s added (as printed: {totals[m, True]})")


def model_floor_deg(truth: Calibration) -> float:
    """Median direction error of the best calibration method 2's model can express for this
    truth (diagonal gains, offset, rotation), fitted over the sphere."""
    field = fibonacci_sphere(500)
    raw = truth.raw_from_body(field) - truth.offset

    def residual(x):
        mapped = raw @ (Rotation.from_rotvec(x[3:]).as_matrix() @ np.diag(np.exp(-x[:3]))).T
        mapped /= np.linalg.norm(mapped, axis=1, keepdims=True)
        return (mapped - field).ravel()

    start = np.concatenate([np.log(np.abs(np.diag(truth.soft_iron))), np.zeros(3)])
    x = least_squares(residual, start).x
    model = Calibration("floor", truth.offset, np.diag(np.exp(x[:3])),
                        Rotation.from_rotvec(x[3:]).as_matrix())
    return median_deg(model, truth)


def distorted(copies: int, quick: bool) -> None:
    worlds = real_worlds(copies=copies, cut_s=24.0)
    if quick:
        worlds = worlds[:6]
    print(f"\n3. Distorted real copies ({len(worlds)}: {copies} of each real recording and of a "
          "24 s cut), median direction error (deg) vs the applied truth")
    print(f"{'world':46}{'floor':>7}{'method 2':>10}{'- floor':>9}{'ellipsoid':>11}"
          f"{'exact fit':>11}{'m2 +1.5 deg/s':>15}{'m2 as printed':>15}")
    rows = []  # (method 2 - its floor, method 2 - ellipsoid, exact ellipsoid - m2 floor)
    for world in worlds:
        floor, ellipsoid_floor = model_floor_deg(world.truth), misalignment_deg(world.truth)
        method2, _ = run(world.recording, "2")
        ellipsoid, _ = run(world.recording, "ellipsoid")
        biased, _ = run(with_added_bias(world.recording, 2), "2")
        printed, _ = run(world.recording, "2", without_removal(prepare(world.recording)))
        ep = median_deg(printed, world.truth) if printed else np.nan
        e2 = median_deg(method2, world.truth) if method2 else np.nan
        ee = median_deg(ellipsoid, world.truth) if ellipsoid else np.nan
        eb = median_deg(biased, world.truth) if biased else np.nan
        rows.append((e2 - floor, e2 - ee, ellipsoid_floor - floor, ep - floor))
        print(f"{world.name:46}{floor:>7.2f}{e2:>10.2f}{e2 - floor:>9.2f}{ee:>11.2f}"
              f"{ellipsoid_floor:>11.2f}{eb:>15.2f}{ep:>15.2f}", flush=True)
    excess, versus, floors, printed_excess = np.array(rows).T
    worse = versus > 0
    print(f"method 2 - floor: median {np.nanmedian(excess):.2f}, worst {np.nanmax(excess):.2f} "
          f"deg; within 0.3 deg in {np.sum(excess <= 0.3)} of {len(excess)}; worse than the "
          f"ellipsoid in {np.sum(worse)} (worst by {np.nanmax(versus):.2f} deg), "
          f"{np.sum(worse & (floors < 0))} of them where the ellipsoid's exact fit is better than "
          f"method 2's floor; refused {np.sum(np.isnan(excess))}. As printed: - floor median "
          f"{np.nanmedian(printed_excess):.2f}, worst {np.nanmax(printed_excess):.2f}, within 0.3 "
          f"deg in {np.sum(printed_excess <= 0.3)}, refused {np.sum(np.isnan(printed_excess))}")


def broad_truth() -> Calibration:
    from bench_robustness import broad_truth as truth_of

    return truth_of(shared_data_dir())


def rest_at_the_ends() -> None:
    broad = load_recording(shared_data_dir() / "broad_02_distorted.csv.gz")
    truth = broad_truth()
    first = cut(broad, 0.0, 90.0)
    cases = {"as recorded (40 s rest before, 35 after)": broad, "first 90 s": first,
             "first 90 s, 10 s more rest before": add_still(first, 10.0)}
    print("\n4. Rest at the ends (bias removed): BROAD 02 distorted, direction error median / "
          "max (deg) vs truth")
    print(f"{'recording':44}{'method':10}{'rest left out':>26}{'rest kept':>26}")
    for name, recording in cases.items():
        prepared = prepare(recording)
        kept = replace(prepared, span=(0, len(recording)))
        for m in PAPER:
            cells = []
            for variant in (prepared, kept):
                result, refused = run(recording, m, variant)
                if result is None:
                    cells.append(f"refused ({refused.cause})")
                    continue
                errors = direction_errors_deg(result, truth)
                cells.append(f"{np.median(errors):.2f} / {np.max(errors):.2f}")
            print(f"{name:44}method {m}  {cells[0]:>26}{cells[1]:>26}", flush=True)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true",
                        help="1 seed of 20 s, 2 real recordings, 6 distorted copies")
    parser.add_argument("--section", nargs="*", choices=("1", "1b", "2", "3", "4"),
                        help="run only these tables")
    args = parser.parse_args()
    wanted = set(args.section or ("1", "1b", "2", "3", "4"))
    started = time.perf_counter()
    if "1" in wanted:
        simulated(1 if args.quick else 3, 20.0 if args.quick else 40.0)
    if "1b" in wanted:
        random_worlds(8 if args.quick else 40)
    if shared_data_dir().is_dir():
        if "2" in wanted:
            real(1 if args.quick else 2, args.quick)
        if "3" in wanted:
            distorted(1 if args.quick else 2, args.quick)
        if "4" in wanted:
            rest_at_the_ends()
    else:
        print(f"\nreal recordings not found at {shared_data_dir()} (set MAGCAL_SHARED_DATA)",
              file=sys.stderr)
    print(f"\n({time.perf_counter() - started:.0f} s)")


if __name__ == "__main__":
    main()
