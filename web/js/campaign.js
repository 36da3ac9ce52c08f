// Campaign setup (IMU, site, plates, initial calibration, noise), import/export of a campaign
// directory as a zip, and the datasets table.

import { formatDetail, getJSON, postFile, postJSON } from "./api.js";
import { checkCal, nominalCal } from "./params.js";

const $ = (id) => document.getElementById(id);

// Three poses that make every parameter observable: level, on its side (roll 90°), on its
// nose (pitch 90°); the names and poses of the standard plan (solver/plans.py).
const DEFAULT_PLATES = [
  ["level", 0, 0, 0],
  ["side", 90, 0, 0],
  ["nose", 0, 90, 0],
];

function el(tag, attrs = {}, ...kids) {
  const e = document.createElement(tag);
  for (const [k, v] of Object.entries(attrs)) {
    if (k === "text") e.textContent = v;
    else e.setAttribute(k, v);
  }
  e.append(...kids);
  return e;
}

export class Campaigns {
  constructor(store, ui) {
    this.store = store;
    this.ui = ui; // {error(msg), info(msg), onCampaign()}
    this.calFromFile = null;
    DEFAULT_PLATES.forEach((p) => this.addPlateRow(...p));
    $("add-plate").addEventListener("click", () => this.addPlateRow("", 0, 0, 0, true));
    $("campaign-select").addEventListener("change", (ev) => this.select(ev.target.value));
    $("campaign-form").addEventListener("submit", (ev) => {
      ev.preventDefault();
      this.create();
    });
    $("import-form").addEventListener("submit", (ev) => {
      ev.preventDefault();
      this.importZip();
    });
    $("cal-file").addEventListener("change", () => this.readCalFile());
    $("arm-plate").addEventListener("change", () => this.ui.onCampaign?.());
  }

  addPlateRow(name, roll, pitch, yaw, focus = false) {
    const row = el("tr");
    const cell = (n, v, type) => {
      const inp = el("input", { name: n, value: String(v), "aria-label": `plate ${n}` });
      if (type) {
        inp.type = "number";
        inp.step = "any";
      }
      inp.required = true;
      return el("td", {}, inp);
    };
    const rm = el("button", { type: "button", class: "link", text: "Remove" });
    rm.addEventListener("click", () => row.remove());
    row.append(cell("name", name), cell("roll", roll, 1), cell("pitch", pitch, 1), cell("yaw", yaw, 1), el("td", {}, rm));
    $("plates-body").append(row);
    if (focus) row.querySelector("input").focus();
  }

  async refreshList(selectId) {
    const list = await getJSON("/api/campaigns");
    const items = Array.isArray(list) ? list : (list.campaigns ?? list.items ?? []);
    this.store.campaigns = items;
    const sel = $("campaign-select");
    const keep = selectId ?? this.store.campaign?.id ?? items.at(-1)?.id;
    sel.replaceChildren(el("option", { value: "", text: "— none —" }));
    for (const c of items) {
      const label = `${c.id} · ${c.imu?.serial ?? c.imu_serial ?? "?"} ${c.imu?.model ?? c.imu_model ?? ""}`;
      sel.append(el("option", { value: String(c.id), text: label }));
    }
    if (keep != null && items.some((c) => String(c.id) === String(keep))) {
      sel.value = String(keep);
      await this.select(keep);
    }
  }

  async select(id) {
    if (!id) {
      this.store.campaign = null;
      this.render();
      return;
    }
    try {
      this.store.campaign = await getJSON(`/api/campaigns/${id}`);
    } catch (err) {
      this.ui.error(err.message);
      return;
    }
    this.render();
  }

  // The campaign detail may list its datasets; else ask for them.
  datasets() {
    const c = this.store.campaign;
    return c?.datasets ?? [];
  }

  render() {
    const c = this.store.campaign;
    const exp = $("export-link");
    const plateSel = $("arm-plate");
    const prevPlate = plateSel.value;
    plateSel.replaceChildren();
    if (c) {
      exp.href = `/api/campaigns/${c.id}/export`;
      exp.removeAttribute("aria-disabled");
      const plates = Object.keys(c.plates ?? {});
      for (const p of plates) plateSel.append(el("option", { value: p, text: p }));
      // Suggest the plate that continues the plan: least used so far.
      const used = Object.fromEntries(plates.map((p) => [p, 0]));
      for (const d of this.datasets()) if (d.state === "complete" && d.plate in used) used[d.plate]++;
      const next = plates.slice().sort((a, b) => used[a] - used[b])[0];
      plateSel.value = plates.includes(prevPlate) ? prevPlate : (next ?? "");
      const s = $("campaign-summary");
      s.hidden = false;
      const site = c.site ?? {};
      s.textContent =
        `IMU ${c.imu?.serial ?? c.imu_serial ?? "?"} (${c.imu?.model ?? c.imu_model ?? "?"}) · site ${site.latitude_deg}°, ${site.longitude_deg}°, ${site.height_m} m · ` +
        `${c.sample_kind} at ${c.sample_rate_hz} Hz · plates ${plates.join(", ")}`;
    } else {
      exp.href = "#";
      exp.setAttribute("aria-disabled", "true");
      $("campaign-summary").hidden = true;
    }
    this.renderDatasets();
    this.ui.onCampaign?.();
  }

  renderDatasets() {
    const body = document.querySelector("#datasets-table tbody");
    const rows = this.datasets();
    body.replaceChildren();
    $("datasets-empty").hidden = rows.length > 0;
    rows.forEach((d, k) => {
      const counts = d.counts ?? d.quality ?? {};
      const n = d.n_samples ?? d.samples ?? counts.samples;
      const dur = d.duration_s ?? d.duration ??
        (Number.isFinite(d.end_device_t) && Number.isFinite(d.start_device_t)
          ? d.end_device_t - d.start_device_t
          : d.n_samples > 0 && this.store.campaign?.sample_rate_hz > 0
            ? d.n_samples / this.store.campaign.sample_rate_hz // imported: no device times
            : null);
      const q = [counts.gaps ?? d.gaps, counts.crc_errors ?? d.crc_errors, counts.invalid ?? d.invalid];
      const link = el("a", { href: `/api/datasets/${d.id}/samples.csv`, download: `dataset-${d.id}.csv`, text: "CSV" });
      const tr = el(
        "tr",
        { "data-state": d.state },
        el("td", { text: String(d.number ?? k + 1) }),
        el("td", { text: d.plate ?? "" }),
        el("td", { text: Number.isFinite(dur) ? dur.toFixed(1) : "—" }),
        el("td", { class: "st", text: d.state ?? "" }),
        el("td", { text: n == null ? "—" : String(n) }),
        el("td", { text: q.map((v) => (v == null ? "—" : v)).join(" / ") }),
        el("td", { text: d.reason ?? "" }),
        el("td", {}, link),
      );
      body.append(tr);
    });
  }

  async readCalFile() {
    const f = $("cal-file").files[0];
    const status = $("cal-file-status");
    this.calFromFile = null;
    if (!f) return;
    try {
      const doc = JSON.parse(await f.text());
      // Accept a bare CAL, a result file (its calibration) or a campaign.json.
      const cal = doc.gyro ? doc : (doc.calibration ?? doc.initial_calibration);
      this.calFromFile = checkCal(cal, f.name);
      status.textContent = `${f.name}: calibration read.`;
      document.querySelector('input[name="cal-source"][value="file"]').checked = true;
    } catch (err) {
      status.textContent = `${f.name}: ${err.message}`;
    }
  }

  formBody() {
    const form = $("campaign-form");
    const v = (n) => form.elements[n].value;
    const num = (n) => Number(form.elements[n].value);
    const plates = {};
    for (const row of $("plates-body").rows) {
      const get = (n) => row.querySelector(`input[name="${n}"]`).value;
      const name = get("name").trim();
      if (!name) throw new Error("plates: every plate needs a name");
      if (name in plates) throw new Error(`plates: duplicate name ${name}`);
      plates[name] = { roll_deg: Number(get("roll")), pitch_deg: Number(get("pitch")), yaw_deg: Number(get("yaw")) };
    }
    if (!Object.keys(plates).length) throw new Error("plates: at least one plate pose is needed");
    const source = form.querySelector('input[name="cal-source"]:checked').value;
    if (source === "file" && !this.calFromFile) throw new Error("initial calibration: choose a valid JSON file or Nominal");
    return {
      format: "benchd-campaign/1",
      imu: { serial: v("imu.serial").trim(), model: v("imu.model").trim() },
      site: { latitude_deg: num("site.latitude_deg"), longitude_deg: num("site.longitude_deg"), height_m: num("site.height_m") },
      sample_kind: v("sample_kind"),
      sample_rate_hz: num("sample_rate_hz"),
      plates,
      noise: {
        arw_deg_per_sqrt_h: num("noise.arw_deg_per_sqrt_h"),
        vrw_m_per_s_per_sqrt_h: num("noise.vrw_m_per_s_per_sqrt_h"),
        plate_repeatability_arcsec: num("noise.plate_repeatability_arcsec"),
      },
      initial_calibration: source === "file" ? this.calFromFile : nominalCal(),
    };
  }

  async create() {
    try {
      const c = await postJSON("/api/campaigns", this.formBody());
      this.ui.info(`Campaign ${c.id} created.`);
      $("new-campaign").open = false;
      await this.refreshList(c.id);
    } catch (err) {
      this.ui.error(`new campaign: ${formatDetail(err.detail) || err.message}`);
    }
  }

  async importZip() {
    const f = $("import-file").files[0];
    if (!f) return;
    try {
      const c = await postFile("/api/campaigns/import", f);
      this.ui.info(`Imported ${f.name} as campaign ${c.id}.`);
      await this.refreshList(c.id);
    } catch (err) {
      this.ui.error(`import ${f.name}: ${formatDetail(err.detail) || err.message}`);
    }
  }
}
