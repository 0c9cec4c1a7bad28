"""Plain-JSON values and timestamps for the files magcal writes (profiles, reports, meta)."""

from __future__ import annotations

import math
from datetime import datetime, timezone

import numpy as np


def jsonable(value):
    """Plain JSON types; non-finite floats become null (JSON has no NaN)."""
    if isinstance(value, dict):
        return {str(k): jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [jsonable(v) for v in value]
    if isinstance(value, np.ndarray):
        return jsonable(value.tolist())
    if isinstance(value, (np.floating, float)):
        return float(value) if math.isfinite(value) else None
    if isinstance(value, np.integer):
        return int(value)
    if isinstance(value, np.bool_):
        return bool(value)
    return value


def utc_now() -> str:
    return datetime.now(timezone.utc).isoformat(timespec="seconds")
