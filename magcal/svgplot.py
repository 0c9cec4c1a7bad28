"""The paper's Figs. 3-5 for a validation report as an SVG file, without a plotting library.

Roll, pitch and yaw over time: the reference (dashed, drawn last so that it stays visible)
and each estimator of Table 2. Yaw is unwrapped and shifted by whole turns towards the
reference. ``magcal validate --plot OUT.svg`` writes it; PNG or PDF figures come from the
app's session report.
"""

from __future__ import annotations

import math
from html import escape

import numpy as np

from .validation import ValidationReport

WIDTH, PANEL_HEIGHT = 1000, 240
LEFT, RIGHT, TOP, GAP, BOTTOM = 70, 20, 80, 50, 50
ANGLES = ("roll", "pitch", "yaw")
#: Okabe-Ito, colour-blind safe, without the yellow that vanishes on white.
COLOURS = ("#0072B2", "#D55E00", "#009E73", "#CC79A7", "#56B4E9", "#E69F00", "#000000")
MAX_POINTS = 2000  # per curve: finer than the figure's pixels, a small file


def continuous_yaw(yaw_deg: np.ndarray, like: np.ndarray) -> np.ndarray:
    """Unwrapped yaw, shifted by whole turns to lie nearest to ``like`` (the reference)."""
    out = np.full(len(yaw_deg), np.nan)
    valid = np.isfinite(yaw_deg)
    out[valid] = np.degrees(np.unwrap(np.radians(yaw_deg[valid])))
    both = np.isfinite(out) & np.isfinite(like)
    turns = np.round(np.median(out[both] - like[both]) / 360.0) if both.any() else 0.0
    return out - 360.0 * turns


def nice_ticks(low: float, high: float, count: int = 5) -> np.ndarray:
    """Round tick values (1, 2 or 5 times a power of ten) from below ``low`` to above ``high``."""
    if not high > low:
        low, high = low - 1.0, high + 1.0
    raw = (high - low) / count
    power = 10.0 ** math.floor(math.log10(raw))
    step = next(m * power for m in (1, 2, 5, 10) if m * power >= raw)
    return np.arange(math.floor(low / step) * step, math.ceil(high / step) * step + step / 2,
                     step)


def validation_svg(report: ValidationReport) -> str:
    """The three angle panels of ``report`` (which must have a reference) as SVG text."""
    if report.reference_euler_deg is None:
        raise ValueError("the report has no reference orientation to plot against")
    reference = report.reference_euler_deg.copy()
    reference[:, 2] = continuous_yaw(reference[:, 2], np.zeros(len(reference)))
    series = []
    for index, row in enumerate(report.rows):
        angles = row.euler_deg.copy()
        angles[:, 2] = continuous_yaw(angles[:, 2], reference[:, 2])
        series.append((row.name, angles, COLOURS[index % len(COLOURS)], ""))
    series.append(("reference", reference, "#000000", ' stroke-dasharray="6 4"'))
    height = TOP + 3 * PANEL_HEIGHT + 2 * GAP + BOTTOM
    parts = [f'<svg xmlns="http://www.w3.org/2000/svg" width="{WIDTH}" height="{height}" '
             f'viewBox="0 0 {WIDTH} {height}" font-family="sans-serif" font-size="12">',
             f'<rect width="{WIDTH}" height="{height}" fill="white"/>',
             f'<text x="{LEFT}" y="20" font-size="14">{escape(report.recording)}: orientation '
             'estimates against the reference</text>']
    parts += _legend(series)
    for axis, name in enumerate(ANGLES):
        parts += _panel(report.time, series, axis, name, TOP + axis * (PANEL_HEIGHT + GAP))
    parts.append("</svg>")
    return "\n".join(parts) + "\n"


def _legend(series) -> list[str]:
    parts, x = [], LEFT
    for name, _, colour, dash in series:
        parts.append(f'<line x1="{x}" y1="38" x2="{x + 24}" y2="38" stroke="{colour}" '
                     f'stroke-width="2"{dash}/>')
        parts.append(f'<text x="{x + 30}" y="42">{escape(name)}</text>')
        x += 40 + 7 * len(name)
    return parts


def _panel(time: np.ndarray, series, axis: int, name: str, top: float) -> list[str]:
    values = np.concatenate([angles[:, axis] for _, angles, _, _ in series])
    finite = values[np.isfinite(values)]
    x_ticks = nice_ticks(float(time[0]), float(time[-1]))
    y_ticks = nice_ticks(float(finite.min()), float(finite.max())) if finite.size else \
        nice_ticks(-1.0, 1.0)
    x_range = (min(x_ticks[0], time[0]), max(x_ticks[-1], time[-1]))
    y_range = (y_ticks[0], y_ticks[-1])
    width = WIDTH - LEFT - RIGHT

    def sx(t):
        return LEFT + (t - x_range[0]) / (x_range[1] - x_range[0]) * width

    def sy(v):
        return top + PANEL_HEIGHT - (v - y_range[0]) / (y_range[1] - y_range[0]) * PANEL_HEIGHT

    title = name + (" (deg), constant heading offset to the reference removed" if axis == 2
                    else " (deg)")
    parts = [f'<text x="{LEFT}" y="{top - 8}">{title}</text>',
             f'<rect x="{LEFT}" y="{top}" width="{width}" height="{PANEL_HEIGHT}" fill="none" '
             'stroke="#888"/>']
    for tick in x_ticks:
        parts.append(f'<line x1="{sx(tick):.1f}" y1="{top}" x2="{sx(tick):.1f}" '
                     f'y2="{top + PANEL_HEIGHT}" stroke="#ddd"/>')
        parts.append(f'<text x="{sx(tick):.1f}" y="{top + PANEL_HEIGHT + 16}" '
                     f'text-anchor="middle">{tick:g}</text>')
    for tick in y_ticks:
        parts.append(f'<line x1="{LEFT}" y1="{sy(tick):.1f}" x2="{LEFT + width}" '
                     f'y2="{sy(tick):.1f}" stroke="#ddd"/>')
        parts.append(f'<text x="{LEFT - 6}" y="{sy(tick) + 4:.1f}" '
                     f'text-anchor="end">{tick:g}</text>')
    if axis == 2:
        parts.append(f'<text x="{LEFT + width / 2}" y="{top + PANEL_HEIGHT + 34}" '
                     'text-anchor="middle">time (s)</text>')
    for _, angles, colour, dash in series:
        for points in _polylines(time, angles[:, axis], sx, sy):
            parts.append(f'<polyline fill="none" stroke="{colour}" stroke-width="1.5"{dash} '
                         f'points="{points}"/>')
    return parts


def _polylines(time: np.ndarray, values: np.ndarray, sx, sy) -> list[str]:
    """``points`` attributes of the finite runs of ``values`` (a NaN breaks the line)."""
    stride = max(1, math.ceil(len(values) / MAX_POINTS))
    t, v = time[::stride], values[::stride]
    finite = np.isfinite(v)
    edges = np.flatnonzero(np.diff(np.r_[0, finite.astype(int), 0]))
    return [" ".join(f"{sx(a):.1f},{sy(b):.1f}" for a, b in zip(t[s:e], v[s:e], strict=True))
            for s, e in zip(edges[::2], edges[1::2], strict=True) if e - s > 1]
