"""The one table of calibration methods: their names and what each estimates.

Every front end names a method by its ``id`` (what ``--method`` takes), writes ``name`` into
profiles (CONTRACTS.md 3) and shows ``label``; :func:`method_info` accepts any of the three.
"""

from __future__ import annotations

from dataclasses import dataclass

from ..errors import InputError


@dataclass(frozen=True)
class MethodInfo:
    id: str                    # command-line id: "2"
    name: str                  # profile "method": "kondo-2"
    label: str                 # shown to people: "method 2"
    summary: str
    estimates_alignment: bool  # A (magnetometer -> gyro frame); identity otherwise
    full_soft_iron: bool       # 3x3 S; diagonal sensitivity otherwise (paper) or symmetric
    estimates_gyro_bias_and_lag: bool
    iterative: bool            # a filter run in passes, which must converge


METHOD_TABLE: tuple[MethodInfo, ...] = (
    MethodInfo("1", "kondo-1", "method 1", "paper method 1: EKF on sensitivity and offset",
               False, False, False, True),
    MethodInfo("2", "kondo-2", "method 2", "paper method 2: + magnetometer-to-gyro alignment",
               True, False, False, True),
    MethodInfo("ellipsoid", "ellipsoid", "ellipsoid",
               "algebraic ellipsoid fit (Li & Griffiths 2004): symmetric soft iron, no alignment",
               False, True, False, False),
    MethodInfo("refined", "refined", "refined",
               "full 3x3 soft iron, alignment, gyro bias and lag; EKF then batch ML",
               True, True, True, True),
)
METHOD_IDS: tuple[str, ...] = tuple(m.id for m in METHOD_TABLE)
_BY_ANY_NAME = {key: m for m in METHOD_TABLE for key in (m.id, m.name, m.label)}


def method_info(key: str) -> MethodInfo:
    """The method named by its id (``2``), profile name (``kondo-2``) or label (``method 2``)."""
    try:
        return _BY_ANY_NAME[str(key)]
    except KeyError:
        raise InputError(f"unknown method '{key}': use one of {', '.join(METHOD_IDS)}") from None


def aligning_names() -> frozenset[str]:
    """Profile method names whose calibration estimates the alignment."""
    return frozenset(m.name for m in METHOD_TABLE if m.estimates_alignment)
