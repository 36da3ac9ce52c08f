"""Calibration certificate of one solve: a self-contained HTML page (inline CSS and SVG).

Contents follow ISO/IEC 17025:2017 section 7.8: title; laboratory name, address and
accreditation; the certificate number on every printed page with "page n of N" (CSS paged
media margin boxes, which Chromium prints); customer; item; method; measurement dates (from
the datasets' own transitions) and date of issue; conditions (site, gravity, sampling,
temperature from the sample files, the plates and their own certificates); results in words
with 1σ, combined and expanded uncertainty (k = 2) and an uncertainty budget; observability
in one sentence with the details listed; residual figures with labelled log axes; the
datasets (name, dates, sha256); the lifecycle (drafted, reviewed, issued: who and when) and
what it supersedes.  A result whose verdict is not "ok" gives a draft marked NOT VALID AS A
CALIBRATION, with the reasons on every page.

Input is plain data (dicts), so the page can be rebuilt from the stored solve at any time and
the same inputs give the same page.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from datetime import UTC, datetime
from importlib import metadata
from typing import Any

import numpy as np

from benchd.certificate_figures import esc as _e
from benchd.certificate_figures import label as _label
from benchd.certificate_figures import num as _num
from benchd.certificate_figures import residual_figures
from benchd.names import verdict_of
from benchd.uncertainty_budget import SOURCES, budget, group_maxima
from solver.model import AXES, HUMAN_LABEL, HUMAN_UNIT, PARAM_GROUPS, PARAM_NAMES, SCALE_INDEX

COVERAGE_K = 2.0

# Sensor and error term of each parameter group, in words; units as printed.
GROUP_WORDS: dict[str, tuple[str, str]] = {
    "gyro_scale": ("Gyroscopes", "scale factor error (S − 1)"),
    "gyro_misalignment": ("Gyroscopes", "misalignment"),
    "gyro_bias": ("Gyroscopes", "bias"),
    "gyro_quadratic": ("Gyroscopes", "quadratic (g-insensitive) coefficient"),
    "accel_scale": ("Accelerometers", "scale factor error (S − 1)"),
    "accel_misalignment": ("Accelerometers", "misalignment"),
    "accel_bias": ("Accelerometers", "bias"),
    "accel_lever_arm": ("Accelerometers", "size effect (lever arm)"),
}
UNIT_WORDS = {"ug": "µg", "deg/h": "°/h", "arcsec": "″ (arcsec)", "ppm per rad/s": "ppm/(rad/s)"}
NOISE_WORDS = {
    "arw_deg_per_sqrt_h": ("angle random walk", "°/√h"),
    "vrw_m_per_s_per_sqrt_h": ("velocity random walk", "m/s/√h"),
    "plate_repeatability_arcsec": ("plate repeatability", "″"),
}
STATUS_WORDS = {"draft": "DRAFT — not issued", "reviewed": "REVIEWED — not yet issued",
                "issued": "ISSUED", "superseded": "SUPERSEDED", "preview": "PREVIEW — not issued"}


def software_version() -> dict[str, str]:
    try:
        version = metadata.version("benchd")
    except metadata.PackageNotFoundError:  # running from a source tree that is not installed
        version = "unknown"
    return {"name": "benchd", "version": version}


def _f(x: Any) -> float:
    return float("nan") if x is None else float(x)


def cal_vector(d: Mapping[str, Any]) -> np.ndarray:
    """Flatten a CAL object (solver.model.Calibration.to_dict layout) into the 30-vector,
    without the value checks of ``Calibration.from_dict`` (a sigma CAL is not near 1; a
    parameter that is not determined has a null sigma, NaN here)."""
    v = np.zeros(30)
    for off, triad, last in ((0, "gyro", "quadratic"), (15, "accel", "lever_arm")):
        t = d[triad]
        for i, ai in enumerate(AXES):
            v[off + 5 * i + i] = _f(t["scale"][i])
            for j, aj in enumerate(AXES):
                if i != j:
                    v[off + 5 * i + j] = _f(t["misalignment"][ai + aj])
            v[off + 5 * i + 3] = _f(t["bias"][i])
            v[off + 5 * i + 4] = _f(t[last][i])
    return v


def param_words(i: int) -> str:
    """'x', 'x axis, y input' ... : the axis words of parameter i within its group."""
    tail = PARAM_NAMES[i].split(".")[-1]
    return f"{tail[0]} axis, {tail[1]} input" if len(tail) == 2 else f"{tail} axis"


def _determined(result: Mapping[str, Any]) -> list[bool]:
    params = result.get("parameters")
    flags = [True] * 30
    if isinstance(params, Mapping):
        params = [{"name": k, **v} for k, v in params.items()]
    if isinstance(params, list):
        by = {p.get("name"): p for p in params if isinstance(p, Mapping)}
        flags = [by.get(n, {}).get("determined", True) is not False for n in PARAM_NAMES]
    return flags


def parameter_rows(
    initial: Mapping[str, Any], estimate: Mapping[str, Any], sigma: Mapping[str, Any],
    determined: Sequence[bool] | None = None,
) -> list[dict[str, Any]]:
    """Per parameter: name, words, unit, initial, estimate, correction, sigma, expanded U
    (human units); sigma and U are None for a parameter the datasets do not determine."""
    k0, k1, s = cal_vector(initial), cal_vector(estimate), cal_vector(sigma)
    h0, h1 = k0.copy(), k1.copy()
    idx = list(SCALE_INDEX)
    h0[idx] -= 1.0  # scale factors as (S - 1)
    h1[idx] -= 1.0
    h0, h1, hs = h0 / HUMAN_UNIT, h1 / HUMAN_UNIT, s / HUMAN_UNIT
    det = list(determined) if determined is not None else [True] * 30
    rows = []
    for i in range(30):
        ok = det[i] and bool(np.isfinite(hs[i]))
        rows.append({
            "name": PARAM_NAMES[i], "group": PARAM_GROUPS[i], "words": param_words(i),
            "unit": HUMAN_LABEL[i], "initial": float(h0[i]), "estimate": float(h1[i]),
            "correction": float(h1[i] - h0[i]), "determined": ok,
            "sigma": float(hs[i]) if ok else None,
            "expanded": float(COVERAGE_K * hs[i]) if ok else None,
        })
    return rows


def _unit(u: str) -> str:
    return UNIT_WORDS.get(u, u)


THERMAL_UNIT_WORDS = {"ppm": "ppm", "arcsec": "arcsec", "deg/h": "(°/h)", "ug": "µg",
                      "mm": "mm", "ppm per rad/s": "(ppm/(rad/s))"}


def thermal_unit(i: int, power: int) -> str:
    """Unit words of temperature coefficient k<power> of parameter i: ppm/°C, arcsec/°C,
    (°/h)/°C, µg/°C ... (°C² for k2)."""
    return THERMAL_UNIT_WORDS[HUMAN_LABEL[i]] + ("/°C" if power == 1 else "/°C²")


def thermal_html(result: Mapping[str, Any]) -> str:
    """The temperature-coefficient section of a result with ``thermal`` (else empty)."""
    th = result.get("thermal")
    if not isinstance(th, Mapping):
        return ""
    order = int(th.get("order", 1))
    rows = []
    for i, name in enumerate(PARAM_NAMES):
        sensor, term = GROUP_WORDS[PARAM_GROUPS[i]]
        cells = [f"{sensor} {term}, {param_words(i)}"]
        for p in range(1, order + 1):
            c = th["coefficients"][f"k{p}"][name]
            cells.append(f"{_num(c['value'])} ± {_num(c['sigma'], 2)} {thermal_unit(i, p)}"
                         if c.get("determined") else "not determined")
        rows.append(cells)
    model = "k(T) = k0 + k1·(T − T0)" + (" + k2·(T − T0)²" if order == 2 else "")
    head = (f"<p>{_e(model)} with T0 = {float(th['reference_temp_c']):.2f} °C; the results "
            f"above are k0, the calibration at T0. The datasets' mean temperatures span "
            f"{float(th['span_c']):.2f} °C. ± is the 1σ of the fit; a coefficient the "
            "temperatures of these datasets do not determine is said so.</p>")
    notes = "".join(f"<li>{_e(n)}</li>" for n in th.get("notes") or [])
    return ("<h2>Temperature coefficients</h2>" + head
            + _table(["parameter", *(f"k{p}" for p in range(1, order + 1))], rows)
            + (f"<ul class='small warn'>{notes}</ul>" if notes else ""))


def _css_string(text: str) -> str:
    """A CSS string literal safe inside <style> (no quote, backslash, newline or '<')."""
    out = text.replace("\\", "\\\\").replace('"', '\\"').replace("\n", " ")
    return '"' + out.replace("<", "\\3C ") + '"'


def _table(headers: Sequence[str], rows: Sequence[Sequence[Any]], cls: str = "") -> str:
    head = "".join(f"<th>{_e(h)}</th>" for h in headers)
    body = "".join("<tr>" + "".join(f"<td>{_e(c)}</td>" for c in r) + "</tr>" for r in rows)
    c = f" class='{cls}'" if cls else ""
    thead = f"<thead><tr>{head}</tr></thead>" if any(headers) else ""
    return f"<table{c}>{thead}<tbody>{body}</tbody></table>"


_CSS = """
body{font-family:"DejaVu Sans",sans-serif;max-width:1000px;margin:1em auto;color:#111;
font-size:10.5pt}
h1{font-size:1.6em;margin:0.2em 0}h2{font-size:1.1em;border-bottom:1px solid #999;
break-after:avoid}
table{border-collapse:collapse;font-size:0.85em;margin-bottom:0.6em}
td,th{border:1px solid #bbb;padding:2px 6px}thead{display:table-header-group}
tr{break-inside:avoid}td{text-align:right}td:first-child{text-align:left}
.meta td{text-align:left}.meta td:first-child{width:14em;font-weight:600}
.id{font-family:monospace}.warn{color:#a40}.fig{break-inside:avoid;margin-bottom:0.5em}
.params td.g{font-weight:600;text-align:left;background:#f2f2f2}
.notvalid{border:3px solid #b00;color:#b00;padding:6px 10px;font-weight:700;margin:0.5em 0}
.status{font-weight:700;letter-spacing:0.05em}
.sign{margin-top:2em;border-top:1px solid #000;width:24em;padding-top:4px}
.small{font-size:0.85em;color:#333}
@media screen{.running{border-bottom:1px solid #ccc;padding-bottom:4px}}
@media print{.running{display:none}body{max-width:none;margin:0}}
"""


def certificate_id(campaign_id: Any, solve_id: Any) -> str:
    return f"BENCHD-C{campaign_id}-S{solve_id}"


def _when(t: Any) -> str:
    if t is None:
        return "n/a"
    return datetime.fromtimestamp(float(t), UTC).strftime("%Y-%m-%d %H:%M UTC")


def _day(t: float) -> str:
    return datetime.fromtimestamp(float(t), UTC).strftime("%Y-%m-%d")


def measurement_dates(datasets: Sequence[Mapping[str, Any]]) -> str:
    """Dates the datasets were measured (their first and last protocol transition); imported
    datasets carry no measurement time and are said so."""
    starts = [d["measured_from"] for d in datasets if d.get("measured_from") is not None]
    ends = [d["measured_to"] for d in datasets if d.get("measured_to") is not None]
    missing = sum(1 for d in datasets if d.get("measured_from") is None)
    parts = []
    if starts:
        a, b = min(starts), max(ends or starts)
        parts.append(_day(a) if _day(a) == _day(b) else f"{_day(a)} to {_day(b)}")
        parts[-1] += f" ({_when(a)} – {_when(b)})"
    if missing:
        parts.append(f"{missing} dataset(s) imported from a campaign file without "
                     "measurement dates: not recorded")
    return "; ".join(parts) or "not recorded"


def temperature_text(datasets: Sequence[Mapping[str, Any]]) -> str:
    temps = [d["temperature"] for d in datasets if d.get("temperature")]
    if not temps:
        return "not recorded (the sample files carry no IMU temperature)"
    lo = min(t["min_c"] for t in temps)
    hi = max(t["max_c"] for t in temps)
    mean = sum(t["mean_c"] for t in temps) / len(temps)
    n_missing = len(datasets) - len(temps)
    tail = f"; {n_missing} dataset(s) without temperature" if n_missing else ""
    return (f"IMU internal temperature {mean:.1f} °C mean, {lo:.1f} to {hi:.1f} °C over "
            f"{len(temps)} dataset(s){tail}")


def _noise_text(noise: Mapping[str, Any]) -> str:
    parts = []
    for k, v in noise.items():
        words, unit = NOISE_WORDS.get(k, (k.replace("_", " "), ""))
        parts.append(f"{words} {v:g} {unit}".strip() if isinstance(v, int | float)
                     else f"{words} {v}")
    return ", ".join(parts) or "n/a"


def _measured_noise(result: Mapping[str, Any]) -> str | None:
    n = result.get("noise")
    if not isinstance(n, Mapping) or not n.get("measured"):
        return None
    m = n["measured"]
    arw = ", ".join(f"{v:.4g}" for v in m.get("arw_deg_per_sqrt_h") or [])
    vrw = ", ".join(f"{v:.4g}" for v in m.get("vrw_m_per_s_per_sqrt_h") or [])
    return (f"measured from the rests: angle random walk x, y, z {arw} °/√h; velocity random "
            f"walk {vrw} m/s/√h; the fit used the {n.get('used', 'declared')} model")


def _gravity_text(result: Mapping[str, Any]) -> str:
    g = result.get("gravity")
    if isinstance(g, Mapping) and g.get("value_m_s2") is not None:
        src = "surveyed" if g.get("source") == "surveyed" else "normal gravity, not surveyed"
        formula = f", {g['formula']}" if g.get("formula") else ""
        return (f"{g['value_m_s2']:.6f} m/s² ({src}{formula}), standard uncertainty "
                f"{g.get('sigma_mgal', 'n/a')} mGal")
    return "WGS-84 normal gravity at the site (not surveyed; assumed good to 5 mGal)"


def _plates_text(campaign: Mapping[str, Any], lab: Mapping[str, Any]) -> list[list[str]]:
    certs = {**(lab.get("plate_certificates") or {}),
             **(campaign.get("plate_certificates") or {})}
    rows = []
    for n, p in (campaign.get("plates") or {}).items():
        rows.append([n, f"roll {p['roll_deg']:g}°, pitch {p['pitch_deg']:g}°, "
                     f"yaw {p['yaw_deg']:g}°", certs.get(n) or "not identified"])
    return rows


def render_certificate(
    *,
    solve: Mapping[str, Any],
    campaign: Mapping[str, Any],
    datasets: Sequence[Mapping[str, Any]],
    result: Mapping[str, Any],
    lab: Mapping[str, Any],
    issued: datetime | None = None,
    cert: Mapping[str, Any] | None = None,
) -> str:
    """HTML certificate.  ``solve``: id, options, inputs, software, created/finished (epoch s);
    ``campaign``: id, imu, site, sample_kind, sample_rate_hz, plates, noise, customer,
    plate_certificates, initial_calibration (campaign.json fields); ``datasets``: name,
    plate, state, n_samples, sha256, measured_from/measured_to (epoch s or None),
    temperature ({mean_c, min_c, max_c} or None); ``result``: the benchd-result/1 dict;
    ``lab``: name, address, accreditation, customer, authorised_by, plate_certificates;
    ``cert``: the register row (number, status, created/reviewed/issued at and by,
    supersedes: {number, issued_at}) or None for a preview."""
    cert = dict(cert or {})
    status = cert.get("status", "preview")
    number = cert.get("number") or certificate_id(campaign.get("id"), solve.get("id"))
    issued_at = cert.get("issued_at")
    if issued_at is None and issued is not None and status == "issued":
        issued_at = issued.timestamp()
    verdict, reasons = verdict_of(result)
    valid = verdict == "ok"
    imu = campaign.get("imu", {})
    site = campaign.get("site", {})
    opts = solve.get("options", {})
    initial = result.get("initial_calibration") or campaign["initial_calibration"]
    rows = parameter_rows(initial, result["calibration"], result["sigma"],
                          _determined(result))
    plate_survey = float(lab.get("plate_survey_arcsec") or 1.0)
    bud = budget(result, [r["sigma"] for r in rows], plate_survey)
    sw = solve.get("software") or software_version()

    invalid_line = (f"NOT VALID AS A CALIBRATION — verdict “{verdict}”: "
                    + "; ".join(reasons)) if not valid else ""
    foot = invalid_line or STATUS_WORDS.get(status, status.upper())
    page_css = f"""
@page{{size:A4;margin:20mm 14mm {'34mm' if invalid_line else '22mm'} 14mm;
@top-left{{content:{_css_string('Certificate ' + number)};font-size:9pt}}
@top-right{{content:"page " counter(page) " of " counter(pages);font-size:9pt}}
@bottom-left{{content:{_css_string(foot)};font-size:8pt;color:{'#b00' if not valid else '#333'};
vertical-align:top}}
@bottom-right{{content:{_css_string(lab.get('name') or '')};font-size:8pt;vertical-align:top}}}}
"""
    # --- identification --------------------------------------------------------------------
    customer = campaign.get("customer") or lab.get("customer") or "not stated"
    if isinstance(customer, Mapping):
        customer = ", ".join(str(v) for v in customer.values() if v)
    lab_line = ", ".join(x for x in (lab.get("name"), lab.get("address")) if x) or "not stated"
    meta = _table(["", ""], [
        ["Certificate number", number],
        ["Status", STATUS_WORDS.get(status, status)],
        ["Laboratory", lab_line],
        ["Accreditation", lab.get("accreditation") or "not accredited (none configured)"],
        ["Customer", customer],
        ["Item calibrated", f"IMU {imu.get('model', '?')}, serial number "
         f"{imu.get('serial', '?')}"],
        ["Method", "plate-to-plate systematic calibration (Rahimi & Nikkhah, NAVIGATION 2020); "
         f"estimator {opts.get('mode', '?')}, " + ("velocity errors only"
         if opts.get("velocity_only") else "attitude and velocity errors")],
        ["Date(s) of measurement", measurement_dates(datasets)],
        ["Date of evaluation (solve)", _when(solve.get("finished") or solve.get("created"))],
        ["Date of issue", _when(issued_at) if issued_at is not None else "not issued"],
    ], "meta")
    conditions = _table(["", ""], [
        ["Site", f"latitude {site.get('latitude_deg', '?')}°, longitude "
         f"{site.get('longitude_deg', '?')}°, height {site.get('height_m', '?')} m"],
        ["Gravity", _gravity_text(result)],
        ["Temperature", temperature_text(datasets)],
        ["Sampling", f"{campaign.get('sample_kind', '?')} samples at "
         f"{campaign.get('sample_rate_hz', '?')} Hz"],
        ["Noise model (declared)", _noise_text(campaign.get("noise", {}))],
        *([["Noise (measured)", m]] if (m := _measured_noise(result)) else []),
        ["Fit", f"χ²/dof {_num(result.get('chi2_dof'), 3)}; {result.get('iterations', '?')} "
         f"iteration(s); {'converged' if result.get('converged') else 'NOT converged'}"],
        ["Software", f"{sw.get('name', 'benchd')} {sw.get('version', '?')}"],
    ], "meta")
    plates = _table(["plate", "nominal attitude", "plate's own certificate"],
                    _plates_text(campaign, lab), "meta")
    # --- results ---------------------------------------------------------------------------
    body_rows = []
    last_group = None
    order = list(GROUP_WORDS)
    grouped = sorted(zip(rows, bud["rows"], strict=True),
                     key=lambda rb: order.index(rb[0]["group"]))
    for r, b in grouped:
        if r["group"] != last_group:
            sensor, term = GROUP_WORDS[r["group"]]
            body_rows.append(f"<tr><td class='g' colspan='8'>{_e(sensor)} — {_e(term)} "
                             f"[{_e(_unit(r['unit']))}]</td></tr>")
            last_group = r["group"]
        nd = "not determined"
        cells = [r["words"], _num(r["initial"]), _num(r["estimate"]), _num(r["correction"]),
                 _num(r["sigma"], 2) if r["determined"] else nd,
                 _num(b["combined"], 2) if r["determined"] else nd,
                 _num(b["expanded"], 2) if r["determined"] else nd]
        body_rows.append("<tr>" + "".join(f"<td>{_e(c)}</td>" for c in cells) + "</tr>")
    params = ("<table class='params'><thead><tr><th>parameter</th><th>before</th>"
              "<th>after</th><th>correction</th><th>1σ (fit)</th><th>u (combined)</th>"
              f"<th>U (k={COVERAGE_K:g})</th></tr></thead><tbody>{''.join(body_rows)}"
              "</tbody></table>")
    gm = group_maxima(bud["rows"])
    bud_rows = []
    for g, (sensor, term) in GROUP_WORDS.items():
        maxima = gm.get(g, {})
        unit = _unit(HUMAN_LABEL[PARAM_GROUPS.index(g)])
        bud_rows.append([f"{sensor}, {term} [{unit}]",
                         *(_num(maxima.get(k), 2) if maxima.get(k) is not None else "—"
                           for k, _ in SOURCES),
                         _num(maxima.get("combined"), 2) if maxima.get("combined") is not None
                         else "not determined"])
    inp = bud["inputs"]
    budget_html = _table(["quantity (largest in group)", *(w for _, w in SOURCES),
                          "combined u"], bud_rows)
    nd_count = sum(1 for r in rows if not r["determined"])
    unobs = list(result.get("unobservable") or [])
    if unobs or nd_count:
        sentence = (f"{len(unobs)} combination(s) of parameters cannot be separated by these "
                    f"datasets; {nd_count} parameter(s) are not determined and keep their "
                    "initial value.")
        obs_html = (f"<p class='warn'>{_e(sentence)}</p><ul class='small'>"
                    + "".join(f"<li>{_e(u)}</li>" for u in unobs) + "</ul>")
    else:
        obs_html = ("<p>All 30 parameters are determined by these datasets "
                    "(no weak direction in the weighted sensitivity).</p>")
    outliers = result.get("outliers") or []
    out_html = ""
    if outliers:
        out_html = "<h2>Outlying datasets</h2>" + _table(
            ["dataset", "plate", "statistic", "p-value", "excluded", "cause"],
            [[_label(o.get("file", "")), o.get("plate", ""), _num(o.get("statistic"), 3),
              _num(o.get("p_value"), 2), "yes" if o.get("excluded") else "no",
              o.get("cause", "")] for o in outliers])
    ds_rows = _table(
        ["dataset", "plate", "measured", "temperature [°C]", "samples", "sha256"],
        [[d.get("name", ""), d.get("plate", ""),
          _when(d["measured_from"]) if d.get("measured_from") else "not recorded",
          (f"{d['temperature']['mean_c']:.1f}" if d.get("temperature") else "not recorded"),
          d.get("n_samples", ""), d.get("sha256", "")] for d in datasets])
    # --- lifecycle ---------------------------------------------------------------------------
    life = [["Drafted", f"{cert.get('created_by') or 'n/a'}, {_when(cert.get('created_at'))}"
             if cert.get("created_at") else "preview, not in the register"],
            ["Reviewed", f"{cert['reviewed_by']}, {_when(cert['reviewed_at'])}"
             if cert.get("reviewed_at") else "not reviewed"],
            ["Issued", f"{cert['issued_by']}, {_when(issued_at)}"
             if cert.get("issued_by") else "not issued"]]
    sup = cert.get("supersedes")
    if sup:
        life.append(["Supersedes", f"certificate {sup['number']} issued "
                     f"{_when(sup.get('issued_at'))}, which is withdrawn"])
    life_html = _table(["", ""], life, "meta")
    notes = "".join(f"<li>{_e(n)}</li>" for n in result.get("uncertainty_notes") or [])
    banner = (f"<div class='notvalid'>{_e(invalid_line)}</div>" if invalid_line else "")
    return f"""<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8">
<title>Calibration certificate {_e(number)}</title><style>{_CSS}{page_css}</style></head>
<body>
<p class="running id">Certificate {_e(number)} ·
<span class="status">{_e(STATUS_WORDS.get(status, status))}</span></p>
{banner}
<h1>Calibration certificate</h1>
<p><strong>{_e(lab.get('name') or '')}</strong><br>{_e(lab.get('address') or '')}
<br>{_e(lab.get('accreditation') or '')}</p>
<h2>Identification</h2>
{meta}
<h2>Conditions</h2>
{conditions}
<h2>Alignment plates</h2>
{plates}
<h2>Results</h2>
<p>Calibration parameters before (initial calibration) and after this calibration, by
sensor and kind; scale factors as (S − 1). 1σ is the formal standard uncertainty of the
weighted least-squares fit; u combines it with the plate survey, gravity and model
contributions of the budget below; U = k·u with coverage factor k = {COVERAGE_K:g}, which for
a normal distribution corresponds to a coverage probability of approximately 95 %.</p>
{params}
<h2>Uncertainty budget</h2>
<p class="small">Standard uncertainties per source, the largest of each group. Inputs:
χ²/dof {_num(inp['chi2_dof'], 3)} (model factor {_num(inp['birge'], 2)}), plate survey
{_num(inp['plate_survey_arcsec'], 2)}″, gravity {_num(inp['gravity_sigma_mgal'], 2)} mGal
({_e(inp['gravity_source'])}), noise model {_e(inp['noise_used'])}.</p>
{budget_html}
{f"<ul class='small'>{notes}</ul>" if notes else ""}
{thermal_html(result)}
<h2>Observability</h2>
{obs_html}
{out_html}
<h2>Residuals</h2>
{residual_figures(result)}
<h2>Datasets</h2>
{ds_rows}
<h2>Lifecycle</h2>
{life_html}
<p class="small">An issued certificate is frozen: benchd keeps its exact bytes and their
SHA-256 in its register; anyone can check a copy with
<code>GET /api/certificates/verify?sha256=…</code>.</p>
<h2>Statements</h2>
<p>Traceability: the reference quantities are the attitudes of the alignment plates (their
own certificates, identified above, establish traceability to SI angle), the local gravity
stated above, and the Earth rotation rate (WGS-84). Time is the IMU's own sample clock.</p>
<p>The results relate only to the item calibrated, under the conditions stated, at the time
of calibration. This certificate shall not be reproduced except in full without the written
approval of the laboratory.</p>
<div class="sign">Authorised by: {_e(lab.get('authorised_by') or '')}
<br>name, function, signature, date</div>
</body></html>
"""
