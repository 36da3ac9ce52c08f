// Charts, all drawn by uPlot (loaded as the global `uPlot` from web/node_modules).
//
// LiveTraces keeps the last `windowS` seconds of three traces and redraws at most once per
// animation frame, however fast events arrive, so the page never falls behind the stream.

import { tickLabels } from "./params.js";

const COLORS = ["#d62728", "#2a9d3a", "#1f5fbf", "#9467bd", "#ff7f0e", "#17becf"];

// A y range that never collapses (a trace at rest spans micro-units: pad it so the axis
// shows several labelled ticks, not a single "0").
function paddedRange(u, min, max) {
  if (!Number.isFinite(min) || !Number.isFinite(max)) return [-1, 1];
  const pad = Math.max((max - min) * 0.15, Math.abs(max + min) * 0.02, 1e-6);
  return [min - pad, max + pad];
}

// Tick increments from 1e-9 to 1e9 (uPlot's defaults stop short of the micro-units at rest).
const INCRS = [];
for (let k = -9; k <= 9; k++) for (const m of [1, 2, 2.5, 5]) INCRS.push(Number((m * 10 ** k).toPrecision(3)));
// uPlot picks the increment from the label spacing alone, which can leave one multiple of it
// inside a narrow range (a lone "0" on a 170 px gyro plot at rest spanning +-0.004 deg/s,
// incr 0.005): then step down the increments until two labels fit.
function ySplits(u, axisIdx, min, max, incr) {
  let i = INCRS.findIndex((v) => v >= incr * (1 - 1e-9));
  if (i < 0) i = INCRS.length - 1;
  let out = [];
  for (; i >= 0; i--) {
    const step = INCRS[i];
    out = [];
    for (let k = Math.ceil(min / step - 1e-9); k * step <= max + step * 1e-9; k++) {
      out.push(Number((k * step).toPrecision(12)) || 0); // no -0
    }
    if (out.length >= 2) break;
  }
  return out;
}
const Y_AXIS = { incrs: INCRS, space: 24, splits: ySplits };

function widthOf(el) {
  return Math.max(240, Math.floor(el.clientWidth || el.parentElement?.clientWidth || 320));
}

// Keeps a chart as wide as its box (laptop and tablet, portrait and landscape).
function autoSize(plot, el, height) {
  const ro = new ResizeObserver(() => plot.setSize({ width: widthOf(el), height }));
  ro.observe(el);
  return ro;
}

export class LiveTraces {
  constructor(el, names, { windowS = 20, height = 170 } = {}) {
    this.windowS = windowS;
    this.t = [];
    this.y = names.map(() => []);
    this.pending = false;
    this.updates = 0; // redraws done
    this.lastPlottedT = null;
    this.lastReceivedT = null;
    this.pushed = 0; // points received
    this.drawn = 0; // points received when the last redraw happened
    const opts = {
      width: widthOf(el),
      height,
      scales: { x: { time: false }, y: { range: paddedRange } },
      legend: { live: false },
      cursor: { show: false },
      series: [{ label: "t [s]" }, ...names.map((n, i) => ({ label: n, stroke: COLORS[i], width: 1.5, points: { show: false } }))],
      axes: [{ label: "device time [s]", size: 40 }, { size: 70, values: tickLabels, ...Y_AXIS }],
    };
    this.plot = new window.uPlot(opts, [this.t, ...this.y], el);
    autoSize(this.plot, el, height);
  }

  // t: device times [s]; rows: [[a, b, c], ...] in display units.
  push(t, rows) {
    for (let k = 0; k < t.length; k++) {
      if (this.lastReceivedT != null && t[k] < this.lastReceivedT) this.clear(); // device restarted
      this.t.push(t[k]);
      for (let i = 0; i < this.y.length; i++) this.y[i].push(rows[k][i]);
      this.lastReceivedT = t[k];
    }
    this.pushed += t.length;
    if (!this.pending) {
      this.pending = true;
      requestAnimationFrame(() => this.draw());
    }
  }

  clear() {
    this.t.length = 0;
    this.y.forEach((s) => (s.length = 0));
    this.lastReceivedT = null;
  }

  draw() {
    this.pending = false;
    const n = this.t.length;
    if (!n) return;
    const cut = this.t[n - 1] - this.windowS;
    let k = 0;
    while (k < n && this.t[k] < cut) k++;
    if (k) {
      this.t.splice(0, k);
      this.y.forEach((s) => s.splice(0, k));
    }
    this.plot.setData([this.t, ...this.y]);
    this.updates++;
    this.drawn = this.pushed;
    this.lastPlottedT = this.t[this.t.length - 1];
  }
}

// A static line chart: x values and several named series.
export function lineChart(el, x, series, { xLabel = "", yLabel = "", height = 200, title = "" } = {}) {
  el.replaceChildren();
  const plot = new window.uPlot(
    {
      title,
      width: widthOf(el),
      height,
      scales: { x: { time: false }, y: { range: paddedRange } },
      legend: { live: false },
      series: [{ label: xLabel }, ...series.map((s, i) => ({ label: s.label, stroke: COLORS[i % COLORS.length], width: 1.5 }))],
      axes: [{ label: xLabel, size: 40 }, { label: yLabel, size: 80, values: tickLabels, ...Y_AXIS }],
    },
    [x, ...series.map((s) => s.values)],
    el,
  );
  autoSize(plot, el, height);
  return plot;
}

// Paired bars (before / after) per dataset index; `log` draws a log10 axis so "after" bars
// a thousand times smaller than "before" stay visible.
export function pairedBars(el, labels, before, after, { yLabel = "", height = 220, log = false } = {}) {
  el.replaceChildren();
  const x = labels.map((_, i) => i + 1);
  const bars = window.uPlot.paths.bars;
  const pos = (v) => (Number.isFinite(v) && v > 0 ? v : null);
  if (log) {
    before = before.map(pos);
    after = after.map(pos);
  }
  const base = log ? { fillTo: (u) => u.scales.y.min } : {};
  const plot = new window.uPlot(
    {
      width: widthOf(el),
      height,
      scales: { x: { time: false, range: [0.5, labels.length + 0.5] }, ...(log ? { y: { distr: 3 } } : {}) },
      legend: { live: false },
      series: [
        { label: "dataset" },
        { label: "before", stroke: "#b5651d", fill: "#e8a86a", paths: bars({ size: [0.4, 40], align: -1 }), points: { show: false }, ...base },
        { label: "after", stroke: "#1f5fbf", fill: "#7fa8e8", paths: bars({ size: [0.4, 40], align: 1 }), points: { show: false }, ...base },
      ],
      axes: [
        { label: "dataset", size: 60, incrs: [1, 2, 5, 10], values: (u, splits) => splits.map((v) => labels[v - 1] ?? ""), rotate: -60 },
        { label: yLabel, size: 80, values: tickLabels },
      ],
    },
    [x, before, after],
    el,
  );
  autoSize(plot, el, height);
  return plot;
}
