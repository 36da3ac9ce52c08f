// Noise report of a static run: the log-log Allan deviation plot (per axis, with the fitted
// IEEE 952 curve), the fitted terms with their intervals, the warnings, and the JSON / Kalibr
// YAML downloads.  Opened by the route #/noise/{dataset id}; `showNoise(id)` for other pages.
//
// Self-contained: the panel is created on first use (before the page's first section), so the
// rest of the page needs only `import "./noise.js"`.

import { getJSON } from "./api.js";

const COLORS = ["#c0392b", "#27ae60", "#1f5fbf"];
const AXES = ["x", "y", "z"];
const TERMS = {
  gyro: [
    ["arw_deg_per_sqrt_h", "ARW", "°/√h"],
    ["bias_instability_deg_per_h", "bias instability", "°/h"],
    ["rate_random_walk_deg_per_h_per_sqrt_h", "rate random walk", "°/h/√h"],
  ],
  accel: [
    ["vrw_m_per_s_per_sqrt_h", "VRW", "m/s/√h"],
    ["bias_instability_ug", "bias instability", "µg"],
    ["random_walk_m_per_s2_per_sqrt_s", "random walk", "m/s²/√s"],
  ],
};

function el(tag, attrs = {}, ...children) {
  const e = document.createElement(tag);
  for (const [k, v] of Object.entries(attrs)) e.setAttribute(k, v);
  e.append(...children);
  return e;
}

function panel() {
  let sec = document.getElementById("noise");
  if (sec) return sec;
  sec = el("section", { id: "noise", "aria-labelledby": "noise-h" });
  const first = document.querySelector("main section, body > section");
  if (first) first.parentNode.insertBefore(sec, first);
  else document.body.append(sec);
  return sec;
}

const fmt = (v) => (v == null ? "unresolved" : Number(v).toPrecision(3));

function termsTable(doc, sensor) {
  const head = el("tr", {}, el("th", {}, `${sensor} term`), ...AXES.map((a) => el("th", {}, a)));
  const rows = TERMS[sensor].map(([key, label, unit]) => {
    const cells = doc[sensor][key].map((v, i) => {
      const iv = doc.intervals[key]?.[i];
      const text = v == null ? `unresolved (≤ ${fmt(doc.upper_bounds?.[key]?.[i])})`
        : `${fmt(v)} [${fmt(iv[0])}, ${fmt(iv[1])}]`;
      return el("td", {}, text);
    });
    return el("tr", {}, el("td", {}, `${label} (${unit})`), ...cells);
  });
  return el("table", { class: "noise-terms" }, el("thead", {}, head), el("tbody", {}, ...rows));
}

// Allan deviation of the three axes of one sensor, log-log, with the fitted curves dashed.
function allanPlot(box, doc, sensor) {
  const a = doc.allan;
  const series = [{ label: "τ (s)" }];
  const data = [a.tau_s];
  AXES.forEach((ax, i) => {
    series.push({ label: `${ax}`, stroke: COLORS[i], width: 1.5 });
    data.push(a[sensor][i]);
    series.push({ label: `${ax} fit`, stroke: COLORS[i], width: 1, dash: [4, 4], points: { show: false } });
    data.push(a[`${sensor}_fit`][i]);
  });
  const unit = a.units?.[sensor] ?? "";
  if (!window.uPlot) {
    box.append(el("p", {}, "uPlot not loaded: plot unavailable"));
    return;
  }
  new window.uPlot(
    {
      title: `${sensor} Allan deviation (${unit})`,
      width: Math.max(320, Math.min(720, box.clientWidth || 640)),
      height: 260,
      scales: { x: { time: false, distr: 3 }, y: { distr: 3 } },
      legend: { live: false },
      series,
      axes: [{ label: "τ (s)" },
        { label: unit, size: 80, values: (u, ticks) => ticks.map((v) => (v ? v.toExponential(0) : "")) }],
    },
    data,
    box,
  );
}

export async function showNoise(datasetId) {
  const sec = panel();
  sec.replaceChildren(el("h2", { id: "noise-h" }, `Noise report · dataset ${datasetId}`));
  let doc;
  try {
    doc = await getJSON(`/api/datasets/${datasetId}/noise`);
  } catch (err) {
    sec.append(el("p", { class: "warn", role: "alert" }, String(err.message ?? err)));
    return null;
  }
  sec.append(
    el("p", {}, `${doc.n_samples} samples, ${(doc.duration_s / 3600).toFixed(2)} h at ${doc.sample_rate_hz} Hz; intervals ${Math.round(doc.confidence * 100)} %. `,
      el("a", { href: `/api/datasets/${datasetId}/noise`, download: `ds${datasetId}-noise.json` }, "report.json"), " · ",
      el("a", { href: `/api/datasets/${datasetId}/noise.yaml` }, "Kalibr imu.yaml")),
  );
  for (const sensor of ["gyro", "accel"]) {
    const box = el("div", { class: "noise-plot", "data-sensor": sensor });
    sec.append(box, termsTable(doc, sensor));
    allanPlot(box, doc, sensor);
  }
  if (doc.warnings.length) {
    sec.append(el("ul", { class: "noise-warnings" }, ...doc.warnings.map((w) => el("li", { class: "warn" }, w))));
  }
  return doc;
}

function route() {
  const m = window.location.hash.match(/^#\/noise\/(\d+)/);
  if (m) showNoise(Number(m[1]));
}
window.addEventListener("hashchange", route);
route();
