// The technician's page: wires the sections together over one shared store.

import { initToken } from "./api.js";
import { Bench } from "./bench.js";
import { Campaigns } from "./campaign.js";
import { Solves } from "./results.js";

const $ = (id) => document.getElementById(id);

const store = { campaign: null, campaigns: [], dataset: null };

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
    if (store.campaign) await campaigns.select(store.campaign.id);
  }, 300);
}

let campaigns = null;
let solves = null;
let bench = null;

const ui = {
  error: (msg) => showMessage(msg, "warn"),
  info: (msg) => showMessage(msg, "info"),
  onCampaign: () => {
    bench?.renderButtons();
    solves?.renderControls();
  },
  onDatasetChange: () => refreshCampaignSoon(),
  onActiveCampaign: (id) => {
    if (id != null && String(store.campaign?.id) !== String(id)) campaigns?.refreshList(id).catch(() => {});
  },
  onReconnect: () => campaigns?.refreshList().catch(() => {}),
};

campaigns = new Campaigns(store, ui);
solves = new Solves(store, ui);
bench = new Bench(store, ui);

// Solve events go to the solve section as well.
const onEvent = bench.onEvent.bind(bench);
bench.onEvent = (cls, d) => {
  if (cls === "solve") solves.onEvent(d);
  onEvent(cls, d);
};

if (!initToken()) $("banner-token").hidden = false;
bench.start();
campaigns.refreshList().catch((err) => ui.error(`campaigns: ${err.message}`));
