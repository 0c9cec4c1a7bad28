"""``magcal simulate | calibrate | apply | demo``."""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

from ..calibration import METHODS, calibrate
from ..calibration.model import Calibration
from ..errors import InputError
from ..profile import build_profile, load_calibration, write_profile
from ..recording import TIME, load_recording, write_atomic
from ..sensors import load_sensor
from ..simulate import MOTIONS, SCENARIOS, Simulator
from ..validation import print_table2_demo


def register(commands) -> None:
    p = commands.add_parser("simulate", help="simulated calibration motion with known truth")
    p.add_argument("out", type=Path, metavar="OUT.csv")
    p.add_argument("--truth", type=Path, metavar="TRUTH.json")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--duration", type=float, metavar="S")
    p.add_argument("--rate", type=float, metavar="HZ")
    p.add_argument("--scenario", choices=sorted(SCENARIOS), default="paper")
    p.add_argument("--motion", choices=sorted(MOTIONS))
    p.set_defaults(run=run_simulate)

    p = commands.add_parser("calibrate", help="estimate a calibration profile")
    p.add_argument("recording", type=Path, metavar="REC.csv")
    p.add_argument("--method", required=True, choices=METHODS)
    p.add_argument("--init", choices=("auto", "nominal"), default="auto")
    p.add_argument("--sensor", metavar="DESC", help="sensor description id or JSON path "
                   "(default: the paper's unit, kondo-paper)")
    p.add_argument("-o", "--output", type=Path, required=True, metavar="PROFILE.json")
    p.add_argument("--unit-id")
    p.add_argument("--athlete-id")
    p.add_argument("--segment")
    p.set_defaults(run=run_calibrate)

    p = commands.add_parser("apply", help="apply a profile: calibrated body-frame field")
    p.add_argument("profile", type=Path, metavar="PROFILE.json")
    p.add_argument("recording", type=Path, metavar="REC.csv")
    p.add_argument("-o", "--output", type=Path, required=True, metavar="OUT.csv")
    p.set_defaults(run=run_apply)

    p = commands.add_parser("demo", help="the whole pipeline on simulated data (paper's Tables)")
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--scenario", choices=sorted(SCENARIOS), default="paper")
    p.set_defaults(run=run_demo)


def run_simulate(args) -> int:
    config = SCENARIOS[args.scenario].with_overrides(
        duration_s=args.duration, rate_hz=args.rate, motion=args.motion)
    if config.duration_s <= 0 or config.rate_hz <= 0:
        raise InputError("--duration and --rate must be positive")
    sim = Simulator(config, args.seed)
    recording = sim.recording()
    recording.save(args.out)
    if args.truth:
        sim.truth.save(args.truth)
    print(f"wrote {args.out}: {len(recording)} samples, {config.duration_s:g} s at "
          f"{config.rate_hz:g} Hz (scenario {args.scenario}, motion {config.motion}, "
          f"seed {args.seed})" + (f"; truth in {args.truth}" if args.truth else ""))
    return 0


def run_calibrate(args) -> int:
    recording = load_recording(args.recording)
    sensor = load_sensor(args.sensor)
    started = time.perf_counter()
    result = calibrate(recording, args.method, init=args.init, sensor=sensor)
    elapsed = time.perf_counter() - started
    unit_id = args.unit_id or recording.meta.get("unit_id", "")
    doc = build_profile(
        result, recording_path=args.recording,
        sensor={"unit_id": unit_id, "model": sensor.model,
                "mag_unit": recording.meta.get("mag_unit", sensor.mag_unit)},
        subject={"athlete_id": args.athlete_id, "segment": args.segment})
    write_profile(doc, args.output)
    print(describe(result))
    print(f"{result.method}: {len(recording)} samples in {elapsed:.2f} s; wrote {args.output}")
    return 0


def run_apply(args) -> int:
    calibration = load_calibration(args.profile)
    recording = load_recording(args.recording, check_sampling=False)
    field = calibration.apply(recording.mag)
    header = ",".join([TIME, "mag_body_x", "mag_body_y", "mag_body_z"])
    rows = np.column_stack([recording.time, field])
    lines = "\n".join(",".join(f"{v:.9g}" for v in row) for row in rows)
    write_atomic(args.output, f"{header}\n{lines}\n")
    print(f"wrote {args.output}: {len(rows)} calibrated samples")
    return 0


def describe(cal: Calibration) -> str:
    """Parameters with 1-sigma and the quality numbers, as a short text block."""
    sigma = cal.uncertainty
    lines = [f"method {cal.method}"]
    for name, values in (("sensitivity", cal.sensitivity), ("offset", cal.offset)):
        lines.append(f"  {name:<12}" + "".join(_pm(v, sigma.get(name), i)
                                              for i, v in enumerate(values)))
    if cal.estimates_alignment:
        lines.append("  zyz (deg)   " + "".join(_pm(v, sigma.get("alignment_zyz_deg"), i)
                                             for i, v in enumerate(cal.alignment_zyz_deg)))
    q = cal.quality
    if q:
        lines.append(f"  quality     residual {100 * q['residual_rms']:.2f} % of field, "
                     f"norm spread {100 * q['field_norm_spread']:.2f} %, "
                     f"gaps {q['gaps_percent']:.0f} %, rotation x/y/z "
                     + "/".join(f"{r:.0f}" for r in q["rotation_deg"]) + " deg")
    return "\n".join(lines)


def _pm(value, sigmas, i) -> str:
    return f"{value:>10.3f}" + (f" +-{sigmas[i]:<8.3f}" if sigmas else " " * 11)


# --- demo ------------------------------------------------------------------------------

PAPER_ROWS = [("Gx", "sensitivity", 0), ("Gy", "sensitivity", 1), ("Gz", "sensitivity", 2),
              ("Bx", "offset", 0), ("By", "offset", 1), ("Bz", "offset", 2),
              ("phi", "alignment_zyz_deg", 2), ("theta", "alignment_zyz_deg", 1),
              ("psi", "alignment_zyz_deg", 0)]


def table1(columns: dict[str, Calibration]) -> str:
    """The paper's Table 1 analogue: one row per parameter, one column per calibration."""
    width = 22
    out = ["parameter".ljust(10) + "".join(name.rjust(width) for name in columns)]
    for label, key, i in PAPER_ROWS:
        cells = []
        for cal in columns.values():
            value = getattr(cal, key)[i]
            sigma = cal.uncertainty.get(key)
            if key == "alignment_zyz_deg" and not cal.estimates_alignment:
                cells.append("-".rjust(width))
                continue
            text = f"{value:.3f}" + (f" +-{sigma[i]:.3f}" if sigma else "")
            cells.append(text.rjust(width))
        out.append(label.ljust(10) + "".join(cells))
    return "\n".join(out)


def run_demo(args) -> int:
    from ..accuracy import direction_error_summary

    sensor = load_sensor()
    sim = Simulator(SCENARIOS[args.scenario], args.seed)
    recording = sim.recording()
    truth = Calibration.from_dict(sim.truth.calibration_dict(), method="truth")
    nominal = Calibration("nominal", sensor.nominal_offset, np.diag(sensor.nominal_sensitivity))
    print(f"magcal demo: simulated calibration motion, {recording.duration:.0f} s at "
          f"{recording.rate_hz:.0f} Hz (scenario {args.scenario}, seed {args.seed})\n")
    results = {}
    for method in METHODS:
        started = time.perf_counter()
        results[method] = calibrate(recording, method, init="auto", sensor=sensor)
        results[method].diagnostics["elapsed_s"] = time.perf_counter() - started
    print("Table 1 analogue: estimated magnetometer parameters (+- 1 sigma); Z-Y-Z angles in "
          "degrees.\nNear theta = 0 only psi + phi is determined, hence their large sigmas.")
    print(table1({"without compensation": nominal, "method 1": results["1"],
                  "method 2": results["2"], "ellipsoid": results["ellipsoid"],
                  "truth": truth}))
    print("\nDirection error of the calibrated field over 2000 directions (deg):")
    for method, cal in results.items():
        err = direction_error_summary(cal, truth)
        print(f"  {cal.method:<10} median {err['median_deg']:6.3f}   max {err['max_deg']:6.3f}"
              f"   ({cal.diagnostics['elapsed_s']:.2f} s)")
    _demo_table2(sim, results, args.seed)
    return 0


def _demo_table2(sim: Simulator, results: dict[str, Calibration], seed: int) -> None:
    """Table 2 analogue on a second, different motion of the same simulated unit."""
    print()
    print_table2_demo({f"method {m}": results[m] for m in ("1", "2")}, sim.config,
                      seed=seed + 100)
    sys.stdout.flush()
