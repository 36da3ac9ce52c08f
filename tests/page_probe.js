// What the browser tests read of the technician's page, from the test's side: added to every
// page of a test's browser context (Playwright `add_init_script`), before the page's own
// scripts run. The page's code knows nothing of it.
//
// window.__probe:
//   ready               the page's modules have run and the hooks below are in place
//   answers[path]       GET answers the page has read (JSON parsed) per path, e.g.
//                       "/api/datasets/7": counted just before the page's own code continues
//                       with the body, in the same microtask run (a check that sees the count
//                       also sees what the page did with the answer)
//   last[cls]           the latest live event of each class the page's stream received
//                       ("stillness", "dataset", ...), as parsed JSON
//   trace(id)           the LiveTraces object drawing into element `id` ("plot-gyro"), once it
//                       has received a point (counters: pushed, drawn, updates; t, y, plot)
//   plot(id)            the latest uPlot chart made in element `id` ("plot-res-vel")
//   campaignReloads     calls of the campaign section's reload (the datasets table refresh)
//   planAlerts          rest alerts of the plan card (its data-alert set)
(() => {
  if (window.__probe || location.protocol === "about:") return;
  const probe = { ready: false, answers: {}, last: {}, traces: {}, campaignReloads: 0, planAlerts: 0 };
  probe.trace = (id) => probe.traces[id] ?? null;
  probe.plots = {};
  probe.plot = (id) => probe.plots[id] ?? null;
  window.__probe = probe;

  // uPlot arrives as a global (a classic script's `var uPlot = ...`, which assigns through
  // this setter): every chart is noted by the id of the element it is drawn in.
  let uPlot;
  Object.defineProperty(window, "uPlot", {
    configurable: true,
    get: () => uPlot,
    set: (U) => {
      function Noted(opts, data, target) {
        const u = new U(opts, data, target);
        if (target instanceof Element && target.id) probe.plots[target.id] = u;
        return u;
      }
      Object.setPrototypeOf(Noted, U); // uPlot.paths and the other statics
      Noted.prototype = U.prototype;
      uPlot = Noted;
    },
  });

  const pathOf = (input) => new URL(typeof input === "string" ? input : input.url, location.href).pathname;
  const origFetch = window.fetch;
  window.fetch = async function (input, init) {
    const resp = await origFetch.call(this, input, init);
    if ((init?.method ?? "GET").toUpperCase() === "GET") {
      const path = pathOf(input);
      const json = resp.json.bind(resp);
      resp.json = () => json().finally(() => (probe.answers[path] = (probe.answers[path] ?? 0) + 1));
    }
    return resp;
  };

  const OrigES = window.EventSource;
  window.EventSource = class extends OrigES {
    constructor(...args) {
      super(...args);
      const keep = (ev) => {
        try {
          const d = JSON.parse(ev.data);
          probe.last[d.class ?? ev.type] = d;
        } catch {
          // not JSON: the page ignores it too
        }
      };
      for (const c of ["hello", "sample", "transition", "stillness", "counters", "dataset", "solve", "device"]) {
        this.addEventListener(c, keep);
      }
    }
  };

  // Module scripts have run by DOMContentLoaded: the same module instances are patched.
  document.addEventListener("DOMContentLoaded", async () => {
    if (!document.getElementById("plot-gyro")) return; // not the technician's page
    const [{ LiveTraces }, { Campaigns }] = await Promise.all([import("/js/plots.js"), import("/js/campaign.js")]);
    const push = LiveTraces.prototype.push;
    LiveTraces.prototype.push = function (...args) {
      const id = this.plot?.root?.parentElement?.id;
      if (id) probe.traces[id] = this;
      return push.apply(this, args);
    };
    const reload = Campaigns.prototype.reload;
    Campaigns.prototype.reload = function (...args) {
      probe.campaignReloads++;
      return reload.apply(this, args);
    };
    new MutationObserver((records) => {
      for (const r of records) if (r.attributeName === "data-alert" && r.oldValue === null) probe.planAlerts++;
    }).observe(document.body, { attributes: true, attributeOldValue: true, attributeFilter: ["data-alert"], subtree: true });
    probe.ready = true;
  });
})();
