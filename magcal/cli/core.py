"""``magcal simulate | calibrate | apply | demo``: thin views over :mod:`magcal.session`.

Heavy modules are imported inside the commands, so that ``magcal --help`` starts fast.
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

from ..calibration.methods import METHOD_IDS, METHOD_TABLE, method_info
from ..errors import InputError

SCENARIO_NAMES = ("hard", "paper")
MOTION_NAMES = ("calibration", "single-plane", "static", "validation", "yaw-only")
#: ``--method`` values for people: each id with its profile name ("2 (kondo-2)").
METHOD_NAMES = ", ".join(m.id if m.id == m.name else f"{m.id} ({m.name})" for m in METHOD_TABLE)


def register(commands) -> None:
    p = commands.add_parser("simulate", help="simulated calibration motion with known truth")
    p.add_argument("out", type=Path, metavar="OUT.csv")
    p.add_argument("--truth", type=Path, metavar="TRUTH.json")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--duration", type=float, metavar="S")
    p.add_argument("--rate", type=float, metavar="HZ")
    p.add_argument("--mag-rate", type=float, metavar="HZ",
                   help="a lower-rate magnetometer: rows without a field sample left empty")
    p.add_argument("--scenario", choices=SCENARIO_NAMES, default="paper")
    p.add_argument("--motion", choices=MOTION_NAMES)
    p.set_defaults(run=run_simulate)

    p = commands.add_parser(
        "calibrate", help="estimate a calibration profile (one recording, or a set)",
        description="One recording: -o PROFILE.json. Several (one per unit): -o DIR gets "
                    "<recording stem>.json per unit and set.json. A calibration whose quality "
                    "verdict is 'fail' is refused (exit 3) unless --accept-poor.")
    p.add_argument("recordings", type=Path, nargs="+", metavar="REC.csv")
    p.add_argument("--method", required=True, type=method_id, metavar="M",
                   help=f"the method: {METHOD_NAMES}")
    p.add_argument("--init", choices=("auto", "nominal"), default="auto")
    p.add_argument("--sensor", metavar="DESC", help="sensor description id or JSON path: the "
                   "nominal start for --init nominal (default kondo-paper), and the profile's "
                   "sensor model and unit (default: the recording's metadata lines)")
    p.add_argument("-o", "--output", type=Path, required=True, metavar="PROFILE.json|DIR")
    p.add_argument("--accept-poor", action="store_true",
                   help="write a calibration whose quality verdict is 'fail' (verdict included)")
    p.add_argument("--jobs", type=int, default=os.cpu_count() or 1, metavar="N",
                   help="recordings calibrated in parallel (default: all cores)")
    p.add_argument("--unit-id", help="overrides the recording's unit_id")
    p.add_argument("--athlete-id", help="overrides the recording's athlete_id")
    p.add_argument("--segment", help="overrides the recording's segment")
    p.set_defaults(run=run_calibrate)

    p = commands.add_parser("apply", help="apply a profile: calibrated body-frame field")
    p.add_argument("profile", type=Path, metavar="PROFILE.json")
    p.add_argument("recording", type=Path, metavar="REC.csv")
    p.add_argument("-o", "--output", type=Path, required=True, metavar="OUT.csv")
    p.set_defaults(run=run_apply)

    p = commands.add_parser("demo", help="the whole pipeline on simulated data (paper's Tables)")
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--scenario", choices=SCENARIO_NAMES, default="paper")
    p.set_defaults(run=run_demo)


def method_id(text: str) -> str:
    """``--method``: a method's id, profile name or label (``2``, ``kondo-2``, ``method 2``)."""
    try:
        return method_info(text).id
    except InputError:
        raise argparse.ArgumentTypeError(f"unknown method '{text}': use one of {METHOD_NAMES}"
                                         ) from None


# -- simulate ---------------------------------------------------------------------------------

def run_simulate(args) -> int:
    from ..outputs import check_writable, write_together
    from ..simulate import SCENARIOS, Simulator

    outputs = [check_writable(args.out, "recording")]
    if args.truth:
        outputs.append(check_writable(args.truth, "truth file"))
    config = SCENARIOS[args.scenario].with_overrides(
        duration_s=args.duration, rate_hz=args.rate, motion=args.motion,
        mag_rate_hz=args.mag_rate)
    if config.duration_s <= 0 or config.rate_hz <= 0:
        raise InputError("--duration and --rate must be positive")
    if args.mag_rate is not None and not 0 < args.mag_rate <= config.rate_hz:
        raise InputError(f"--mag-rate must be positive and at most the inertial rate "
                         f"({config.rate_hz:g} Hz)")
    sim = Simulator(config, args.seed)
    recording = sim.recording()
    files = {args.out: recording.to_csv_text()}
    if args.truth:
        files[args.truth] = sim.truth.to_json()
    write_together(files)  # both files or neither
    print(f"wrote {args.out}: {len(recording)} samples, {config.duration_s:g} s at "
          f"{config.rate_hz:g} Hz" + (f", field at {args.mag_rate:g} Hz" if args.mag_rate else "")
          + f" (scenario {args.scenario}, motion {config.motion}, "
          f"seed {args.seed})" + (f"; truth in {args.truth}" if args.truth else ""))
    return 0


# -- calibrate --------------------------------------------------------------------------------

def _overrides(args) -> dict:
    """What the command line says about the unit and subject (wins over the metadata)."""
    given = {"unit_id": args.unit_id, "athlete_id": args.athlete_id, "segment": args.segment}
    if args.sensor:
        from ..sensors import load_sensor

        sensor = load_sensor(args.sensor)
        given.update(model=sensor.model, mag_unit=sensor.mag_unit)
    return {k: v for k, v in given.items() if v}


def run_calibrate(args) -> int:
    if len(args.recordings) > 1 or args.output.is_dir():
        return _calibrate_set(args)
    from ..outputs import check_writable
    from ..profile import write_profile
    from ..session import Session, refusal_of

    check_writable(args.output, "profile")
    overrides = _overrides(args)
    session = Session.open(args.recordings[0], overrides)
    result = session.run([args.method], init=args.init, sensor=args.sensor).results[args.method]
    if result.calibration is not None:
        print(describe(session))
    refusal = refusal_of(result, args.accept_poor)
    if refusal:
        from ..errors import CalibrationRefused

        raise CalibrationRefused(f"{result.info.label} refused: {refusal}",
                                 cause=result.cause or "quality-fail")
    write_profile(session.profile(args.method), args.output)
    print(f"{result.info.label}: {len(session.recording)} samples in {result.elapsed_s:.2f} s; "
          f"verdict {result.verdict}; wrote {args.output}")
    return 0


def _calibrate_set(args) -> int:
    from ..errors import CalibrationRefused
    from ..outputs import check_writable
    from ..recording import recording_stem
    from ..session import UnitJob, calibrate_set

    if args.jobs < 1:
        raise InputError("--jobs must be 1 or more")
    for option, value in (("--segment", args.segment), ("--unit-id", args.unit_id)):
        if value and len(args.recordings) > 1:
            raise InputError(f"{option} {value} would give all {len(args.recordings)} units "
                             f"the same {option[2:].replace('-', ' ')}: set each recording's "
                             f"'# {option[2:].replace('-', '_')}:' line (import --segment "
                             "UNIT=SEGMENT), or calibrate the recordings one by one")
    folder = args.output
    if not folder.is_dir():
        check_writable(folder, "output folder")
        folder.mkdir()
    set_path = check_writable(folder / "set.json", "profile set")
    stems = [recording_stem(path) for path in args.recordings]
    duplicated = sorted({s for s in stems if stems.count(s) > 1})
    if duplicated:
        raise InputError(f"recordings with the same name ({', '.join(duplicated)}) would write "
                         "the same profile: rename them")
    overrides = tuple(_overrides(args).items())
    jobs = [UnitJob(path, folder / f"{stem}.json", args.method, args.init, args.sensor,
                    overrides, args.accept_poor)
            for path, stem in zip(args.recordings, stems, strict=False)]
    doc = calibrate_set(jobs, set_path, workers=args.jobs)
    for entry in doc["profiles"]:
        unit = entry["unit_id"] or entry["recording"]
        outcome = (f"refused: {entry['refused']}" if entry["refused"] else
                   f"verdict {entry['verdict']}, wrote {folder / entry['profile']}")
        print(f"{unit}: {outcome}")
    warn_repeated_units([(e["unit_id"], e["recording"]) for e in doc["profiles"]])
    refused = [e for e in doc["profiles"] if e["refused"]]
    print(f"wrote {set_path}: {len(jobs) - len(refused)} of {len(jobs)} units calibrated")
    if refused:
        raise CalibrationRefused(f"{len(refused)} of {len(jobs)} units refused (listed in "
                                 f"{set_path}); the others were written", cause="set-refusals")
    return 0


def warn_repeated_units(units: list[tuple[str | None, str]]) -> None:
    """One warning line (stderr) per unit id that several recordings name: profiles pair with
    recordings by unit id, so those units cannot be told apart."""
    by_unit: dict[str, list[str]] = {}
    for unit, recording in units:
        if unit:
            by_unit.setdefault(unit, []).append(str(recording))
    for unit, recordings in by_unit.items():
        if len(recordings) > 1:
            print(f"magcal: warning: {len(recordings)} recordings name unit {unit} "
                  f"({', '.join(recordings)}): profiles pair with recordings by unit id; "
                  "correct their '# unit_id:' lines if these are different units",
                  file=sys.stderr)


def describe(session) -> str:
    """Table 1 for the methods run, then each method's checks and verdict."""
    columns = {m: r.info.label for m, r in session.results.items() if r.calibration}
    lines = [table1_text(session.table1(), columns), ""]
    for result in session.results.values():
        if result.calibration is None:
            continue
        lines.append(f"quality of {result.info.label}: verdict {result.verdict}")
        lines += [f"  {c['verdict']:<5} {c['message']}" for c in result.checks]
    return "\n".join(lines)


def table1_text(rows, columns: dict[str, str], width: int = 22) -> str:
    """The paper's Table 1 as text: one row per parameter, one column per calibration."""
    out = ["parameter".ljust(16) + "".join(name.rjust(width) for name in columns.values())]
    for row in rows:
        texts = row.texts()
        out.append(f"{row.label} ({row.unit})".ljust(16)
                   + "".join(texts[key].replace("\u00b1", "+-").rjust(width) for key in columns))
    return "\n".join(out)


# -- apply ------------------------------------------------------------------------------------

def run_apply(args) -> int:
    import numpy as np

    from ..outputs import check_writable, write_atomic
    from ..profile import load_calibration
    from ..recording import TIME, load_recording

    check_writable(args.output)
    calibration = load_calibration(args.profile)
    recording = load_recording(args.recording, check_sampling=False)
    field = calibration.apply(recording.mag)
    header = ",".join([TIME, "mag_body_x", "mag_body_y", "mag_body_z"])
    rows = np.column_stack([recording.time, field])
    lines = "\n".join(",".join(f"{v:.9g}" for v in row) for row in rows)
    write_atomic(args.output, f"{header}\n{lines}\n")
    missing = int(len(rows) - recording.has_field.sum())
    print(f"wrote {args.output}: {len(rows)} calibrated samples"
          + (f" ({missing} rows without a field sample left NaN)" if missing else ""))
    return 0


# -- demo -------------------------------------------------------------------------------------

def run_demo(args) -> int:
    import numpy as np

    from ..accuracy import direction_error_summary
    from ..calibration.model import Calibration
    from ..sensors import load_sensor
    from ..session import Session, table1_rows
    from ..simulate import SCENARIOS, Simulator
    from ..validation import print_table2_demo

    sensor = load_sensor()
    sim = Simulator(SCENARIOS[args.scenario], args.seed)
    recording = sim.recording()
    truth = Calibration.from_dict(sim.truth.calibration_dict(), method="truth")
    print(f"magcal demo: simulated calibration motion, {recording.duration:.0f} s at "
          f"{recording.rate_hz:.0f} Hz (scenario {args.scenario}, seed {args.seed})\n")
    session = Session(recording).run(METHOD_IDS)
    nominal = Calibration("nominal", sensor.nominal_offset, np.diag(sensor.nominal_sensitivity))
    columns = {"nominal": nominal, **session.calibrations, "truth": truth}
    labels = {"nominal": "without compensation",
              **{m: session.results[m].info.label for m in session.calibrations}, "truth": "truth"}
    print("Table 1 analogue: estimated magnetometer parameters (+- 1 sigma); Z-Y-Z angles in "
          "degrees.\nNear theta = 0 only psi + phi is determined, hence their large sigmas.")
    print(table1_text(table1_rows(columns), labels))
    print("\nDirection error of the calibrated field over 2000 directions (deg):")
    for result in session.results.values():
        if result.calibration is None:
            print(f"  {result.info.label:<10} refused: {result.refusal}")
            continue
        err = direction_error_summary(result.calibration, truth)
        print(f"  {result.info.label:<10} median {err['median_deg']:6.3f}   max "
              f"{err['max_deg']:6.3f}   ({result.elapsed_s:.2f} s, verdict {result.verdict})")
    print(f"\nrecommended: {session.recommendation().reason}\n")
    print_table2_demo({session.results[m].info.label: calibration
                       for m, calibration in session.calibrations.items()},
                      sim.config, seed=args.seed + 100)
    sys.stdout.flush()
    return 0
