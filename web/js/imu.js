// An IMU's calibration history: every issued calibration of that serial, each parameter's
// value ± 1σ over time (drift, one small uPlot per parameter), and the comparison of two
// calibrations (GET /api/compare) with the changes beyond 3σ in words.  Opened by the
// route #/imu/{serial}; #/imus (and the History section's card) lists the IMUs.
//
// Self-contained like noise.js: the panel is created on first use, so app.js needs only
// `import "./imu.js"`.

import { getJSON } from "./api.js";
import { el } from "./dom.js";

const enc = encodeURIComponent;

function panel() {
  let sec = document.getElementById("imu");
  if (sec) return sec;
  sec = el("section", { id: "imu", "aria-labelledby": "imu-h" });
  const first = document.querySelector("main section, body > section");
  if (first) first.parentNode.insertBefore(sec, first);
  else document.body.append(sec);
  return sec;
}

const when = (t) => (t == null ? "—" : new Date(t * 1000).toISOString().slice(0, 16).replace("T", " "));
const num = (v) => (v == null ? "—" : Number(v).toPrecision(4));

// value, value + σ, value − σ of one parameter over the calibrations (null where undetermined)
function series(cals, name) {
  const x = [], v = [], hi = [], lo = [];
  for (const c of cals) {
    const p = c.parameters.find((q) => q.name === name);
    x.push(c.issued_at);
    const ok = p && p.determined !== false && p.estimate != null && p.sigma != null;
    v.push(p && p.estimate != null ? p.estimate : null);
    hi.push(ok ? p.estimate + p.sigma : null);
    lo.push(ok ? p.estimate - p.sigma : null);
  }
  return [x, v, hi, lo];
}

function driftPlot(box, cals, name, unit) {
  if (!window.uPlot) {
    box.append(el("p", { text: "uPlot not loaded: plot unavailable" }));
    return;
  }
  const data = series(cals, name);
  const single = cals.length < 2; // one point: a visible marker, the range padded
  new window.uPlot(
    {
      title: `${name} [${unit}]`,
      width: Math.max(220, Math.min(340, box.clientWidth || 300)),
      height: 150,
      scales: {
        x: { time: true, range: single ? (u, a, b) => [a - 86400 * 30, b + 86400 * 30] : undefined },
      },
      legend: { show: false },
      cursor: { show: false },
      series: [
        {},
        { label: "value", stroke: "#1f5fbf", width: 2, points: { show: true, size: 6 } },
        { label: "+1σ", stroke: "#1f5fbf", width: 1, dash: [4, 4], points: { show: false } },
        { label: "−1σ", stroke: "#1f5fbf", width: 1, dash: [4, 4], points: { show: false } },
      ],
      bands: [{ series: [2, 3], fill: "rgba(31,95,191,0.12)" }],
      axes: [{ size: 30 }, { size: 60 }],
    },
    data,
    box,
  );
}

function calTable(doc) {
  const rows = doc.calibrations.map((c) => el("tr", {},
    el("td", {}, el("a", { href: `#/certificate/${c.id}` }, c.number)),
    el("td", { text: when(c.issued_at) }),
    el("td", { text: c.issued_by ?? "—" }),
    el("td", { text: c.status }),
    el("td", { text: c.valid ? c.verdict : `NOT VALID (${c.verdict})` }),
    el("td", {}, el("a", { href: `#/solve/${c.solve_id}` }, `solve ${c.solve_id}`))));
  return el("table", { class: "data", id: "imu-cals" },
    el("caption", { text: "Issued calibrations, oldest first" }),
    el("thead", {}, el("tr", {}, ...["Certificate", "Issued (UTC)", "By", "Status", "Verdict", "Solve"].map((h) => el("th", { text: h })))),
    el("tbody", {}, ...rows));
}

async function showCompare(box, a, b) {
  box.replaceChildren(el("p", { class: "small", text: "comparing…" }));
  let cmp;
  try {
    cmp = await getJSON(`/api/compare?a=${a}&b=${b}`);
  } catch (err) {
    box.replaceChildren(el("p", { class: "warn", role: "alert", text: String(err.message ?? err) }));
    return;
  }
  const flagged = cmp.flagged.length
    ? el("ul", { class: "warnings", id: "imu-flagged" }, ...cmp.flagged.map((w) => el("li", { class: "warn", text: w })))
    : el("p", { id: "imu-flagged", text: `No parameter moved beyond ${cmp.flag_sigma}σ since ${cmp.since}.` });
  const rows = cmp.changes.map((c) => el("tr", { class: c.flagged ? "flagged" : "" },
    el("td", { text: c.name }), el("td", { text: c.unit }),
    ...(c.change == null
      ? [el("td", { colspan: "4", text: c.words.split(": ").slice(1).join(": ") })]
      : [el("td", { text: num(c.change) }), el("td", { text: num(c.sigma_joint) }),
        el("td", { text: Number(c.z).toFixed(1) }), el("td", { text: c.flagged ? "beyond 3σ" : "" })])));
  box.replaceChildren(
    el("h3", { text: `Changes ${cmp.since} → ${cmp.until} (solve ${a} → solve ${b})` }),
    flagged,
    el("table", { class: "data params", id: "imu-compare" },
      el("thead", {}, el("tr", {}, ...["Parameter", "Unit", "Change", "Joint σ", "z", ""].map((h) => el("th", { text: h })))),
      el("tbody", {}, ...rows)));
}

function comparePicker(doc, box) {
  const opts = (sel) => doc.calibrations.forEach((c) =>
    sel.append(el("option", { value: String(c.solve_id) }, `${c.number} (${c.day})`)));
  const a = el("select", { id: "imu-a", "aria-label": "Earlier calibration" });
  const b = el("select", { id: "imu-b", "aria-label": "Later calibration" });
  opts(a);
  opts(b);
  const n = doc.calibrations.length;
  a.selectedIndex = Math.max(0, n - 2);
  b.selectedIndex = n - 1;
  const go = el("button", { type: "button", id: "imu-compare-btn", text: "Compare" });
  go.addEventListener("click", () => showCompare(box, a.value, b.value));
  return { row: el("div", { class: "row" }, el("label", { text: "Compare" }), a, el("span", { text: "with" }), b, go), a, b };
}

export async function showImu(serial) {
  const sec = panel();
  sec.replaceChildren(el("h2", { id: "imu-h", text: `IMU ${serial}` }));
  let doc;
  try {
    doc = await getJSON(`/api/imus/${enc(serial)}/calibrations`);
  } catch (err) {
    sec.append(el("p", { class: "warn", role: "alert", text: String(err.message ?? err) }));
    return null;
  }
  const n = doc.calibrations.length;
  sec.querySelector("h2").textContent = `IMU ${doc.serial} · ${doc.model} · ${n} issued calibration${n === 1 ? "" : "s"}`;
  if (!n) {
    sec.append(el("p", { text: "No calibration of this IMU has been issued yet." }));
    return doc;
  }
  sec.append(el("div", { class: "card scroll" }, calTable(doc)));
  const cmpBox = el("div", { class: "card", id: "imu-compare-box" });
  if (n >= 2) {
    const picker = comparePicker(doc, cmpBox);
    sec.append(el("div", { class: "card" }, picker.row), cmpBox);
    showCompare(cmpBox, picker.a.value, picker.b.value);
  }
  sec.append(el("h3", { text: "Each parameter over time: value ± 1σ" }));
  const grid = el("div", { class: "plot-grid", id: "imu-drift" });
  sec.append(grid);
  for (const p of doc.calibrations[n - 1].parameters) {
    const box = el("div", { class: "card drift-plot", "data-param": p.name });
    grid.append(box);
    driftPlot(box, doc.calibrations, p.name, p.unit ?? "");
  }
  return doc;
}

// The IMUs, as links: on the History section (a card) and at #/imus.
export async function listImus(target) {
  let imus;
  try {
    imus = await getJSON("/api/imus");
  } catch (err) {
    target.replaceChildren(el("p", { class: "warn", text: `IMUs: ${err.message ?? err}` }));
    return;
  }
  const rows = imus.map((m) => el("tr", {},
    el("td", {}, el("a", { href: `#/imu/${enc(m.serial)}` }, m.serial)),
    el("td", { text: m.model }), el("td", { text: String(m.campaigns) }),
    el("td", { text: String(m.calibrations) }), el("td", { text: when(m.last_issued_at) })));
  target.replaceChildren(el("table", { class: "data", id: "imu-list" },
    el("caption", { text: "IMUs and their calibration history" }),
    el("thead", {}, el("tr", {}, ...["Serial", "Model", "Campaigns", "Issued calibrations", "Last issued (UTC)"].map((h) => el("th", { text: h })))),
    el("tbody", {}, ...rows)));
}

function historyCard() {
  const hist = document.getElementById("history");
  if (!hist) return;
  let card = document.getElementById("imu-list-card");
  if (!card) {
    card = el("div", { class: "card scroll", id: "imu-list-card" });
    hist.append(card);
  }
  listImus(card);
}

function route() {
  const m = window.location.hash.match(/^#\/imu\/(.+)$/);
  if (m) showImu(decodeURIComponent(m[1]));
  else if (window.location.hash === "#/imus") {
    const sec = panel();
    const box = el("div", { class: "card scroll" });
    sec.replaceChildren(el("h2", { id: "imu-h", text: "IMUs" }), box);
    listImus(box);
  }
}
window.addEventListener("hashchange", route);
route();
historyCard();
