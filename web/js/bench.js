// The bench section: dataset state in large type, the next action, the action buttons,
// stillness and its countdown, device counters, the live traces and the lost-device banner.

import { formatDetail, getJSON, postJSON } from "./api.js";
import { connectEvents, normalizeSamples, pollDevice } from "./live.js";
import { LiveTraces } from "./plots.js";
import { STATE_WORDS, TERMINAL, actionLabels, allowedActions, nextAction } from "./protocol.js";

const $ = (id) => document.getElementById(id);

export class Bench {
  constructor(store, ui) {
    this.store = store; // shared page state: campaign, dataset, ...
    this.ui = ui; // {error(msg), onDatasetChange(ds)}
    this.still = null;
    this.device = null;
    this.minRest = 5;
    this.daemonUp = null;
    this.gyro = new LiveTraces($("plot-gyro"), ["x", "y", "z"]);
    this.accel = new LiveTraces($("plot-accel"), ["x", "y", "z"]);
    // For the browser test and for the curious: live redraw statistics.
    window.benchdLive = { gyro: this.gyro, accel: this.accel, events: 0, samples: 0 };

    for (const btn of document.querySelectorAll(".actions button")) {
      btn.addEventListener("click", () => this.act(btn.dataset.action));
    }
    $("arm-form").addEventListener("submit", (ev) => {
      ev.preventDefault();
      this.arm();
    });
    this.render();
  }

  start() {
    connectEvents(
      (cls, d) => this.onEvent(cls, d),
      (up) => this.setDaemon(up),
    );
    pollDevice((dev) => this.onDevice(dev));
    // Fallback when no event arrives: refresh an active dataset once a second.
    setInterval(() => {
      const ds = this.store.dataset;
      if (ds && !TERMINAL.has(ds.state) && this.daemonUp) this.refreshDataset(ds.id);
    }, 1000);
  }

  // --- inputs --------------------------------------------------------------------------
  onEvent(cls, d) {
    window.benchdLive.events++;
    switch (cls) {
      case "sample": {
        const s = normalizeSamples(d, this.device?.sample_kind, this.device?.rate_hz);
        if (!s.t.length) return;
        window.benchdLive.samples += s.t.length;
        this.gyro.push(s.t, s.gyro);
        this.accel.push(s.t, s.accel);
        return;
      }
      case "stillness":
        this.still = d;
        this.stillAt = performance.now();
        window.benchdLive.still = d;
        this.renderStill();
        this.renderGuidance();
        return;
      case "counters":
        this.renderCounters(d.counters ?? d);
        return;
      case "device":
        this.onDevice({ ...(this.device ?? {}), ...d }, true);
        return;
      case "dataset": {
        // The protocol snapshot of the active dataset: take it as it is, no round trip.
        const cur = this.store.dataset;
        if (d.id == null) return;
        if (cur && cur.id === d.id) this.setDataset({ ...cur, ...d });
        else if (!cur || TERMINAL.has(cur.state)) this.refreshDataset(d.id);
        return;
      }
      case "transition": {
        const id = d.dataset_id ?? d.id;
        const cur = this.store.dataset;
        if (id != null && (!cur || cur.id === id || TERMINAL.has(cur.state))) this.refreshDataset(id);
        return;
      }
      case "hello": {
        // A (re)connected page picks up the dataset in flight, and its campaign.
        const active = d.bench?.active;
        if (active?.id != null) {
          this.ui.onActiveCampaign?.(active.campaign_id);
          this.refreshDataset(active.id);
        }
        return;
      }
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
    // The detector's verdict fills in when no protocol stillness event came lately
    // (no dataset recording); during a rest the protocol's own figures win.
    const fresh = this.stillAt && performance.now() - this.stillAt < 2000;
    if (dev.stillness && !fromEvent && !fresh) {
      this.still = dev.stillness;
      this.renderStill();
    }
    const rate = dev.measured_rate_hz ?? dev.rate_hz ?? dev.rate;
    if (Number.isFinite(rate)) $("c-rate").textContent = `${rate.toFixed(1)} Hz`;
    $("device-url").textContent = dev.url ?? "";
    if (Number.isFinite(dev.min_rest_s)) this.minRest = dev.min_rest_s;
    if (dev.dataset && dev.dataset.id != null && !this.store.dataset) this.refreshDataset(dev.dataset.id);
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

  async refreshDataset(id) {
    try {
      this.setDataset(await getJSON(`/api/datasets/${id}`));
    } catch (err) {
      if (err.status !== 404) this.ui.error(err.message);
    }
  }

  setDataset(ds) {
    const prev = this.store.dataset;
    this.store.dataset = ds;
    window.benchdLive.dataset = ds;
    this.render();
    if (!prev || prev.id !== ds?.id || prev.state !== ds?.state) this.ui.onDatasetChange?.();
  }

  // --- actions -------------------------------------------------------------------------
  async act(action) {
    const ds = this.store.dataset;
    if (!ds) return;
    try {
      this.setDataset(await postJSON(`/api/datasets/${ds.id}/actions`, { action }));
    } catch (err) {
      this.ui.error(`${action}: ${formatDetail(err.detail) || err.message}`);
      this.refreshDataset(ds.id);
    }
  }

  async arm() {
    const c = this.store.campaign;
    const plate = $("arm-plate").value;
    if (!c || !plate) return;
    try {
      this.setDataset(await postJSON(`/api/campaigns/${c.id}/datasets`, { plate }));
    } catch (err) {
      this.ui.error(`arm on plate ${plate}: ${formatDetail(err.detail) || err.message}`);
    }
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
    $("ds-id").textContent = ds ? String(ds.number ?? ds.id) : "—";
    $("ds-plate").textContent = ds?.plate ?? "—";
    // The daemon's words win; during a rest a fresher countdown from the stillness stream
    // (when it carries the protocol's remaining time) replaces them between dataset polls.
    const resting = ["plate_start", "plate_stop"].includes(state);
    const liveLeft = this.still && Number.isFinite(this.still.rest_remaining_s);
    const words = ds?.next_action && !(resting && liveLeft)
      ? ds.next_action
      : nextAction(ds, this.still, this.minRest);
    $("next-action").textContent = words;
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
    const idle = !ds || TERMINAL.has(ds.state);
    const deviceOk = this.device?.connected !== false;
    $("arm-btn").disabled = !(up && idle && deviceOk && this.store.campaign && $("arm-plate").value);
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
        ? `${sf.toFixed(1)} s of ${min} s · ${Math.ceil(left)} s left`
        : `still for ${sf.toFixed(1)} s (rest needs ${min} s)`;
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
}
