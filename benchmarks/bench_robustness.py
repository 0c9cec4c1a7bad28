"""Refusals and errors of every method in "other worlds" (issue 11, item 1).

    python benchmarks/bench_robustness.py [--quick] [--seeds N]

1. Simulated recordings of both scenarios with settings other than the defaults, drawn per
   seed: motion amplitude 0.6-1.4x, magnetometer noise 0.3-1 % of the field, gyro noise
   0.002-0.01 rad/s, at 50, 100 and 200 Hz. Error: median direction error over 2000
   directions against the truth (magcal.accuracy); per condition the median over seeds and
   the worst seed.
2. The real calibration recordings in the shared data (the phone ones and BROAD's distorted
   trial) as they are and perturbed: cut to 24 s, decimated to ~50 Hz, 10 s still added
   before the motion, a magnet-like field (half the field's size) passing for 2 s. BROAD has
   a truth (its known distortion); the phones have none: their error column is the
   direction difference to the refined method on the same recording; the refined row itself
   shows its consistency: its difference to its own result on the unperturbed recording.

Real data: BROAD (Laidig et al. 2021, CC BY 4.0); Inria smartphone benchmark (Michel et al.
2017, CeCILL 2.1).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
from _data import shared_data_dir  # benchmarks/_data.py: the one data locator

from magcal.accuracy import direction_errors_deg
from magcal.calibration import calibrate
from magcal.calibration.model import Calibration
from magcal.calibration.refined import split_correction
from magcal.errors import CalibrationRefused
from magcal.recording import load_recording
from magcal.simulate import (
    SCENARIOS,
    add_disturbance,
    add_still,
    cut,
    decimate,
    simulate,
)

METHODS = {"method 1": "1", "method 2": "2", "ellipsoid": "ellipsoid", "refined": "refined"}
RATES = (50.0, 100.0, 200.0)
PERTURBATIONS = ("as recorded", "cut to 24 s", "decimated ~50 Hz", "10 s still added",
                 "2 s magnet")



class Tally:
    """Refusals and errors of one method in one condition."""

    def __init__(self):
        self.errors, self.refusals, self.n = [], [], 0

    def add(self, error: float | None, refusal: CalibrationRefused | None = None):
        self.n += 1
        if refusal is not None:
            self.refusals.append(refusal)
        elif error is not None:
            self.errors.append(error)

    def row(self) -> str:
        text = f"{len(self.refusals):>3}/{self.n:<3}"
        if self.errors:
            text += f"{np.median(self.errors):>9.3f}{max(self.errors):>9.3f}"
        return text


def run(recording, method: str):
    """The calibration, or the refusal."""
    try:
        return calibrate(recording, method), None
    except CalibrationRefused as refused:
        return None, refused


def median_error(estimate: Calibration, truth: Calibration) -> float:
    return float(np.median(direction_errors_deg(estimate, truth)))


def world(rng, scenario: str, rate: float, duration: float):
    """A simulated configuration off the defaults."""
    return replace(SCENARIOS[scenario], duration_s=duration, rate_hz=rate,
                   motion_amplitude_scale=rng.uniform(0.6, 1.4),
                   mag_noise_rel=rng.uniform(0.003, 0.01), gyro_noise=rng.uniform(0.002, 0.01))


def simulated(seeds: int, duration: float, refusals: list) -> None:
    rng = np.random.default_rng(2026)
    print(f"Simulated, {seeds} seeds per condition, {duration:.0f} s; error: median direction "
          "error (deg) vs truth, median over seeds and worst seed")
    header()
    goal = {"paper m2 max": 0.0, "ratio max": 0.0}
    for scenario in SCENARIOS:
        for rate in RATES:
            tallies = {name: Tally() for name in METHODS}
            for seed in range(seeds):
                recording, truth = simulate(world(rng, scenario, rate, duration), seed=seed)
                truth_cal = Calibration("truth", truth.offset, truth.soft_iron, truth.alignment)
                errors = {}
                for name, method in METHODS.items():
                    result, refused = run(recording, method)
                    errors[name] = None if result is None else median_error(result, truth_cal)
                    tallies[name].add(errors[name], refused)
                    if refused:
                        where = f"sim {scenario} {rate:.0f} Hz seed {seed}"
                        refusals.append((where, name, refused))
                if scenario == "paper" and errors["method 2"] is not None:
                    goal["paper m2 max"] = max(goal["paper m2 max"], errors["method 2"])
                    if errors["refined"]:
                        goal["ratio max"] = max(goal["ratio max"],
                                                errors["method 2"] / errors["refined"])
            for name, tally in tallies.items():
                print(f"{f'sim {scenario} {rate:.0f} Hz':37}{name:11}{tally.row()}")
    print(f"paper-like seeds: method 2 worst median error {goal['paper m2 max']:.3f} deg "
          f"(goal <= 0.12), worst method 2 / refined {goal['ratio max']:.2f}x (goal <= 2.5x)")


def header() -> None:
    print(f"{'condition':37}{'method':11}{'refused':>7}{'median':>10}{'worst':>9}")


def perturbed(recording):
    """The recording and its perturbations, by name."""
    start = max(0.0, (recording.duration - 24.0) / 2)
    factor = max(1, round(recording.rate_hz / 50.0))
    return {"as recorded": recording, "cut to 24 s": cut(recording, start, 24.0),
            "decimated ~50 Hz": decimate(recording, factor),
            "10 s still added": add_still(recording, 10.0),
            "2 s magnet": add_disturbance(recording, recording.duration / 2, 2.0, 0.5)}


def broad_truth(data: Path) -> Calibration:
    truth = json.loads((data / "broad_02_distorted.truth.json").read_text())
    field = np.median(np.linalg.norm(load_recording(
        data / "broad_02_slow_rotation_B.csv.gz").mag, axis=1))
    soft_iron, alignment = split_correction(field * np.array(truth["T"]))
    return Calibration("truth", truth["b"], soft_iron, alignment)


def real(data: Path, quick: bool, refusals: list) -> None:
    phones = sorted(data.glob("phone*calibration*.csv.gz")) + sorted(
        data.glob("phone_more/*calibration*.csv.gz"))
    if quick:
        phones = phones[:3]
    print(f"\nReal recordings, perturbed. Phones ({len(phones)} recordings, no truth): error = "
          "direction difference (deg) to the refined method on the same recording (refined: to "
          "itself on the unperturbed recording), median over recordings and worst; BROAD 02 "
          "distorted: vs its truth")
    header()
    tallies = {(p, name): Tally() for p in PERTURBATIONS for name in METHODS}
    for path in phones:
        variants = perturbed(load_recording(path))
        original, _ = run(variants["as recorded"], "refined")
        for p, recording in variants.items():
            results = {name: run(recording, method) for name, method in METHODS.items()}
            reference = results["refined"][0]
            for name, (result, refused) in results.items():
                against = original if name == "refined" else reference
                both = result is not None and against is not None
                tallies[p, name].add(median_error(result, against) if both else None, refused)
                if refused:
                    refusals.append((f"{path.name} {p}", name, refused))
    for (p, name), tally in tallies.items():
        print(f"{f'phones, {p}':37}{name:11}{tally.row()}")
    if quick:
        return
    truth = broad_truth(data)
    for p, recording in perturbed(load_recording(data / "broad_02_distorted.csv.gz")).items():
        for name, method in METHODS.items():
            tally = Tally()
            result, refused = run(recording, method)
            tally.add(None if result is None else median_error(result, truth), refused)
            if refused:
                refusals.append((f"BROAD {p}", name, refused))
            print(f"{f'BROAD 02 distorted, {p}':37}{name:11}{tally.row()}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true",
                        help="2 seeds of 30 s per condition, 3 phone recordings, no BROAD")
    parser.add_argument("--seeds", type=int, default=None)
    args = parser.parse_args()
    started = time.perf_counter()
    refusals: list = []
    simulated(args.seeds or (2 if args.quick else 8), 30.0 if args.quick else 60.0, refusals)
    data = shared_data_dir()
    if data.is_dir():
        real(data, args.quick, refusals)
    else:
        print(f"\nreal recordings not found at {data} (set MAGCAL_SHARED_DATA)", file=sys.stderr)
    print("\nRefusals:" if refusals else "\nNo refusals.")
    for where, name, refused in refusals:
        print(f"  {where}, {name}: [{refused.cause}] {refused}")
    print(f"\n(total {time.perf_counter() - started:.0f} s)")


if __name__ == "__main__":
    main()
