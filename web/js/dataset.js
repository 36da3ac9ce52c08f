// The bench's dataset as the page knows it: the one owner of its snapshots.
//
// Snapshots arrive from three sources in any order: the live stream (`dataset` events, and a
// `transition` or `hello` that asks for the full record), the 1 s poll of an active dataset,
// and the answers of GETs and actions (a GET sent before a transition can be answered after
// its events). The daemon stamps each with `transition_seq`, the dataset's transition count,
// the same number whichever way the snapshot came (docs/api.md). This module keeps the
// highest (dataset id, transition_seq) seen and tells its listeners; an older snapshot is
// dropped, so no source can turn the page back. What each view shows of it is the view's
// business (the bench card leaves out a finished dataset of another campaign: web/js/bench.js).

import { getJSON } from "./api.js";
import { TERMINAL } from "./protocol.js";

const seqOf = (ds) => (Number.isFinite(ds?.transition_seq) ? ds.transition_seq : -1);

// Whether snapshot `b` is older than `a`: an earlier dataset, or fewer transitions of it.
// Equal numbers name the same state: the later snapshot wins (fresher countdown).
export function isOlder(b, a) {
  if (!a) return false;
  if (String(b.id) !== String(a.id)) return Number(b.id) < Number(a.id);
  return seqOf(b) < seqOf(a);
}

export class DatasetFeed {
  // onError(msg): a failed refresh; onActive(campaignId): a (re)connected stream names the
  // campaign of the dataset in flight.
  constructor(bus, { onError = () => {}, onActive = () => {} } = {}) {
    this.latest = null;
    this.listeners = [];
    this.onError = onError;
    bus.addEventListener("dataset", (ev) => this.onStream(ev.detail));
    bus.addEventListener("transition", (ev) => {
      const id = ev.detail.dataset_id ?? ev.detail.id;
      if (id != null && !this.isBefore(id)) this.refresh(id);
    });
    bus.addEventListener("hello", (ev) => {
      // A (re)connected page picks up the dataset in flight, and its campaign.
      const active = ev.detail.bench?.active;
      if (active?.id == null) return;
      // Ids only grow on one database: a daemon whose dataset in flight is older than what
      // this page has seen counts from the start again (another database): so does the page.
      if (this.isBefore(active.id)) this.latest = null;
      onActive(active.campaign_id);
      this.refresh(active.id);
    });
  }

  // listener(latest, previous) after every snapshot taken.
  subscribe(listener) {
    this.listeners.push(listener);
  }

  // Fallback when no event arrives: the active dataset is asked for once a second while
  // `up()` (the daemon answers).
  start(up) {
    setInterval(() => {
      const ds = this.latest;
      if (ds && !TERMINAL.has(ds.state) && up()) this.refresh(ds.id);
    }, 1000);
  }

  isBefore(id) {
    return this.latest != null && Number(id) < Number(this.latest.id);
  }

  // A snapshot from any source. `merge`: the stream's protocol snapshot, laid over what is
  // known of the same dataset (it lacks the stored fields). Returns whether it was taken.
  take(ds, merge = false) {
    const prev = this.latest;
    if (!ds || ds.id == null || isOlder(ds, prev)) return false;
    this.latest = merge && prev && String(prev.id) === String(ds.id) ? { ...prev, ...ds } : ds;
    for (const fn of this.listeners) fn(this.latest, prev);
    return true;
  }

  // The stream's snapshot of the active dataset: taken as it is, no round trip; a dataset
  // not seen yet is asked for in full.
  onStream(d) {
    if (d.id == null) return;
    const cur = this.latest;
    if (cur && String(cur.id) === String(d.id)) this.take(d, true);
    else if (!this.isBefore(d.id)) this.refresh(d.id);
  }

  async refresh(id) {
    try {
      this.take(await getJSON(`/api/datasets/${id}`));
    } catch (err) {
      if (err.status !== 404) this.onError(err.message);
    }
  }
}
