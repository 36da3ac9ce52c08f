// Campaign setup (IMU, site, plates, initial calibration, noise), import/export of a campaign
// directory as a zip, and the datasets table.

import { formatDetail, getJSON, postFile, postJSON } from "./api.js";
import { el } from "./dom.js";
import { campaignLabel, campaignTitle, dsName } from "./names.js";
import { checkCal, nominalCal } from "./params.js";

const LAST_KEY = "benchd.campaign";

const $ = (id) => document.getElementById(id);

// Three poses that make every parameter observable: level, on its side (roll 90°), on its
// nose (pitch 90°); the names and poses of the standard plan (solver/plans.py).
const DEFAULT_PLATES = [
  ["level", 0, 0, 0],
  ["side", 90, 0, 0],
  ["nose", 0, 90, 0],
];

export class Campaigns {
  constructor(store, ui) {
    this.store = store;
    this.ui = ui; // {error(msg), info(msg), onCampaign()}
    this.calFromFile = null;
    this.seq = 0; // the latest selection wins; an older answer arriving late is dropped
    this.wanted = null; // {id, why}: why = "user" | "route" | "active"
    this.inFlight = false; // a selection's campaign is being fetched
    this.reloadAfter = false; // a reload was asked for meanwhile: done once it arrived
    this.template = null;
    DEFAULT_PLATES.forEach((p) => this.addPlateRow(...p));
    $("add-plate").addEventListener("click", () => this.addPlateRow("", 0, 0, 0, "", true));
    $("campaign-select").addEventListener("change", (ev) => this.want(ev.target.value, "user"));
    // Campaigns created elsewhere (another tab, a script) appear when the list is opened.
    $("campaign-select").addEventListener("focus", () => this.sync().catch(() => {}));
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

  // The connected device's campaign template (GET /api/bench/config): rate, kind and, for the
  // simulated IMU, its serial, site, plates and noise, so a first campaign records as it is.
  onConfig(cfg) {
    const t = cfg?.campaign_template;
    if (!t) return;
    this.template = t;
    const f = $("campaign-form").elements;
    const put = (n, v) => {
      if (v != null && f[n]) f[n].value = String(v);
    };
    put("imu.serial", t.imu?.serial);
    put("imu.model", t.imu?.model);
    put("site.latitude_deg", t.site?.latitude_deg);
    put("site.longitude_deg", t.site?.longitude_deg);
    put("site.height_m", t.site?.height_m);
    put("sample_kind", t.sample_kind);
    put("sample_rate_hz", t.sample_rate_hz);
    put("customer", t.customer);
    for (const k of ["arw_deg_per_sqrt_h", "vrw_m_per_s_per_sqrt_h", "plate_repeatability_arcsec"]) {
      put(`noise.${k}`, t.noise?.[k]);
    }
    if (t.plates && Object.keys(t.plates).length) {
      $("plates-body").replaceChildren();
      for (const [n, p] of Object.entries(t.plates)) {
        this.addPlateRow(n, p.roll_deg, p.pitch_deg, p.yaw_deg, t.plate_certificates?.[n] ?? "");
      }
    }
    $("form-source").textContent = cfg.device?.simulated
      ? "Filled in from the connected simulated IMU."
      : `Rate and sample kind from the connected device (${t.sample_rate_hz} Hz, ${t.sample_kind}); type the IMU serial.`;
  }

  addPlateRow(name, roll, pitch, yaw, cert = "", focus = false) {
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
    const certCell = cell("certificate", cert);
    certCell.querySelector("input").required = false;
    row.append(cell("name", name), cell("roll", roll, 1), cell("pitch", pitch, 1), cell("yaw", yaw, 1), certCell, el("td", {}, rm));
    $("plates-body").append(row);
    if (focus) row.querySelector("input").focus();
  }

  // Which campaign to show: the user's choice > the address bar > the active dataset's >
  // the last one used in this browser > the newest.  One place decides, so the dropdown, the
  // summary, the datasets table, Arm and Solve always name the same campaign.
  want(id, why) {
    if (id === "" || id == null) {
      this.wanted = { id: null, why };
      return this.select(null);
    }
    const rank = { user: 3, route: 2, active: 1 };
    if (why === "active" && this.wanted && rank[this.wanted.why] > 1) return Promise.resolve();
    this.wanted = { id: String(id), why };
    return this.select(id, false, why);
  }

  async sync() {
    const seq0 = this.seq;
    const list = await getJSON("/api/campaigns");
    this.store.campaigns = Array.isArray(list) ? list : (list.campaigns ?? list.items ?? []);
    // A list fetched before a campaign was created can arrive after it was selected: keep the
    // selected campaign in it, and let a selection made meanwhile win over this list's default.
    const cur = this.store.campaign;
    if (cur && !this.store.campaigns.some((x) => String(x.id) === String(cur.id))) {
      this.store.campaigns = [...this.store.campaigns, cur];
    }
    if (this.seq !== seq0) {
      this.renderOptions();
      return;
    }
    const ids = this.store.campaigns.map((c) => String(c.id));
    const last = localStorage.getItem(LAST_KEY);
    const pick = [this.wanted?.id, this.store.campaign?.id, last, ids.at(-1)]
      .map((x) => (x == null ? null : String(x)))
      .find((x) => x && ids.includes(x));
    this.renderOptions();
    if (pick && String(this.store.campaign?.id) !== pick) await this.select(pick);
    else this.render();
  }

  // Fresh data for the campaign shown.  While a selection is on its way, the reload waits for
  // it and then reloads what it selected: reloading the campaign shown at once would supersede
  // the user's choice (and a second request for the same campaign would wait behind the
  // first in the browser anyway).
  async reload() {
    if (this.inFlight) this.reloadAfter = true;
    else if (this.store.campaign) await this.select(this.store.campaign.id, true);
  }

  async select(id, quiet = false, why = "") {
    const seq = ++this.seq;
    this.inFlight = Boolean(id);
    if (!id) {
      this.store.campaign = null;
      this.render();
      return;
    }
    let c;
    try {
      c = await getJSON(`/api/campaigns/${id}`);
    } catch (err) {
      if (seq === this.seq) {
        this.inFlight = false;
        this.reloadAfter = false;
        this.ui.error(err.message);
      }
      return;
    }
    if (seq !== this.seq) return; // a later selection was made meanwhile
    this.inFlight = false;
    const again = this.reloadAfter;
    this.reloadAfter = false;
    const changed = String(this.store.campaign?.id) !== String(c.id);
    this.store.campaign = c;
    if (!this.store.campaigns.some((x) => String(x.id) === String(c.id))) {
      this.store.campaigns = [...this.store.campaigns, c];
      this.renderOptions();
    }
    localStorage.setItem(LAST_KEY, String(c.id));
    // The address names the campaign, unless it names one of its solves or certificates.
    const deeper = /^#\/(solve|certificate)\//.test(window.location.hash);
    if (changed && !quiet && (why === "user" || !deeper)) this.ui.route(`#/campaign/${c.id}`);
    this.render();
    if (again) await this.select(c.id, true); // the reload asked for while this was on its way
  }

  renderOptions() {
    const sel = $("campaign-select");
    sel.replaceChildren(el("option", { value: "", text: "— none —" }));
    for (const c of this.store.campaigns) sel.append(el("option", { value: String(c.id), text: campaignTitle(c) }));
    sel.value = String(this.store.campaign?.id ?? "");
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
    $("campaign-select").value = String(c?.id ?? "");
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
      s.dataset.campaignId = String(c.id);
      s.textContent =
        `${campaignLabel(c)}: IMU ${c.imu?.serial ?? c.imu_serial ?? "?"} (${c.imu?.model ?? c.imu_model ?? "?"}) · site ${site.latitude_deg}°, ${site.longitude_deg}°, ${site.height_m} m · ` +
        `${c.sample_kind} at ${c.sample_rate_hz} Hz · plates ${plates.join(", ")}` +
        (c.spec?.customer ? ` · customer ${c.spec.customer}` : "");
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
      const link = el("a", { href: `/api/datasets/${d.id}/samples.csv`, download: `${dsName(d.id)}.csv`, text: "CSV" });
      const tr = el(
        "tr",
        { "data-state": d.state },
        el("td", { text: dsName(d.id), title: `row ${k + 1}` }),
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
    const plateCerts = {};
    for (const row of $("plates-body").rows) {
      const get = (n) => row.querySelector(`input[name="${n}"]`).value;
      const name = get("name").trim();
      if (!name) throw new Error("plates: every plate needs a name");
      if (name in plates) throw new Error(`plates: duplicate name ${name}`);
      plates[name] = { roll_deg: Number(get("roll")), pitch_deg: Number(get("pitch")), yaw_deg: Number(get("yaw")) };
      const cert = get("certificate").trim();
      if (cert) plateCerts[name] = cert;
    }
    if (!Object.keys(plates).length) throw new Error("plates: at least one plate pose is needed");
    const source = form.querySelector('input[name="cal-source"]:checked').value;
    if (source === "file" && !this.calFromFile) throw new Error("initial calibration: choose a valid JSON file or Nominal");
    const customer = v("customer").trim();
    return {
      format: "benchd-campaign/1",
      ...(customer ? { customer } : {}),
      ...(Object.keys(plateCerts).length ? { plate_certificates: plateCerts } : {}),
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
      await this.sync();
      await this.want(c.id, "user");
    } catch (err) {
      this.ui.error(`new campaign: ${formatDetail(err.detail) || err.message}`);
    }
  }

  async importZip() {
    const f = $("import-file").files[0];
    if (!f) return;
    try {
      const c = await postFile("/api/campaigns/import", f);
      this.ui.info(`Imported ${f.name} as ${campaignLabel(c)}.`);
      await this.sync();
      await this.want(c.id, "user");
    } catch (err) {
      this.ui.error(`import ${f.name}: ${formatDetail(err.detail) || err.message}`);
    }
  }
}
