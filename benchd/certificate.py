"""Calibration certificate of one solve: a self-contained HTML page (inline CSS and SVG).

Contents follow ISO/IEC 17025:2017 section 7.8 where they apply to this bench: title, lab,
unique identification on the page, customer and item, method, dates (calibration, issue),
conditions (site, gravity, sampling, noise model), results with 1 sigma and expanded
uncertainty (k = 2, coverage ~95 %), observability statements, residual figures, the datasets
the result rests on (with their sha256), software version, the authorisation line and the
statement on traceability.  Input is plain data (dicts), so the page can be rebuilt from the
stored solve at any time and the same inputs give the same page.
"""

from __future__ import annotations

import html
from collections.abc import Mapping, Sequence
from datetime import UTC, datetime
from importlib import metadata
from typing import Any

import numpy as np

from solver.model import AXES, HUMAN_LABEL, HUMAN_UNIT, PARAM_NAMES, SCALE_INDEX

COVERAGE_K = 2.0


def software_version() -> dict[str, str]:
    try:
        version = metadata.version("benchd")
    except metadata.PackageNotFoundError:  # running from a source tree that is not installed
        version = "unknown"
    return {"name": "benchd", "version": version}


def cal_vector(d: Mapping[str, Any]) -> np.ndarray:
    """Flatten a CAL object (solver.model.Calibration.to_dict layout) into the 30-vector,
    without the value checks of ``Calibration.from_dict`` (a sigma CAL is not near 1)."""
    v = np.zeros(30)
    for off, triad, last in ((0, "gyro", "quadratic"), (15, "accel", "lever_arm")):
        t = d[triad]
        for i, ai in enumerate(AXES):
            v[off + 5 * i + i] = float(t["scale"][i])
            for j, aj in enumerate(AXES):
                if i != j:
                    v[off + 5 * i + j] = float(t["misalignment"][ai + aj])
            v[off + 5 * i + 3] = float(t["bias"][i])
            v[off + 5 * i + 4] = float(t[last][i])
    return v


def parameter_rows(
    initial: Mapping[str, Any], estimate: Mapping[str, Any], sigma: Mapping[str, Any]
) -> list[dict[str, Any]]:
    """Per parameter: name, unit, initial, estimate, correction, sigma, expanded U (human)."""
    k0, k1, s = cal_vector(initial), cal_vector(estimate), cal_vector(sigma)
    h0, h1 = k0.copy(), k1.copy()
    idx = list(SCALE_INDEX)
    h0[idx] -= 1.0  # scale factors as (S - 1)
    h1[idx] -= 1.0
    h0, h1, hs = h0 / HUMAN_UNIT, h1 / HUMAN_UNIT, s / HUMAN_UNIT
    return [
        {
            "name": PARAM_NAMES[i],
            "unit": HUMAN_LABEL[i],
            "initial": float(h0[i]),
            "estimate": float(h1[i]),
            "correction": float(h1[i] - h0[i]),
            "sigma": float(hs[i]),
            "expanded": float(COVERAGE_K * hs[i]),
        }
        for i in range(30)
    ]


def _e(x: Any) -> str:
    return html.escape(str(x), quote=True)


def _num(x: float, digits: int = 4) -> str:
    if x is None or not np.isfinite(x):
        return "n/a"
    return f"{x:.{digits}g}" if abs(x) >= 1e-3 or x == 0 else f"{x:.3e}"


def _bars_svg(
    title: str, labels: Sequence[str], before: Sequence[float], after: Sequence[float], unit: str
) -> str:
    """Grouped bar chart (before grey, after blue) of per-dataset residual norms."""
    n = len(labels)
    if n == 0:
        return f"<p>{_e(title)}: no residuals in the result.</p>"
    w_bar, gap, h, top, left = 8, 6, 160, 24, 48
    width = left + n * (2 * w_bar + gap) + 10
    vmax = max([*before, *after, 1e-12])
    sy = (h - 30) / vmax
    parts = [
        f'<svg xmlns="http://www.w3.org/2000/svg" width="{width}" height="{h + top + 40}" '
        f'role="img" aria-label="{_e(title)}">',
        f'<text x="{left}" y="14" font-size="12">{_e(title)} [{_e(unit)}] '
        f'(grey: before, blue: after)</text>',
        f'<line x1="{left}" y1="{top + h}" x2="{width - 5}" y2="{top + h}" stroke="#444"/>',
        f'<text x="2" y="{top + h - (h - 30) + 4}" font-size="10">{_num(vmax, 3)}</text>',
        f'<text x="2" y="{top + h}" font-size="10">0</text>',
    ]
    for i, lab in enumerate(labels):
        x = left + i * (2 * w_bar + gap)
        for k, (val, color) in enumerate(((before[i], "#999"), (after[i], "#1f5fbf"))):
            bh = max(val * sy, 0.5)
            parts.append(
                f'<rect x="{x + k * w_bar}" y="{top + h - bh:.1f}" width="{w_bar - 1}" '
                f'height="{bh:.1f}" fill="{color}"><title>{_e(lab)}: {_num(val)}</title></rect>'
            )
        parts.append(
            f'<text x="{x}" y="{top + h + 12}" font-size="8" '
            f'transform="rotate(60 {x} {top + h + 12})">{_e(lab)}</text>'
        )
    parts.append("</svg>")
    return "".join(parts)


def _residual_figures(result: Mapping[str, Any]) -> str:
    res = result.get("residuals") or {}
    before = {r["file"]: r for r in res.get("before", [])}
    after = {r["file"]: r for r in res.get("after", [])}
    files = [f for f in before if f in after] or list(after)
    if not files:
        return "<p>The result carries no residuals.</p>"

    def norm(r: Mapping[str, Any] | None, key: str) -> float:
        return float(np.linalg.norm(r[key])) if r else 0.0

    att = _bars_svg(
        "End attitude residual per dataset",
        files,
        [norm(before.get(f), "attitude_arcsec") for f in files],
        [norm(after.get(f), "attitude_arcsec") for f in files],
        "arcsec",
    )
    vel = _bars_svg(
        "End velocity residual per dataset",
        files,
        [1e3 * norm(before.get(f), "velocity_m_s") for f in files],
        [1e3 * norm(after.get(f), "velocity_m_s") for f in files],
        "mm/s",
    )
    return f"<div class='fig'>{att}</div><div class='fig'>{vel}</div>"


def _table(headers: Sequence[str], rows: Sequence[Sequence[Any]]) -> str:
    head = "".join(f"<th>{_e(h)}</th>" for h in headers)
    body = "".join("<tr>" + "".join(f"<td>{_e(c)}</td>" for c in r) + "</tr>" for r in rows)
    return f"<table><thead><tr>{head}</tr></thead><tbody>{body}</tbody></table>"


_CSS = """
body{font-family:sans-serif;max-width:1000px;margin:1em auto;color:#111}
h1{font-size:1.5em;margin-bottom:0}h2{font-size:1.1em;border-bottom:1px solid #999}
table{border-collapse:collapse;font-size:0.85em}td,th{border:1px solid #bbb;padding:2px 6px}
td{text-align:right}td:first-child{text-align:left}.id{font-family:monospace}
.meta td{text-align:left}.warn{color:#a40}.fig{overflow-x:auto}
.sign{margin-top:2em;border-top:1px solid #000;width:22em;padding-top:4px}
"""


def certificate_id(campaign_id: Any, solve_id: Any) -> str:
    return f"BENCHD-C{campaign_id}-S{solve_id}"


def render_certificate(
    *,
    solve: Mapping[str, Any],
    campaign: Mapping[str, Any],
    datasets: Sequence[Mapping[str, Any]],
    result: Mapping[str, Any],
    lab: Mapping[str, str],
    issued: datetime | None = None,
) -> str:
    """HTML certificate.  ``solve``: id, options, inputs, software, created/finished (epoch s);
    ``campaign``: id, imu, site, sample_kind, sample_rate_hz, plates, noise,
    initial_calibration (campaign.json fields); ``datasets``: name, plate, state, n_samples,
    sha256, recorded (epoch s); ``result``: the benchd-result/1 dict; ``lab``: name,
    address, customer, authorised_by."""
    issued = issued or datetime.now(UTC)
    cid = certificate_id(campaign.get("id"), solve.get("id"))
    imu = campaign.get("imu", {})
    site = campaign.get("site", {})
    noise = campaign.get("noise", {})
    opts = solve.get("options", {})
    initial = result.get("initial_calibration") or campaign["initial_calibration"]
    rows = parameter_rows(initial, result["calibration"], result["sigma"])
    sw = solve.get("software") or software_version()

    def when(t: Any) -> str:
        if t is None:
            return "n/a"
        return datetime.fromtimestamp(float(t), UTC).strftime("%Y-%m-%d %H:%M:%S UTC")

    rec_times = [d["recorded"] for d in datasets if d.get("recorded") is not None]
    cal_dates = (
        f"{when(min(rec_times))} to {when(max(rec_times))}" if rec_times else "n/a"
    )
    unobs = list(result.get("unobservable") or [])
    obs_html = (
        "<ul>" + "".join(f"<li class='warn'>{_e(u)}</li>" for u in unobs) + "</ul>"
        if unobs
        else "<p>All 30 parameters are observable from these datasets "
        "(no weak direction in the weighted sensitivity).</p>"
    )
    params = _table(
        ["parameter", "unit", "before", "after", "correction", "1σ", f"U (k={COVERAGE_K:g})"],
        [
            [
                r["name"], r["unit"], _num(r["initial"]), _num(r["estimate"]),
                _num(r["correction"]), _num(r["sigma"], 3), _num(r["expanded"], 3),
            ]
            for r in rows
        ],
    )
    ds_rows = _table(
        ["#", "dataset", "plate", "state", "samples", "sha256"],
        [
            [i + 1, d.get("name", ""), d.get("plate", ""), d.get("state", ""),
             d.get("n_samples", ""), d.get("sha256", "")]
            for i, d in enumerate(datasets)
        ],
    )
    plates = campaign.get("plates", {})
    plate_txt = "; ".join(
        f"{n}: roll {p['roll_deg']:g}°, pitch {p['pitch_deg']:g}°, yaw {p['yaw_deg']:g}°"
        for n, p in plates.items()
    )
    meta = _table(
        ["item", "value"],
        [
            ["Certificate number", cid],
            ["Laboratory", f"{lab.get('name', '')} {lab.get('address', '')}".strip()],
            ["Customer", lab.get("customer") or campaign.get("customer") or "not stated"],
            ["Item calibrated", f"IMU {imu.get('model', '?')}, serial {imu.get('serial', '?')}"],
            ["Method", "plate-to-plate systematic calibration (Rahimi & Nikkhah, NAVIGATION "
             f"2020); estimator mode {opts.get('mode', '?')}, "
             f"{'velocity errors only' if opts.get('velocity_only') else 'attitude and velocity'}"],
            ["Date(s) of calibration", cal_dates],
            ["Date of solve", when(solve.get("finished") or solve.get("created"))],
            ["Date of issue", issued.strftime("%Y-%m-%d %H:%M:%S UTC")],
            ["Site", f"latitude {site.get('latitude_deg', '?')}°, longitude "
             f"{site.get('longitude_deg', '?')}°, height {site.get('height_m', '?')} m "
             "(WGS-84 normal gravity, Earth rate)"],
            ["Sampling", f"{campaign.get('sample_kind', '?')} samples at "
             f"{campaign.get('sample_rate_hz', '?')} Hz"],
            ["Alignment plates", plate_txt or "n/a"],
            ["Noise model", ", ".join(f"{k} {v}" for k, v in noise.items()) or "n/a"],
            ["Fit", f"χ²/dof {_num(result.get('chi2_dof', float('nan')))}, iterations "
             f"{result.get('iterations', '?')}, converged {result.get('converged', '?')}"],
            ["Software", f"{sw.get('name', 'benchd')} {sw.get('version', '?')}"],
        ],
    ).replace("<table>", "<table class='meta'>")
    return f"""<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8">
<title>Calibration certificate {_e(cid)}</title><style>{_CSS}</style></head>
<body>
<p class="id">{_e(cid)} · page 1 of 1</p>
<h1>Calibration certificate</h1>
<p>{_e(lab.get('name', ''))}</p>
<h2>Identification, method and conditions</h2>
{meta}
<h2>Results</h2>
<p>Calibration parameters before (initial calibration) and after this calibration, in the
units shown; scale factors as (S − 1). 1σ is the formal standard uncertainty of the weighted
least-squares estimate from the campaign's noise model; U is the expanded uncertainty with
coverage factor k = {COVERAGE_K:g}, which for a normal distribution corresponds to a coverage
probability of approximately 95 %.</p>
{params}
<h2>Observability</h2>
{obs_html}
<h2>Residuals</h2>
{_residual_figures(result)}
<h2>Datasets</h2>
{ds_rows}
<h2>Statements</h2>
<p>Traceability: the reference quantities are the attitudes of the alignment plates (their
calibration certificates establish traceability to SI angle), the local gravity from the
WGS-84 normal gravity model at the stated site, and the Earth rotation rate (WGS-84).
Time is the IMU's own sample clock.</p>
<p>The results relate only to the item calibrated, under the conditions stated, at the time
of calibration. This certificate shall not be reproduced except in full without the written
approval of the laboratory.</p>
<div class="sign">Authorised by: {_e(lab.get('authorised_by') or '')}
<br>name, function, signature, date</div>
</body></html>
"""
