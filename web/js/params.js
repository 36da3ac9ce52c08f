// The 30 calibration parameters as the solver orders them (solver/model.py, paper Eq 26)
// and their human units (solver/units.py).  Used to read CAL objects and result files when
// the result does not already carry a `parameters` table in human units.

const AXES = ["x", "y", "z"];
const ARCSEC = Math.PI / (180 * 3600);
const DEG_PER_H = Math.PI / 180 / 3600;

export const GROUPS = {
  gyro_scale: { label: "Gyro scale factor", unit: "ppm", si: 1e-6 },
  gyro_misalignment: { label: "Gyro misalignment", unit: "arcsec", si: ARCSEC },
  gyro_bias: { label: "Gyro bias", unit: "deg/h", si: DEG_PER_H },
  gyro_quadratic: { label: "Gyro quadratic", unit: "ppm per rad/s", si: 1e-6 },
  accel_scale: { label: "Accel scale factor", unit: "ppm", si: 1e-6 },
  accel_misalignment: { label: "Accel misalignment", unit: "arcsec", si: ARCSEC },
  accel_bias: { label: "Accel bias", unit: "µg", si: 9.80665e-6 },
  accel_lever_arm: { label: "Accel size effect (lever arm)", unit: "mm", si: 1e-3 },
};
// Labels by sensor and kind, in words (the certificate uses the same, benchd/certificate.py).
GROUPS.gyro_scale.label = "Gyroscopes — scale factor error (S − 1)";
GROUPS.gyro_misalignment.label = "Gyroscopes — misalignment";
GROUPS.gyro_bias.label = "Gyroscopes — bias";
GROUPS.gyro_quadratic.label = "Gyroscopes — quadratic coefficient";
GROUPS.accel_scale.label = "Accelerometers — scale factor error (S − 1)";
GROUPS.accel_misalignment.label = "Accelerometers — misalignment";
GROUPS.accel_bias.label = "Accelerometers — bias";
GROUPS.accel_lever_arm.label = "Accelerometers — size effect (lever arm)";
const GROUP_ORDER = Object.keys(GROUPS);
const UNIT_WORDS = { ug: "µg", "deg/h": "°/h" };

// "gyro.misalignment.xy" -> "x axis, y input"; "gyro.bias.z" -> "z axis".
export function paramWords(name) {
  const tail = String(name).split(".").at(-1);
  return tail.length === 2 ? `${tail[0]} axis, ${tail[1]} input` : `${tail} axis`;
}

// [{name, group, triad, key, row, col}] in vector order.
export const PARAMS = (() => {
  const out = [];
  for (const [triad, last] of [["gyro", "quadratic"], ["accel", "lever_arm"]]) {
    AXES.forEach((ai, i) => {
      AXES.forEach((aj, j) => {
        if (i === j) out.push({ name: `${triad}.scale.${ai}`, group: `${triad}_scale`, triad, key: "scale", i });
        else out.push({ name: `${triad}.misalignment.${ai}${aj}`, group: `${triad}_misalignment`, triad, key: "misalignment", mis: ai + aj });
      });
      out.push({ name: `${triad}.bias.${ai}`, group: `${triad}_bias`, triad, key: "bias", i });
      out.push({ name: `${triad}.${last}.${ai}`, group: `${triad}_${last}`, triad, key: last, i });
    });
  }
  return out;
})();

export function nominalCal() {
  const mis = { xy: 0, xz: 0, yx: 0, yz: 0, zx: 0, zy: 0 };
  return {
    gyro: { scale: [1, 1, 1], misalignment: { ...mis }, bias: [0, 0, 0], quadratic: [0, 0, 0] },
    accel: { scale: [1, 1, 1], misalignment: { ...mis }, bias: [0, 0, 0], lever_arm: [0, 0, 0] },
  };
}

// Checks the shape of a CAL object, naming the first bad field.
export function checkCal(cal, where = "calibration") {
  if (!cal || typeof cal !== "object") throw new Error(`${where}: expected an object with gyro and accel`);
  for (const [triad, last] of [["gyro", "quadratic"], ["accel", "lever_arm"]]) {
    const t = cal[triad];
    if (!t || typeof t !== "object") throw new Error(`${where}.${triad}: missing`);
    for (const k of ["scale", "bias", last]) {
      if (!Array.isArray(t[k]) || t[k].length !== 3 || !t[k].every(Number.isFinite)) {
        throw new Error(`${where}.${triad}.${k}: expected 3 numbers`);
      }
    }
    const m = t.misalignment;
    for (const k of ["xy", "xz", "yx", "yz", "zx", "zy"]) {
      if (!m || !Number.isFinite(m[k])) throw new Error(`${where}.${triad}.misalignment.${k}: expected a number`);
    }
  }
  return cal;
}

// SI vector of a CAL object, vector order.
export function calVector(cal) {
  return PARAMS.map((p) => {
    const t = cal[p.triad];
    const v = p.key === "misalignment" ? t.misalignment[p.mis] : t[p.key][p.i];
    return v == null ? NaN : v;
  });
}

// Human value of parameter p from an SI value; scale factors as (S - 1) unless a sigma.
export function human(p, si, isSigma = false) {
  const v = p.key === "scale" && !isSigma ? si - 1 : si;
  return v / GROUPS[p.group].si;
}

// Rows {name, group, unit, initial, estimate, correction, sigma} in human units, from the
// result's own `parameters` table when present, else computed from its CAL objects.
// Rows come grouped by sensor and kind; `determined: false` rows (sigma null) are kept at
// their initial value and have no uncertainty.
export function parameterRows(result) {
  return rawRows(result)
    .map((r) => ({
      ...r,
      words: paramWords(r.name),
      unit: UNIT_WORDS[r.unit] ?? r.unit,
      determined: r.determined !== false && r.sigma != null,
    }))
    .sort((a, b) => GROUP_ORDER.indexOf(a.group) - GROUP_ORDER.indexOf(b.group));
}

function rawRows(result) {
  let params = result.parameters;
  if (params && !Array.isArray(params) && typeof params === "object") {
    params = Object.entries(params).map(([name, v]) => ({ name, ...v }));
  }
  if (Array.isArray(params) && params.length) {
    // The model's 30; extra entries (e.g. temperature coefficients "NAME.k1") are not rows
    // of this table (the result's `thermal` has them).
    return params.flatMap((r) => {
      const p = PARAMS.find((q) => q.name === r.name);
      return p ? [{ group: p.group, ...r }] : [];
    });
  }
  const est = calVector(result.calibration);
  const ini = result.initial_calibration ? calVector(result.initial_calibration) : null;
  const sig = result.sigma ? calVector(result.sigma) : null;
  return PARAMS.map((p, k) => ({
    name: p.name,
    group: p.group,
    unit: GROUPS[p.group].unit,
    initial: ini ? human(p, ini[k]) : null,
    estimate: human(p, est[k]),
    correction: ini ? (est[k] - ini[k]) / GROUPS[p.group].si : null,
    sigma: sig && Number.isFinite(sig[k]) ? human(p, sig[k], true) : null,
  }));
}

// Per group: {group, label, unit, names, series: [[values per iteration] per parameter]}.
export function historyByGroup(history) {
  if (!history || !Array.isArray(history.values) || !history.values.length) return [];
  const names = history.names || PARAMS.map((p) => p.name);
  const out = new Map();
  names.forEach((name, k) => {
    const p = PARAMS.find((q) => q.name === name);
    if (!p) return;
    if (!out.has(p.group)) out.set(p.group, { group: p.group, ...GROUPS[p.group], names: [], series: [] });
    const g = out.get(p.group);
    g.names.push(name.split(".").slice(-1)[0]);
    g.series.push(history.values.map((row) => human(p, row[k])));
  });
  return [...out.values()];
}

// Significant digits, not fixed decimals: 1234.5678 -> "1235", 0.012345 -> "0.0123".
export function fmt(x, digits = 4) {
  if (x == null || !Number.isFinite(x)) return "—";
  if (x === 0) return "0";
  const a = Math.abs(x);
  if (a >= 1e6 || a < 1e-4) return x.toExponential(2);
  const decimals = Math.max(0, digits - 1 - Math.floor(Math.log10(a)));
  return x.toFixed(Math.min(decimals, 6));
}

// Axis tick labels that stay distinct for small values (not a single "0").
export function tickLabels(u, splits) {
  const span = Math.max(...splits.filter(Number.isFinite).map(Math.abs)) || 1;
  return splits.map((v) => {
    if (v == null || !Number.isFinite(v)) return "";
    if (v === 0) return "0";
    if (span < 1e-3 || span >= 1e6) return v.toExponential(1);
    return String(Number(v.toPrecision(3)));
  });
}
