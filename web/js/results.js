// Solve and results: start, progress, cancel; the parameter table in human units with 1σ;
// observability warnings; convergence per group (paper Fig 7-9); end residuals before and
// after (Fig 3-6); validation velocity error (Fig 10-11) when the result carries it.

import { formatDetail, getJSON, postJSON } from "./api.js";
import { fmt, historyByGroup, parameterRows } from "./params.js";
import { lineChart, pairedBars } from "./plots.js";

const $ = (id) => document.getElementById(id);
const DONE = new Set(["done", "failed", "cancelled"]);

function norm(v) {
  return Array.isArray(v) ? Math.hypot(...v) : NaN;
}

export class Solves {
  constructor(store, ui) {
    this.store = store;
    this.ui = ui;
    this.solve = null;
    this.timer = null;
    $("solve-form").addEventListener("submit", (ev) => {
      ev.preventDefault();
      this.start();
    });
    $("solve-cancel").addEventListener("click", () => this.cancel());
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
      this.solve = await postJSON(`/api/campaigns/${c.id}/solves`, body);
      $("results").hidden = true;
      this.show();
      this.poll();
    } catch (err) {
      this.ui.error(`solve: ${formatDetail(err.detail) || err.message}`);
    }
  }

  async cancel() {
    if (!this.solve) return;
    try {
      this.solve = await postJSON(`/api/solves/${this.solve.id}/cancel`, {});
      this.show();
    } catch (err) {
      this.ui.error(`cancel: ${formatDetail(err.detail) || err.message}`);
    }
  }

  // SSE "solve" events move the bar at once; polling is the fallback and fetches the result.
  onEvent(d) {
    if (!this.solve || (d.id ?? d.solve_id) !== this.solve.id) return;
    this.solve = { ...this.solve, ...d };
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
    };
    this.timer = setTimeout(tick, 300);
  }

  show() {
    const s = this.solve;
    const p = Number(s.progress?.fraction ?? s.progress ?? 0);
    $("solve-progress").value = s.status === "done" ? 1 : Number.isFinite(p) ? p : 0;
    const msg = s.progress?.message ?? s.message ?? "";
    $("solve-status").textContent = `solve ${s.id}: ${s.status}${msg ? ` — ${msg}` : ""}${s.error ? ` — ${s.error}` : ""}`;
    this.renderControls();
    if (s.status === "done" && s.result) this.renderResult(s.result, s.id);
  }

  renderResult(r, solveId) {
    $("results").hidden = false;
    const chi = Number.isFinite(r.chi2_dof) ? r.chi2_dof.toFixed(2) : "—";
    $("res-summary").textContent =
      `${r.converged ? "Converged" : "NOT converged"} in ${r.iterations} iteration(s) · χ²/dof ${chi}` +
      (r.mode ? ` · ${r.mode}` : "") + (r.velocity_only ? " · velocity only" : "");
    $("cert-link").href = `/api/solves/${solveId}/certificate.html`;

    const warn = $("res-warnings");
    warn.replaceChildren();
    const notes = [...(r.unobservable ?? [])];
    if (!r.converged) notes.unshift(r.message || "The solve did not converge: do not use this calibration.");
    for (const n of notes) {
      const li = document.createElement("li");
      li.textContent = n;
      warn.append(li);
    }

    const body = document.querySelector("#params-table tbody");
    body.replaceChildren();
    for (const row of parameterRows(r)) {
      const tr = document.createElement("tr");
      for (const [v, cls] of [[row.name, "name"], [row.unit, ""], [fmt(row.initial)], [fmt(row.estimate)], [fmt(row.correction)], [fmt(row.sigma)]]) {
        const td = document.createElement("td");
        td.textContent = v;
        if (cls) td.className = cls;
        tr.append(td);
      }
      body.append(tr);
    }
    this.renderPlots(r);
  }

  renderPlots(r) {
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
        title: g.label,
        xLabel: "iteration",
        yLabel: g.unit,
        height: 180,
      });
    }

    const before = r.residuals?.before ?? [];
    const after = r.residuals?.after ?? [];
    const labels = before.map((b) => b.file);
    const pick = (list, key, k) => norm(list[k]?.[key]);
    if (labels.length) {
      pairedBars($("plot-res-att"), labels, labels.map((_, k) => pick(before, "attitude_arcsec", k)), labels.map((_, k) => pick(after, "attitude_arcsec", k)), { yLabel: "arcsec" });
      pairedBars($("plot-res-vel"), labels, labels.map((_, k) => 1000 * pick(before, "velocity_m_s", k)), labels.map((_, k) => 1000 * pick(after, "velocity_m_s", k)), { yLabel: "mm/s" });
    }

    // Validation run (Fig 10-11): {t: [...], series: {name: [m/s ...]}} when present.
    const v = r.validation;
    const block = $("validation-block");
    block.hidden = !(v && Array.isArray(v.t));
    if (!block.hidden) {
      const series = Object.entries(v.series ?? {}).map(([label, values]) => ({ label, values }));
      lineChart($("plot-validation"), v.t, series, { xLabel: "t [s]", yLabel: "|δv| [m/s]", height: 220 });
    }
  }
}
