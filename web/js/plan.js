// The campaign's plan on the bench card: "dataset n of N", the step in words, ticks for done
// steps, the next plate preselected, the motion timer against the limit, the planned start
// rest with an audible and visual alert when it ends, and "hold — motion continues" during a
// planned hold.  The protocol rules are the daemon's; this module only guides.
// Data: GET /api/campaigns/{id}/plan (benchd/plan_progress.py).  Hooks in bench.js:
// guide(ds, words) for the next-action text, onDataset(ds), refresh().

import { getJSON } from "./api.js";

const $ = (id) => document.getElementById(id);
const RECORDING = new Set(["plate_start", "ready", "motion", "plate_stop"]);
// A protocol field of the dataset: at the top level (event snapshots) or under "live" (GET).
const field = (ds, key) => ds?.[key] ?? ds?.live?.[key];

export class PlanGuide {
  constructor(store, bench) {
    this.store = store;
    this.bench = bench;
    this.plan = null;
    this.key = "";
    this.alerted = null; // dataset id whose rest alert has sounded
    this.el = document.createElement("section");
    this.el.id = "plan";
    this.el.className = "plan";
    this.el.hidden = true;
    this.el.setAttribute("aria-label", "campaign plan");
    this.el.innerHTML = `
      <div class="plan-head"><strong id="plan-progress"></strong> <span id="plan-done"></span></div>
      <div id="plan-step" class="plan-step"></div>
      <div id="plan-timer" class="plan-timer" aria-live="polite"></div>
      <details id="plan-details"><summary>checklist</summary><ol id="plan-list" class="plan-list"></ol></details>`;
    $("next-action").after(this.el);
    setInterval(() => this.tick(), 250);
  }

  async refresh() {
    const c = this.store.campaign;
    // Only a campaign created with a plan has one (no request, so no 404, for the others).
    if (!c || (c.spec && !c.spec.plan)) {
      this.plan = null;
      this.render();
      return;
    }
    try {
      const plan = await getJSON(`/api/campaigns/${c.id}/plan`);
      if (String(this.store.campaign?.id) === String(c.id)) this.plan = plan;
    } catch (err) {
      if (err.status === 404) this.plan = null;
    }
    this.render();
    this.bench.render();
  }

  // Every dataset snapshot passes here: a new dataset or state reloads the checklist.
  onDataset(ds) {
    const key = `${this.store.campaign?.id}:${ds?.id}:${ds?.state}`;
    if (key !== this.key) {
      this.key = key;
      this.refresh();
    }
  }

  // The plan step the card is about: the one being recorded, else the next open one.
  item() {
    const p = this.plan;
    if (!p) return null;
    const i = p.active ?? p.next;
    return i == null ? null : p.items[i];
  }

  render() {
    const p = this.plan;
    this.el.hidden = !p;
    if (!p) return;
    const it = this.item();
    $("plan-progress").textContent = it ? `dataset ${it.index + 1} of ${p.n}` : `all ${p.n} datasets done`;
    $("plan-done").textContent = `(${p.done} of ${p.n} done)`;
    $("plan-step").textContent = it ? `${it.words}` : "the plan is complete: solve the campaign";
    const list = $("plan-list");
    list.replaceChildren(...p.items.map((x) => {
      const li = document.createElement("li");
      li.dataset.status = x.status;
      const failed = x.attempts.filter((a) => ["rejected", "aborted", "interrupted"].includes(a.state));
      const mark = x.status === "done" ? "✓" : x.status === "active" ? "▶" : "○";
      li.textContent = `${mark} ${x.words}` + (failed.length && x.status !== "done"
        ? ` — record again (${failed.length} ${failed[failed.length - 1].state}: ${failed[failed.length - 1].reason})` : "");
      return li;
    }));
    // Idle: the next plate is preselected for arming.
    const ds = this.store.dataset;
    const idle = !ds || !RECORDING.has(ds.state) && ds.state !== "armed";
    const sel = $("arm-plate");
    if (it && idle && sel && [...sel.options].some((o) => o.value === it.plate) && sel.value !== it.plate) {
      sel.value = it.plate;
      sel.dispatchEvent(new Event("change"));
    }
    this.tick();
  }

  // Device time now: the latest of the dataset snapshot and the stillness stream.
  now(ds) {
    const s = this.bench.still;
    const ts = [field(ds, "device_t"), s?.t, s?.detector?.t].filter(Number.isFinite);
    return ts.length ? Math.max(...ts) : null;
  }

  // Where the planned motion is: {elapsed, phase, next, done} (null outside a motion).
  motionPhase(ds, it) {
    const tu = field(ds, "t_unlocked");
    const now = this.now(ds);
    if (ds?.state !== "motion" || !Number.isFinite(tu) || now == null || !it) return null;
    const el = Math.max(0, now - tu);
    const k = it.phases.findIndex((ph) => el < ph.t0_s + ph.duration_s);
    return { elapsed: el, phase: k < 0 ? null : it.phases[k], next: k < 0 ? null : it.phases[k + 1], done: el >= it.motion_s };
  }

  restLeft(ds, it) {
    const t0 = field(ds, "t_record_start");
    const now = this.now(ds);
    if (!it || !["plate_start", "ready"].includes(ds?.state) || !Number.isFinite(t0) || now == null) return null;
    return Math.max(0, it.rest_start_s - (now - t0));
  }

  // The next-action words with the plan's guidance (bench.js renders them); null: no change.
  guide(ds, words) {
    const it = this.item();
    if (!this.plan || !it || !ds) return words;
    const m = this.motionPhase(ds, it);
    if (m && !m.done) {
      if (m.phase?.kind === "hold") {
        const after = m.next ? `, then ${m.next.words}` : "";
        return `hold — motion continues: ${m.phase.words}${after} (do not re-lock yet)`;
      }
      return `Keep moving: ${m.phase?.words ?? "the planned motion"} (~${Math.ceil(it.motion_s - m.elapsed)} s of motion left)`;
    }
    if (m && m.done) {
      // The planned motion is over; re-lock once the IMU is seen at rest on the plate.
      const s = this.bench.still;
      const sf = s?.detector?.still_for ?? s?.still_for ?? 0;
      if (!s?.still || sf < 1.0) return `Motion done: bring it to rest on plate ${it.plate}, re-lock when still`;
    }
    const left = this.restLeft(ds, it);
    if (left != null && left > 0) return `Hold still on plate ${it.plate} - planned rest: ${Math.ceil(left)} s left before unlocking`;
    // The guidance moves on now: the rest alert goes with it (the 1 s tick may come too late).
    if (left != null && ds.state === "ready" && this.alerted !== ds.id) this.alert(ds.id);
    return words;
  }

  tick() {
    const ds = this.store.dataset;
    const it = this.item();
    const timer = $("plan-timer");
    if (!this.plan || !it || !ds) {
      if (timer) timer.textContent = "";
      return;
    }
    const limit = this.store.config?.limits?.max_motion_s ?? 60;
    const m = this.motionPhase(ds, it);
    const left = this.restLeft(ds, it);
    this.el.dataset.phase = m ? (m.done ? "relock" : m.phase?.kind ?? "move") : left != null ? "rest" : "";
    if (m) {
      timer.textContent = `motion ${m.elapsed.toFixed(0)} s of ~${it.motion_s} s planned (limit ${limit} s)`;
      timer.dataset.over = String(m.elapsed > limit - 5);
    } else if (left != null) {
      timer.textContent = `planned rest ${it.rest_start_s} s: ${Math.ceil(left)} s left`;
      if (left <= 0 && ds.state === "ready" && this.alerted !== ds.id) this.alert(ds.id);
    } else {
      timer.textContent = "";
    }
    if (ds.state === "motion" || ds.state === "ready" || ds.state === "plate_start") this.bench.renderGuidance();
  }

  // The rest is over: a short beep and a flash, once per dataset.
  alert(id) {
    this.alerted = id;
    this.el.dataset.alert = "rest-done";
    setTimeout(() => delete this.el.dataset.alert, 3000);
    try {
      const ctx = this.audio ?? (this.audio = new AudioContext());
      const osc = ctx.createOscillator();
      osc.frequency.value = 880;
      osc.connect(ctx.destination);
      osc.start();
      osc.stop(ctx.currentTime + 0.25);
    } catch {
      // no audio device: the flash remains
    }
  }
}
