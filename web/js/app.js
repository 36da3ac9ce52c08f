// The technician's page: wires the sections together over one shared store and one event bus.
//
// Live events (/api/events) are dispatched on `bus` (an EventTarget) as CustomEvents named by
// their class ("sample", "dataset", "solve", ...); each section subscribes to what it needs.
// The bench's dataset has one owner, `datasets` (web/js/dataset.js): the stream, the poll and
// every answer hand it their snapshots, it keeps the newest and tells the views.
// Linkable views are hash routes: #/campaign/3, #/solve/7 (results), #/certificate/5,
// #/noise/12 (a static run's noise report, web/js/noise.js), #/imu/SN-1 (an IMU's calibration
// history, web/js/imu.js).

import { getJSON, initToken } from "./api.js";
import { tokenBanner } from "./token.js";
import { Bench } from "./bench.js";
import { DatasetFeed } from "./dataset.js";
import { PlanGuide } from "./plan.js";
import { Campaigns } from "./campaign.js";
import { History } from "./history.js";
import { connectEvents } from "./live.js";
import "./imu.js"; // the #/imu/{serial} route (an IMU's calibration history) and #/imus
import "./noise.js"; // the #/noise/{id} route (Allan plot of a static run)
import { Solves } from "./results.js";

const $ = (id) => document.getElementById(id);

const store = { campaign: null, campaigns: [], dataset: null, config: null };
const bus = new EventTarget();

let infoTimer = null;
function showMessage(text, kind) {
  const b = $("banner-error");
  b.className = `banner ${kind}`;
  $("banner-error-text").textContent = text;
  b.hidden = false;
  clearTimeout(infoTimer);
  if (kind === "info") infoTimer = setTimeout(() => (b.hidden = true), 4000);
}
$("banner-error-close").addEventListener("click", () => ($("banner-error").hidden = true));

let refreshTimer = null;
// Dataset events come in bursts: refresh the campaign (datasets table) at most every 300 ms.
function refreshCampaignSoon() {
  if (refreshTimer || !store.campaign) return;
  refreshTimer = setTimeout(async () => {
    refreshTimer = null;
    if (!store.campaign) return;
    await campaigns.reload();
  }, 300);
}

let campaigns = null;
let solves = null;
let bench = null;
let history = null;

const ui = {
  error: (msg) => showMessage(msg, "warn"),
  info: (msg) => showMessage(msg, "info"),
  onCampaign: () => {
    bench?.onCampaign();
    solves?.onCampaign();
    history?.render();
  },
  showCampaign: (id) => campaigns?.want(id, "route"),
  onReconnect: () => campaigns?.sync().catch(() => {}),
  onSolveDone: () => campaigns?.reload(),
  route: (hash) => {
    if (window.location.hash !== hash) window.history.replaceState(null, "", hash);
  },
};

campaigns = new Campaigns(store, ui);
solves = new Solves(store, ui, bus);
const datasets = new DatasetFeed(bus, {
  onError: ui.error,
  onActive: (id) => campaigns?.want(id, "active"),
});
// A dataset that moved on (or a new one) changes the campaign's datasets table.
datasets.subscribe((ds, prev) => {
  if (!prev || prev.id !== ds.id || prev.state !== ds.state) refreshCampaignSoon();
});
bench = new Bench(store, ui, bus, datasets);
bench.plan = new PlanGuide(store, bench); // the campaign's plan on the bench card
history = new History(store, ui, solves);

initToken();
tokenBanner();
connectEvents(
  (cls, d) => bus.dispatchEvent(new CustomEvent(cls, { detail: d })),
  (up) => bench.setDaemon(up),
);
bench.start();

// Routes: the campaign (and solve) named in the address bar win over the default choice.
// Returns a promise that settles once the route's campaign is known.
async function applyRoute() {
  const m = window.location.hash.match(/^#\/(campaign|solve|certificate)\/(\d+)/);
  if (!m) return;
  const id = Number(m[2]);
  if (m[1] === "campaign") await campaigns.want(id, "route");
  else if (m[1] === "solve") {
    const s = await solves.open(id, false);
    if (s) await campaigns.want(s.campaign_id, "route");
  } else await history.openCertificate(id);
}
window.addEventListener("hashchange", () => applyRoute());

// The device opens a moment after the daemon starts: ask again until it reports its rate.
async function loadConfig(tries = 30) {
  try {
    const cfg = await getJSON("/api/bench/config");
    store.config = cfg;
    bench.onConfig(cfg);
    campaigns.onConfig(cfg);
    if (!Number.isFinite(cfg.device?.rate_hz) && tries > 1) setTimeout(() => loadConfig(tries - 1), 1000);
  } catch (err) {
    ui.error(`bench configuration: ${err.message}`);
  }
}
loadConfig();
// The route first, so the list's default choice never overrides the linked campaign.
applyRoute()
  .catch(() => {})
  .finally(() => campaigns.sync().catch((err) => ui.error(`campaigns: ${err.message}`)));
