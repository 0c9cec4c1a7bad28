"""``magcal batch STUDY -o OUT`` (CONTRACTS.md sections 4 and 7): see :mod:`magcal.batch`."""

from __future__ import annotations

from pathlib import Path

from ..calibration.methods import METHOD_IDS
from .posture import fusion_options


def register(commands) -> None:
    p = commands.add_parser(
        "batch", help="a study's archive: every session's profiles and trials' orientations",
        description="Calibrate every unit of every session (STUDY/<session>/calibration/"
                    "*.csv) and write every trial's orientations (STUDY/<session>/trials/"
                    "<trial>/*.csv) as posture CSVs and one OpenSense .sto, with summary.csv, "
                    "trials.csv and manifest.json in OUT. A second run redoes only what "
                    "changed. Exit 0 all done, 3 some unit refused or some trial failed.")
    p.add_argument("study", type=Path, metavar="STUDY")
    p.add_argument("-o", "--output", type=Path, required=True, metavar="OUT")
    p.add_argument("--method", default="2", metavar="M",
                   help=f"calibration method, one of {', '.join(METHOD_IDS)} (default 2)")
    p.add_argument("--init", choices=("auto", "nominal"), default="auto")
    p.add_argument("--accept-poor", action="store_true",
                   help="also write profiles whose quality verdict is fail")
    fusion_options(p, rejection_default=True)  # the trials' VQF settings, as posture's
    where = p.add_mutually_exclusive_group()
    where.add_argument("--jobs", type=int, metavar="N",
                       help="local worker processes (default: all cores)")
    where.add_argument("--scheduler", metavar="ADDRESS",
                       help="a dask.distributed scheduler, e.g. tcp://host:8786 (optional "
                            "extra 'cluster'); its workers must see STUDY and OUT")
    p.set_defaults(run=run_batch_command)


def run_batch_command(args) -> int:
    from ..batch import BatchOptions, cluster_executor, local_executor, run_batch
    from ..calibration.methods import method_info
    from ..errors import InputError

    if args.jobs is not None and args.jobs < 1:
        raise InputError("--jobs takes a whole number of at least 1")
    options = BatchOptions(method=method_info(args.method).id, init=args.init,
                           accept_poor=args.accept_poor, mag_rejection=args.mag_rejection,
                           variant=args.variant)
    client = None
    if args.scheduler:
        executor, client = cluster_executor(args.scheduler)
    else:
        executor = local_executor(args.jobs)
    try:
        with executor:
            result = run_batch(args.study, args.output, options, executor)
    finally:
        if client is not None:
            client.close()
    print(f"{len(result.units)} units ({result.refused} refused), {len(result.trials)} trials "
          f"({result.failed_trials} not ok): {result.ran} tasks computed, {result.reused} "
          f"up to date; summary in {args.output / 'summary.csv'}")
    return result.exit_status
