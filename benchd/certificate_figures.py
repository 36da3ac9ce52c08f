"""Figures of the certificate: inline SVG bar charts of the end residuals per dataset, on a
log axis with decade ticks and every dataset labelled (the paper's Fig 3-6)."""

from __future__ import annotations

import html
import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np


def esc(x: Any) -> str:
    return html.escape(str(x), quote=True)


def num(x: float | None, digits: int = 4) -> str:
    """Digits that mean something: 4 significant, no exponent for ordinary sizes."""
    if x is None or not np.isfinite(x):
        return "n/a"
    if x == 0:
        return "0"
    a = abs(x)
    if a >= 1e6 or a < 1e-4:
        return f"{x:.2e}"
    decimals = max(0, digits - 1 - int(math.floor(math.log10(a))))
    return f"{x:.{decimals}f}"


def _log_ticks(lo: float, hi: float) -> list[float]:
    return [10.0 ** k for k in range(int(math.floor(math.log10(lo))),
                                     int(math.ceil(math.log10(hi))) + 1)]


def _bars_svg(title: str, labels: Sequence[str], before: Sequence[float],
              after: Sequence[float], unit: str) -> str:
    """Grouped bars (before grey, after blue) per dataset on a log axis with decade ticks, so
    "after" bars 1000 times smaller than "before" stay visible; every dataset labelled."""
    n = len(labels)
    if n == 0:
        return f"<p>{esc(title)}: no residuals in the result.</p>"
    vals = [v for v in (*before, *after) if np.isfinite(v) and v > 0]
    lo = min(vals) if vals else 1e-3
    hi = max(vals) if vals else 1.0
    ticks = _log_ticks(lo, hi)
    t0, t1 = math.log10(ticks[0]), math.log10(ticks[-1])
    if t1 == t0:
        t1 = t0 + 1
        ticks.append(10.0 ** t1)
    w_bar, gap, h, top, left, bottom = 9, 8, 170, 26, 64, 56
    width = left + n * (2 * w_bar + gap) + 10

    def y(v: float) -> float:
        v = max(v, ticks[0])
        return top + h - (math.log10(v) - t0) / (t1 - t0) * h

    parts = [
        f'<svg xmlns="http://www.w3.org/2000/svg" viewBox="0 0 {width} {h + top + bottom}" '
        f'width="100%" style="max-width:{width}px" role="img" aria-label="{esc(title)}">',
        f'<text x="{left}" y="14" font-size="12">{esc(title)} [{esc(unit)}], log scale '
        f'(grey: before, blue: after)</text>',
        f'<line x1="{left}" y1="{top}" x2="{left}" y2="{top + h}" stroke="#444"/>',
        f'<line x1="{left}" y1="{top + h}" x2="{width - 5}" y2="{top + h}" stroke="#444"/>',
        f'<text x="12" y="{top + h / 2}" font-size="10" '
        f'transform="rotate(-90 12 {top + h / 2})" text-anchor="middle">{esc(unit)}</text>',
    ]
    for tv in ticks:
        ty = y(tv)
        parts.append(f'<line x1="{left - 4}" y1="{ty:.1f}" x2="{width - 5}" y2="{ty:.1f}" '
                     f'stroke="#ddd"/><text x="{left - 6}" y="{ty + 3:.1f}" font-size="9" '
                     f'text-anchor="end">{num(tv, 1)}</text>')
    for i, lab in enumerate(labels):
        x = left + 4 + i * (2 * w_bar + gap)
        for k, (val, color) in enumerate(((before[i], "#999"), (after[i], "#1f5fbf"))):
            yv = y(val) if np.isfinite(val) and val > 0 else top + h
            parts.append(
                f'<rect x="{x + k * w_bar}" y="{yv:.1f}" width="{w_bar - 1}" '
                f'height="{max(top + h - yv, 0.5):.1f}" fill="{color}">'
                f'<title>{esc(lab)}: {num(val)}</title></rect>')
        lx = x + w_bar
        parts.append(f'<text x="{lx}" y="{top + h + 8}" font-size="8" text-anchor="end" '
                     f'transform="rotate(-60 {lx} {top + h + 8})">{esc(lab)}</text>')
    parts.append("</svg>")
    return "".join(parts)


def label(file: str) -> str:
    return file[:-4] if file.endswith(".csv") else file


def residual_figures(result: Mapping[str, Any]) -> str:
    res = result.get("residuals") or {}
    before = {r["file"]: r for r in res.get("before", [])}
    after = {r["file"]: r for r in res.get("after", [])}
    files = [f for f in before if f in after] or list(after)
    if not files:
        return "<p>The result carries no residuals.</p>"

    def norm(r: Mapping[str, Any] | None, key: str) -> float:
        return float(np.linalg.norm(r[key])) if r else float("nan")

    labels = [label(f) for f in files]
    att = _bars_svg("End attitude residual per dataset", labels,
                    [norm(before.get(f), "attitude_arcsec") for f in files],
                    [norm(after.get(f), "attitude_arcsec") for f in files], "arcsec")
    vel = _bars_svg("End velocity residual per dataset", labels,
                    [1e3 * norm(before.get(f), "velocity_m_s") for f in files],
                    [1e3 * norm(after.get(f), "velocity_m_s") for f in files], "mm/s")
    return f"<div class='fig'>{att}</div><div class='fig'>{vel}</div>"
