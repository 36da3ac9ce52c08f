// The bench section: dataset state in large type, the next action, the action buttons,
// stillness and its countdown, device counters, the live traces and the lost-device banner.

import { formatDetail, postJSON } from "./api.js";
import { normalizeSamples, pollDevice } from "./live.js";
import { LiveTraces } from "./plots.js";
import {
  STATE_WORDS, TERMINAL, actionLabels, allowedActions, humanDuration, nextAction,
} from "./protocol.js";
import { campaignLabel, dsName } from "./names.js";

const LIVE_CLASSES = ["sample", "stillness", "counters", "device"];

const $ = (id) => document.getElementById(id);

export class Bench {
  // `datasets`: the page's one owner of the dataset snapshots (web/js/dataset.js); the card
  // shows what it keeps, and hands it the answers of the actions.
  constructor(store, ui, bus, datasets) {
    this.store = store; // shared page state: campaign, dataset (the one shown here), config, ...
    this.ui = ui; // {error(msg), onReconnect(), ...}
    this.datasets = datasets;
    datasets.subscribe(() => this.show());
    for (const cls of LIVE_CLASSES) bus.addEventListener(cls, (ev) => this.onEvent(cls, ev.detail));
    this.still = null;
    this.device = null;
    this.minRest = 5;
    this.daemonUp = null;
    this.gyro = new LiveTraces($("plot-gyro"), ["x", "y", "z"]);
    this.accel = new LiveTraces($("plot-accel"), ["x", "y", "z"]);
    this.abortArmedUntil = 0;
    for (const btn of document.querySelectorAll(".actions button")) {
      btn.addEventListener("click", () => this.press(btn));
    }
    $("arm-form").addEventListener("submit", (ev) => {
      ev.preventDefault();
      this.arm();
    });
    this.render();
  }

  start() {
    pollDevice((dev) => this.onDevice(dev));
    this.datasets.start(() => this.daemonUp);
  }

  // --- inputs --------------------------------------------------------------------------
  // The protocol limits come with the bench configuration (GET /api/bench/config) and with
  // every stillness event; nothing else carries them.
  onConfig(cfg) {
    if (Number.isFinite(cfg?.limits?.min_rest_s)) this.minRest = cfg.limits.min_rest_s;
    this.renderStill();
  }

  onCampaign() {
    this.plan?.refresh();
    this.show();
  }

  // What the card shows of the latest dataset: all of it, except that a finished dataset of
  // another campaign than the one chosen stays off the card (and is back when its campaign
  // is chosen again). The choice is made from the latest dataset and the campaign each time,
  // so it does not depend on whether the end or the campaign switch came first.
  visible(ds) {
    const c = this.store.campaign;
    const other = ds && TERMINAL.has(ds.state) && c != null && String(ds.campaign_id) !== String(c.id);
    return other ? null : ds;
  }

  show() {
    const ds = this.visible(this.datasets.latest);
    this.store.dataset = ds;
    this.plan?.onDataset(ds);
    this.render();
  }

  onEvent(cls, d) {
    switch (cls) {
      case "sample": {
        const s = normalizeSamples(d, this.device?.sample_kind, this.device?.rate_hz);
        if (!s.t.length) return;
        this.gyro.push(s.t, s.gyro);
        this.accel.push(s.t, s.accel);
        return;
      }
      case "stillness":
        this.still = d;
        this.stillAt = performance.now();
        this.renderStill();
        this.renderGuidance();
        return;
      case "counters":
        this.renderCounters(d.counters ?? d);
        this.renderCan(d.can);
        return;
      case "device":
        this.onDevice({ ...(this.device ?? {}), ...d }, true);
        return;
      default:
    }
  }

  onDevice(dev, fromEvent = false) {
    if (dev == null) {
      if (!fromEvent) this.setDaemon(false);
      return;
    }
    if (!fromEvent) this.setDaemon(true);
    this.device = dev;
    const connected = dev.connected !== false;
    const pill = $("pill-device");
    pill.dataset.ok = String(connected);
    pill.textContent = connected ? "device connected" : "device lost";
    $("banner-device").hidden = connected;
    if (!connected && dev.error) $("banner-device-text").textContent = dev.error;
    if (dev.counters) this.renderCounters(dev.counters);
    this.renderCan(dev.can);
    // The detector's verdict fills in when no protocol stillness event came lately
    // (no dataset recording); during a rest the protocol's own figures win.
    const fresh = this.stillAt && performance.now() - this.stillAt < 2000;
    if (dev.stillness && !fromEvent && !fresh) {
      this.still = dev.stillness;
      this.renderStill();
    }
    const rate = dev.measured_rate_hz ?? dev.rate_hz ?? dev.rate;
    if (Number.isFinite(rate)) $("c-rate").textContent = `${rate.toFixed(1)} Hz`;
    pill.title = dev.url ?? "";
    document.body.dataset.device = connected ? "ok" : "lost";
    this.renderButtons();
  }

  setDaemon(up) {
    if (up === this.daemonUp) return;
    this.daemonUp = up;
    const pill = $("pill-daemon");
    pill.dataset.ok = String(up);
    pill.textContent = up ? "daemon connected" : "daemon lost";
    $("banner-daemon").hidden = up;
    if (up) this.ui.onReconnect?.();
    this.renderButtons();
  }

  // --- actions -------------------------------------------------------------------------
  // Abort asks once more on the same button (no modal: works with a finger and the keyboard).
  press(btn) {
    const action = btn.dataset.action;
    if (action === "abort" && performance.now() > this.abortArmedUntil) {
      this.abortArmedUntil = performance.now() + 5000;
      btn.textContent = "Confirm abort";
      btn.dataset.confirm = "true";
      setTimeout(() => this.renderButtons(), 5100);
      return;
    }
    this.abortArmedUntil = 0;
    this.act(action);
  }

  // After an action the focus goes to the next enabled action, never to the page body.
  keepFocus() {
    const a = document.activeElement;
    if (a && a !== document.body && !a.disabled) return;
    const next = [...document.querySelectorAll(".actions button")].find((b) => !b.disabled);
    if (next) next.focus();
    else if (!$("arm-btn").disabled) $("arm-btn").focus();
    else $("arm-plate").focus();
  }

  async act(action) {
    const ds = this.store.dataset;
    if (!ds) return;
    try {
      this.datasets.take(await postJSON(`/api/datasets/${ds.id}/actions`, { action }));
    } catch (err) {
      this.ui.error(`${action}: ${formatDetail(err.detail) || err.message}`);
      await this.datasets.refresh(ds.id);
    }
    this.keepFocus();
  }

  async arm() {
    const c = this.store.campaign;
    const plate = $("arm-plate").value;
    if (!c || !plate) return;
    try {
      this.datasets.take(await postJSON(`/api/campaigns/${c.id}/datasets`, { plate }));
    } catch (err) {
      this.ui.error(`arm on plate ${plate}: ${formatDetail(err.detail) || err.message}`);
    }
    this.keepFocus();
  }

  // Why the selected campaign cannot record on the connected device (null when it can).
  mismatch() {
    const c = this.store.campaign;
    const dev = this.device;
    if (!c || !dev) return null;
    const rate = Number(dev.rate_hz);
    if (Number.isFinite(rate) && Math.abs(Number(c.sample_rate_hz) - rate) > 1e-9 * rate) {
      return `${campaignLabel(c)} is for ${c.sample_rate_hz} Hz samples but the device delivers ${rate} Hz: create a campaign for this device (New campaign fills it in).`;
    }
    if (dev.sample_kind && c.sample_kind !== dev.sample_kind) {
      return `${campaignLabel(c)} is for ${c.sample_kind} samples but the device delivers ${dev.sample_kind}: create a campaign for this device.`;
    }
    return null;
  }

  // --- rendering -----------------------------------------------------------------------
  render() {
    this.renderGuidance();
    this.renderButtons();
  }

  renderGuidance() {
    const ds = this.store.dataset;
    const state = ds?.state ?? "none";
    const el = $("state");
    el.dataset.state = state;
    el.textContent = STATE_WORDS[state] ?? state;
    $("ds-id").textContent = ds ? dsName(ds.id) : "—";
    $("ds-plate").textContent = ds?.plate ?? "—";
    // The campaign this card records into: the active dataset's, else the selected one.
    const c = this.store.campaign;
    const into = ds && !TERMINAL.has(ds.state) ? ds.campaign_id : c?.id;
    const known = this.store.campaigns.find((x) => String(x.id) === String(into));
    $("bench-campaign").textContent = into == null ? "no campaign chosen"
      : campaignLabel(String(c?.id) === String(into) ? c : known ?? { id: into });
    $("bench-campaign-other").hidden = !(ds && !TERMINAL.has(ds.state) && c && String(c.id) !== String(ds.campaign_id));
    // The daemon's words win; during a rest a fresher countdown from the stillness stream
    // (when it carries the protocol's remaining time) replaces them between dataset polls.
    const resting = ["plate_start", "plate_stop"].includes(state);
    const liveLeft = this.still && Number.isFinite(this.still.rest_remaining_s);
    const words = ds?.next_action && !(resting && liveLeft)
      ? ds.next_action
      : nextAction(ds, this.still, this.minRest);
    $("next-action").textContent = this.plan ? this.plan.guide(ds, words) : words;
    const reason = $("ds-reason");
    const showReason = ds && ds.reason && ["rejected", "interrupted", "aborted"].includes(state);
    reason.hidden = !showReason;
    if (showReason) reason.textContent = `Reason: ${ds.reason}`;
  }

  renderButtons() {
    const ds = this.store.dataset;
    const up = this.daemonUp !== false;
    const allowed = new Set(up ? allowedActions(ds) : []);
    const labels = actionLabels(ds);
    for (const btn of document.querySelectorAll(".actions button")) {
      const a = btn.dataset.action;
      btn.disabled = !allowed.has(a);
      btn.textContent = labels[a];
    }
    if (performance.now() < this.abortArmedUntil && allowed.has("abort")) $("act-abort").textContent = "Confirm abort";
    else delete $("act-abort").dataset.confirm;
    const idle = !ds || TERMINAL.has(ds.state);
    const deviceOk = this.device?.connected !== false;
    const why = this.mismatch();
    const reason = $("arm-reason");
    reason.hidden = !why;
    reason.textContent = why ?? "";
    $("arm-btn").disabled = !(up && idle && deviceOk && !why && this.store.campaign && $("arm-plate").value);
  }

  renderStill() {
    const s = this.still;
    const el = $("still");
    const still = s ? Boolean(s.still) : null;
    el.dataset.still = s ? String(still) : "unknown";
    $("still-text").textContent = s ? (still ? "still" : "moving") : "—";
    if (Number.isFinite(s?.min_rest_s)) this.minRest = s.min_rest_s;
    const min = this.minRest;
    // Protocol rest (counts only inside plate_start / plate_stop) or the detector's run.
    const resting = s && ["plate_start", "plate_stop"].includes(s.state);
    const sf = resting ? s.rest_elapsed_s : (s?.detector?.still_for ?? s?.still_for ?? null);
    const left = Number.isFinite(s?.rest_remaining_s) ? s.rest_remaining_s : null;
    $("still-count").textContent = !Number.isFinite(sf)
      ? "—"
      : resting && left != null
        ? `${Math.ceil(left)} s left`
        : `still for ${humanDuration(sf)}`;
    $("still-count").parentElement.dataset.resting = String(Boolean(resting && left != null));
    $("still-need").textContent = resting && left != null
      ? `${sf.toFixed(0)} s of ${min} s rest`
      : `a rest needs ${min} s`;
    $("still-progress").value = Number.isFinite(sf) ? Math.min(1, sf / min) : 0;
  }

  renderCounters(c) {
    if (!c) return;
    const put = (id, v) => ($(id).textContent = v == null ? "—" : String(v));
    put("c-frames", c.frames);
    put("c-crc", c.crc_errors ?? c.crc);
    put("c-gaps", c.gaps);
    put("c-lost", c.lost);
  }

  // A CAN link's error frames and controller states by class (absent on a serial link).
  renderCan(can) {
    const rows = document.querySelectorAll(".can-row");
    const shown = can != null && Number.isFinite(can.error_frames);
    rows.forEach((el) => (el.hidden = !shown));
    if (!shown) return;
    const parts = [
      ["bus-off", can.bus_off], ["error-passive", can.error_passive],
      ["error-warning", can.error_warning], ["arbitration lost", can.arbitration_lost],
      ["other", can.other_errors],
    ];
    const el = $("c-can");
    el.textContent = parts.map(([k, v]) => `${k} ${v ?? 0}`).join(" · ");
    el.dataset.bad = String(parts.some(([, v]) => v > 0));
  }
}
