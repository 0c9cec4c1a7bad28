"""The ``magcal`` command line (CONTRACTS.md section 4).

Each module here registers its sub-commands; :func:`main` turns every
:class:`~magcal.errors.MagcalError` into one line on stderr and its exit status
(2 bad input or usage, 3 calibration refused), never a traceback.
"""

from __future__ import annotations

import argparse
import os
import sys

from .. import __version__
from ..errors import MagcalError
from . import core, device, lab, posture

COMMAND_MODULES = (core, device, posture, lab)


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # argparse's usage errors: exit 2 with one line, as ours
        self.print_usage(sys.stderr)
        self.exit(2, f"magcal: error: {message}\n")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="magcal", description="In-situ magnetometer calibration for "
                     "body-worn IMUs (gyro-aided EKF after Kondo et al.).")
    parser.add_argument("--version", action="version", version=f"magcal {__version__}")
    commands = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    for module in COMMAND_MODULES:
        module.register(commands)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "run", None):
        parser.print_help()
        return 2
    try:
        return int(args.run(args) or 0)
    except MagcalError as exc:
        print(f"magcal {args.command}: {exc}", file=sys.stderr)
        return exc.exit_status
    except KeyboardInterrupt:
        print(f"magcal {args.command}: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:  # output piped into e.g. `head`, which stopped reading
        sys.stdout = open(os.devnull, "w")
        return 0
