// Solve and results: start, progress (with the remaining time), cancel; the verdict first,
// then the parameter table in words and human units with 1σ and U (k=2); observability in one
// sentence with the details expandable; convergence per group (paper Fig 7-9); end residuals
// before and after on log axes (Fig 3-6); the validation curve, said to be in-sample when
// its dataset was used in the fit.  A shown solve is linkable (#/solve/7) and survives a
// reload: the page reopens the campaign's latest done solve.

import { formatDetail, getJSON, postJSON } from "./api.js";
import { Certificates } from "./certs.js";
import { dsName, when } from "./names.js";
import { GROUPS, fmt, historyByGroup, parameterRows } from "./params.js";
import { lineChart, pairedBars } from "./plots.js";

const $ = (id) => document.getElementById(id);
const DONE = new Set(["done", "failed", "cancelled"]);

function norm(v) {
  return Array.isArray(v) ? Math.hypot(...v) : NaN;
}

function td(text, cls) {
  const e = document.createElement("td");
  e.textContent = text;
  if (cls) e.className = cls;
  return e;
}

const stripCsv = (f) => (typeof f === "string" && f.endsWith(".csv") ? f.slice(0, -4) : f);

export class Solves {
  constructor(store, ui, bus) {
    this.store = store;
    this.ui = ui;
    this.solve = null;
    this.timer = null;
    this.rendered = null; // id of the solve whose result is on the page
    this.startedAt = null; // {t, p}: when the bar first moved (remaining-time estimate)
    this.certs = new Certificates(ui);
    bus.addEventListener("solve", (ev) => this.onEvent(ev.detail));
    $("solve-form").addEventListener("submit", (ev) => {
      ev.preventDefault();
      this.start();
    });
    $("solve-cancel").addEventListener("click", () => this.cancel());
  }

  // The campaign changed (or was reloaded): show its latest done solve unless one of its own
  // solves is already shown or running.
  onCampaign() {
    const c = this.store.campaign;
    this.renderControls();
    if (!c) return;
    if (this.solve && String(this.solve.campaign_id) === String(c.id)) return;
    const done = (c.solves ?? []).filter((s) => s.status === "done");
    const last = done.at(-1);
    if (last) this.open(last.id, false);
    else this.clear();
  }

  clear() {
    this.solve = null;
    this.rendered = null;
    $("results").hidden = true;
    $("solve-status").textContent = "";
    this.renderControls();
  }

  async open(id, route = true) {
    try {
      this.solve = await getJSON(`/api/solves/${id}`);
    } catch (err) {
      this.ui.error(`solve ${id}: ${err.message}`);
      return null;
    }
    if (route) this.ui.route(`#/solve/${id}`);
    this.show();
    if (!DONE.has(this.solve.status)) this.poll();
    return this.solve;
  }

  // Enable Start only for a campaign with complete datasets and no solve running.
  renderControls() {
    const c = this.store.campaign;
    const complete = (c?.datasets ?? []).filter((d) => d.state === "complete").length;
    const running = this.solve && !DONE.has(this.solve.status);
    $("solve-start").disabled = !c || running || complete === 0;
    $("solve-cancel").disabled = !running;
    if (c && !running && !this.solve) {
      $("solve-status").textContent = complete ? `${complete} complete dataset(s)` : "no complete dataset yet";
    }
  }

  async start() {
    const c = this.store.campaign;
    if (!c) return;
    const body = { mode: $("solve-mode").value, velocity_only: $("solve-velocity-only").checked };
    try {
      const s = await postJSON(`/api/campaigns/${c.id}/solves`, body);
      this.solve = { ...s, campaign_id: c.id };
      this.startedAt = null;
      $("results").hidden = true;
      this.rendered = null;
      this.ui.route(`#/solve/${s.id}`);
      this.show();
      this.poll();
    } catch (err) {
      this.ui.error(`solve: ${formatDetail(err.detail) || err.message}`);
    }
  }

  async cancel() {
    if (!this.solve) return;
    try {
      this.solve = { ...this.solve, ...(await postJSON(`/api/solves/${this.solve.id}/cancel`, {})) };
      this.show();
    } catch (err) {
      this.ui.error(`cancel: ${formatDetail(err.detail) || err.message}`);
    }
  }

  // SSE "solve" events move the bar at once; polling is the fallback and fetches the result.
  onEvent(d) {
    if (!this.solve || (d.id ?? d.solve_id) !== this.solve.id) return;
    this.solve = { ...this.solve, ...d, result: this.solve.result };
    this.show();
  }

  poll() {
    clearTimeout(this.timer);
    const tick = async () => {
      if (!this.solve) return;
      try {
        this.solve = await getJSON(`/api/solves/${this.solve.id}`);
        this.show();
      } catch (err) {
        this.ui.error(err.message);
      }
      if (!DONE.has(this.solve.status)) this.timer = setTimeout(tick, 500);
      else this.ui.onSolveDone?.();
    };
    this.timer = setTimeout(tick, 300);
  }

  // Remaining time from the progress rate since the bar first moved.
  remaining(p) {
    const now = performance.now();
    if (!(p > 0)) return "";
    if (!this.startedAt) this.startedAt = { t: now, p };
    const dp = p - this.startedAt.p;
    const dt = (now - this.startedAt.t) / 1000;
    if (dp <= 0.01 || dt < 1) return "";
    const left = ((1 - p) * dt) / dp;
    return ` · about ${left < 90 ? `${Math.ceil(left)} s` : `${Math.ceil(left / 60)} min`} left`;
  }

  show() {
    const s = this.solve;
    const p = Number(s.progress?.fraction ?? s.progress ?? 0);
    $("solve-progress").value = s.status === "done" ? 1 : Number.isFinite(p) ? p : 0;
    const raw = s.progress?.message ?? s.message ?? "";
    const msg = raw === s.status ? "" : raw;
    const pct = Number.isFinite(p) && !DONE.has(s.status) ? ` ${Math.round(100 * p)} %` : "";
    const left = DONE.has(s.status) ? "" : this.remaining(p);
    $("solve-status").textContent = `solve ${s.id}: ${s.status}${pct}${left}${msg ? ` — ${msg}` : ""}${s.error ? ` — ${s.error}` : ""}`;
    this.renderControls();
    if (s.status === "done" && s.result && this.rendered !== s.id) this.renderResult(s.result, s);
  }

  renderResult(r, s) {
    this.rendered = s.id;
    $("results").hidden = false;
    $("results").dataset.solveId = String(s.id);
    $("res-title").textContent = `Solve ${s.id}${s.finished_at ? ` · ${when(s.finished_at)}` : ""}`;
    const verdict = r.quality?.verdict ?? derivedVerdict(r);
    const v = $("res-verdict");
    v.dataset.verdict = verdict;
    v.textContent = verdict === "ok" ? "Verdict: OK" : `Verdict: ${verdict.toUpperCase()} — not valid as a calibration`;
    const reasons = $("res-reasons");
    reasons.replaceChildren();
    for (const text of r.quality?.reasons ?? derivedReasons(r)) {
      const li = document.createElement("li");
      li.textContent = text;
      reasons.append(li);
    }
    const chi = Number.isFinite(r.chi2_dof) ? r.chi2_dof.toFixed(2) : "—";
    $("res-summary").textContent =
      `${r.converged ? "Converged" : "NOT converged"} in ${r.iterations} iteration(s) · χ²/dof ${chi}` +
      (r.mode ? ` · ${r.mode}` : "") + (r.velocity_only ? " · velocity only" : "") +
      (r.noise?.used ? ` · noise model: ${r.noise.used}` : "");
    this.renderQuality(r);
    $("result-link").href = `/api/solves/${s.id}/result.json`;
    $("result-link").setAttribute("download", `solve-${s.id}-result.json`);
    this.certs.show(s);

    // Observability: one sentence, the combinations behind a disclosure.
    const unobs = r.unobservable ?? [];
    const nd = parameterRows(r).filter((row) => row.determined === false).length;
    $("res-obs").hidden = !unobs.length && !nd;
    $("res-obs-sentence").textContent = unobs.length || nd
      ? `${unobs.length} combination(s) of parameters cannot be separated by these datasets${nd ? `; ${nd} parameter(s) not determined (kept at the initial value)` : ""}. Add datasets on other plates to determine them.`
      : "";
    const list = $("res-obs-list");
    list.replaceChildren();
    for (const n of unobs) {
      const li = document.createElement("li");
      li.textContent = n;
      list.append(li);
    }

    const body = document.querySelector("#params-table tbody");
    body.replaceChildren();
    let group = null;
    for (const row of parameterRows(r)) {
      if (row.group !== group) {
        group = row.group;
        const g = GROUPS[group];
        const tr = document.createElement("tr");
        tr.className = "group";
        const cell = td(`${g?.label ?? group} [${g?.unit ?? row.unit}]`);
        cell.colSpan = 6;
        tr.append(cell);
        body.append(tr);
      }
      const tr = document.createElement("tr");
      const nd2 = row.determined === false;
      if (nd2) tr.dataset.determined = "false";
      tr.append(td(row.words, "name"), td(fmt(row.initial)), td(fmt(row.estimate)), td(nd2 ? "—" : fmt(row.correction)),
        td(nd2 ? "not determined" : fmt(row.sigma, 2)), td(nd2 ? "not determined" : fmt(row.sigma == null ? null : 2 * row.sigma, 2)));
      body.append(tr);
    }
    this.renderPlots(r, s);
  }

  // Outliers, measured noise, estimated plates, gravity and uncertainty notes, when the result
  // carries them (benchd-result/1 trust fields; older results lack them).
  renderQuality(r) {
    const out = [];
    for (const o of r.outliers ?? []) {
      out.push(`Outlier ${stripCsv(o.file)} (plate ${o.plate}): statistic ${fmt(o.statistic, 3)}, p = ${fmt(o.p_value, 2)}, ${o.excluded ? "excluded from the fit" : "kept"}${o.cause ? ` — ${o.cause}` : ""}`);
    }
    const n = r.noise;
    if (n?.measured) {
      const v = (a) => (a ?? []).map((x) => fmt(x, 3)).join(", ");
      out.push(`Noise measured on the rests: angle random walk ${v(n.measured.arw_deg_per_sqrt_h)} °/√h, velocity random walk ${v(n.measured.vrw_m_per_s_per_sqrt_h)} m/s/√h; the fit used the ${n.used} model`);
    }
    for (const w of n?.warnings ?? []) out.push(`Noise: ${w}`);
    for (const [plate, pe] of Object.entries(r.plates_estimated ?? {})) {
      const off = (pe.offset_arcsec ?? []).map((x) => fmt(x, 3)).join(", ");
      out.push(`Plate ${plate}: estimated offset roll, pitch, yaw ${off}″${pe.warning ? ` — ${pe.warning}` : ""}`);
    }
    const g = r.gravity;
    if (g && Number.isFinite(g.value_m_s2)) {
      out.push(`Gravity ${g.value_m_s2.toFixed(5)} m/s² (${g.source === "surveyed" ? "surveyed" : "normal gravity, not surveyed"}, σ ${g.sigma_mgal} mGal)`);
    }
    for (const t of r.uncertainty_notes ?? []) out.push(t);
    const th = r.thermal;
    if (th?.coefficients) {
      for (const [k, block] of Object.entries(th.coefficients)) {
        const rows = Object.values(block);
        const det = rows.filter((c) => c.determined).length;
        out.push(`Temperature coefficients ${k} (T0 = ${fmt(th.reference_temp_c, 4)} °C, datasets spanning ${fmt(th.span_c, 3)} °C): ${det} of ${rows.length} determined — listed in the result file, the export and the certificate; the table above is the calibration at T0`);
      }
    }
    const ul = $("res-quality");
    ul.replaceChildren();
    for (const text of out) {
      const li = document.createElement("li");
      li.textContent = text;
      ul.append(li);
    }
  }

  renderPlots(r, s) {
    const conv = $("conv-plots");
    conv.replaceChildren();
    for (const g of historyByGroup(r.history)) {
      const box = document.createElement("div");
      box.className = "card";
      const plot = document.createElement("div");
      plot.className = "plot conv";
      box.append(plot);
      conv.append(box);
      const x = g.series[0].map((_, k) => k);
      lineChart(plot, x, g.series.map((values, i) => ({ label: g.names[i], values })), {
        title: `${g.label} [${g.unit}]`,
        xLabel: "iteration",
        yLabel: g.unit,
        height: 180,
      });
    }

    const before = r.residuals?.before ?? [];
    const after = r.residuals?.after ?? [];
    const labels = before.map((b) => stripCsv(b.file));
    const pick = (list, key, k) => norm(list[k]?.[key]);
    if (labels.length) {
      pairedBars($("plot-res-att"), labels, labels.map((_, k) => pick(before, "attitude_arcsec", k)), labels.map((_, k) => pick(after, "attitude_arcsec", k)), { yLabel: "arcsec (log)", log: true });
      pairedBars($("plot-res-vel"), labels, labels.map((_, k) => 1000 * pick(before, "velocity_m_s", k)), labels.map((_, k) => 1000 * pick(after, "velocity_m_s", k)), { yLabel: "mm/s (log)", log: true });
    }

    // Validation run (Fig 10-11): {dataset, t: [...], series: {name: [m/s ...]}} when present.
    const v = r.validation;
    const block = $("validation-block");
    block.hidden = !(v && Array.isArray(v.t));
    if (!block.hidden) {
      const used = (s.inputs ?? []).map((i) => stripCsv(i.file ?? dsName(i.id)));
      const name = stripCsv(v.dataset ?? "");
      const inSample = !name || used.includes(name) || (r.residuals?.before ?? []).some((b) => stripCsv(b.file) === name);
      $("validation-title").textContent = inSample
        ? `Validation: velocity error on ${name || "the longest dataset"} — in-sample (this dataset was used in the fit, so it is not an independent check)`
        : `Validation: velocity error on ${name}, a dataset not used in the fit`;
      const series = Object.entries(v.series ?? {}).map(([label, values]) => ({ label: `${label} calibration`, values }));
      lineChart($("plot-validation"), v.t, series, { xLabel: "t [s]", yLabel: "|δv| [m/s]", height: 220 });
    }
  }
}

// Results written before verdicts existed: derived as benchd/names.py verdict_of does.
export function derivedVerdict(r) {
  if ((r.unobservable ?? []).length) return "not determined";
  if (r.converged === false) return "suspect";
  return "ok";
}

function derivedReasons(r) {
  const out = [];
  if (r.converged === false) out.push(r.message || "the solve did not converge");
  const n = (r.unobservable ?? []).length;
  if (n) out.push(`${n} parameter combination(s) are not observable from these datasets`);
  return out;
}
