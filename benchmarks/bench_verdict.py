"""The verdict as a classifier: does it keep its promise (CONTRACTS.md 3; issue 18, item 4)?

    python benchmarks/bench_verdict.py [--quick] [--sims N] [--jobs N] [--verbose]

Recordings with a known truth (``benchmarks/_worlds.py``): random simulated recordings (6-60 s,
2-90 deg swing per axis, gyro bias 0-2 deg/s, soft iron 0-5 %, misalignment 0-3 deg, 50-200 Hz,
two noise levels) and every real calibration recording of the shared data with a known
distortion applied (as recorded and cut to 24 s), each calibrated by every method. The actual
error is the median direction error over the sphere against the truth (magcal.accuracy).

Prints the table verdict x actual error (<= 1, 1-3, > 3 deg) per method and in all, the good
recordings (>= 30 s, every axis swung >= 40 deg) refused by method 2 or refined, and the
share of refusals that were right. A refusal is the verdict ``fail`` (the command line refuses
to write it) or no calibration at all; it is right when the calibration was more than 3 deg
off or the recording was not a good one (a "not known" its motion earned), and strictly right
when the calibration was more than 3 deg off (where there is none to score: when the
recording was not a good one).

Real data: BROAD (Laidig et al. 2021, CC BY 4.0); Inria smartphone benchmark (Michel et al.
2017, CeCILL 2.1).
"""

from __future__ import annotations

import argparse
import time
from collections import Counter
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass

import _worlds
from _data import shared_data_dir

from magcal.calibration import calibrate
from magcal.calibration.methods import METHOD_TABLE
from magcal.errors import CalibrationRefused

METHODS = {m.label: m.id for m in METHOD_TABLE}
BANDS = ("<= 1", "1-3", "> 3")
ROWS = ("pass", "warn", "fail", "refused")


@dataclass(frozen=True)
class Outcome:
    world: str
    good: bool
    method: str
    verdict: str         # pass / warn / fail / refused
    error_deg: float | None
    why: str             # the worst check's message, or the refusal
    gyro: str = ""       # the gyro consistency's estimate, 1-sigma and misalignment

    @property
    def band(self) -> str | None:
        if self.error_deg is None:
            return None
        return BANDS[int(self.error_deg > 1.0) + int(self.error_deg > 3.0)]

    @property
    def refused(self) -> bool:
        return self.verdict in ("fail", "refused")

    @property
    def refusal_right(self) -> bool:
        """More than 3 deg off, or a recording that is not a good one ("not known")."""
        return self.strictly_right or not self.good

    @property
    def strictly_right(self) -> bool:
        """More than 3 deg off (no profile to score: a recording that is not a good one)."""
        return self.error_deg > 3.0 if self.error_deg is not None else not self.good

    @property
    def broken_promise(self) -> bool:
        limit = {"pass": 1.0, "warn": 3.0}.get(self.verdict)
        return limit is not None and self.error_deg > limit


def score(spec: tuple) -> list[Outcome]:
    """Every method on one world (``("sim", seed)`` or ``("real", path, seed, length)``)."""
    world = (_worlds.simulated_world(spec[1]) if spec[0] == "sim"
             else _worlds.distorted_real_world(*spec[1:]))
    out = []
    for label, method in METHODS.items():
        try:
            result = calibrate(world.recording, method)
        except CalibrationRefused as refused:
            out.append(Outcome(world.name, world.good, label, "refused", None, str(refused)))
            continue
        checks = result.quality["checks"]
        worst = max(checks, key=lambda c: ROWS.index(c["verdict"]))
        gyro = result.quality.get("gyro_consistency") or {}
        out.append(Outcome(world.name, world.good, label, result.quality["verdict"],
                           _worlds.median_error_deg(result, world.truth), worst["message"],
                           " ".join(f"{gyro.get(k, float('nan')):.2f}" for k in (
                               "error_deg", "error_sigma_deg", "misalignment_deg"))))
    return out


def specs(sims: int, quick: bool) -> list[tuple]:
    worlds = [("sim", seed) for seed in range(sims)]
    sources = _worlds.real_sources(shared_data_dir())
    if quick:
        sources = sources[:3]
    for index, path in enumerate(sources):
        worlds.append(("real", path, 100 * index, None))
        worlds.append(("real", path, 100 * index + 50, 24.0))
    return worlds


def table(outcomes: list[Outcome], title: str) -> None:
    counts = Counter((o.verdict, o.band) for o in outcomes)
    print(f"\n{title} ({len(outcomes)} calibrations): verdict x actual error (deg)")
    print(f"{'verdict':10}" + "".join(f"{b:>8}" for b in BANDS) + f"{'no profile':>12}")
    for row in ROWS:
        cells = "".join(f"{counts[row, b]:>8}" for b in BANDS)
        print(f"{row:10}{cells}{counts[row, None]:>12}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true",
                        help="16 simulated recordings, 3 real ones (and their cuts)")
    parser.add_argument("--sims", type=int, default=None, help="simulated recordings (64)")
    parser.add_argument("--jobs", type=int, default=2, help="worker processes (2)")
    parser.add_argument("--verbose", action="store_true", help="every calibration's line")
    args = parser.parse_args()
    started = time.perf_counter()
    todo = specs(args.sims or (16 if args.quick else 64), args.quick)
    with ProcessPoolExecutor(args.jobs) as pool:
        outcomes = [o for world in pool.map(score, todo) for o in world]
    if args.verbose:
        for o in outcomes:
            error = "-" if o.error_deg is None else f"{o.error_deg:.2f}"
            print(f"{o.world[:38]:38} {'good' if o.good else '    '} {o.method:10} "
                  f"{o.verdict:8}{error:>7} [{o.gyro}] {o.why[:70]}")
    for label in METHODS:
        table([o for o in outcomes if o.method == label], label)
    table(outcomes, "every method")
    sims = sum(1 for s in todo if s[0] == "sim")
    print(f"\n{sims} simulated and {len(todo) - sims} distorted real recordings x "
          f"{len(METHODS)} methods, {time.perf_counter() - started:.0f} s")
    broken = [o for o in outcomes if o.broken_promise]
    good_refused = [o for o in outcomes if o.good and o.refused
                    and o.method in ("method 2", "refined")]
    refusals = [o for o in outcomes if o.refused]
    right = sum(o.refusal_right for o in refusals)
    strictly = sum(o.strictly_right for o in refusals)
    print(f"pass more than 1 deg off: {sum(o.verdict == 'pass' for o in broken)} (goal 0)")
    print(f"warn more than 3 deg off: {sum(o.verdict == 'warn' for o in broken)} (goal 0)")
    print(f"good recordings ({len({o.world for o in outcomes if o.good})}) refused by method 2 "
          f"or refined: {len(good_refused)} (goal 0)")
    share = 100.0 * right / len(refusals) if refusals else 100.0
    print(f"refusals right (more than 3 deg off, or not a good recording): {right} of "
          f"{len(refusals)} ({share:.0f} %, goal >= 80 %)")
    print(f"refusals strictly right (more than 3 deg off): {strictly} of {len(refusals)} "
          f"({100.0 * strictly / max(len(refusals), 1):.0f} %)")
    for o in broken + good_refused + [o for o in refusals if not o.refusal_right]:
        error = "-" if o.error_deg is None else f"{o.error_deg:.2f} deg"
        print(f"  {o.world}: {o.method} {o.verdict}, {error}: {o.why[:110]}")


if __name__ == "__main__":
    main()
