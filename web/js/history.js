// History: every campaign, and the solves of the current one with their verdict, result file
// and certificates; links are hash routes (#/campaign/3, #/solve/7), so a view survives a
// reload and can be sent to someone.

import { getJSON } from "./api.js";
import { el } from "./dom.js";
import { campaignTitle, when } from "./names.js";

const $ = (id) => document.getElementById(id);

export class History {
  constructor(store, ui, solves) {
    this.store = store;
    this.ui = ui;
    this.solves = solves;
    this.seq = 0;
  }

  async render() {
    const seq = ++this.seq;
    const cbody = $("history-campaigns").querySelector("tbody");
    const rows = this.store.campaigns.map((c) => {
      const cur = String(c.id) === String(this.store.campaign?.id);
      return el("tr", cur ? { "aria-current": "true" } : {},
        el("td", {}, el("a", { href: `#/campaign/${c.id}`, text: campaignTitle(c) })),
        el("td", { text: c.spec?.customer ?? c.customer ?? "" }));
    });
    cbody.replaceChildren(...rows);
    const c = this.store.campaign;
    const sbody = $("history-solves").querySelector("tbody");
    if (!c) {
      sbody.replaceChildren();
      return;
    }
    let list = [];
    try {
      list = await getJSON(`/api/solves?campaign_id=${c.id}`);
    } catch (err) {
      this.ui.error(`solves: ${err.message}`);
    }
    if (seq !== this.seq) return;
    $("history-solves-empty").hidden = list.length > 0;
    sbody.replaceChildren(...list.slice().reverse().map((s) => {
      const certs = el("td", {});
      for (const k of s.certificates ?? []) {
        certs.append(el("a", { href: `/api/certificates/${k.id}/certificate.html`, target: "_blank", rel: "noopener", text: `${k.number} (${k.status}${k.valid ? "" : ", not valid"})` }), " ");
      }
      const res = s.status === "done"
        ? el("a", { href: `/api/solves/${s.id}/result.json`, download: `solve-${s.id}-result.json`, text: "result.json" })
        : "";
      return el("tr", { "data-verdict": s.verdict ?? "" },
        el("td", {}, el("a", { href: `#/solve/${s.id}`, text: `Solve ${s.id}` })),
        el("td", { text: when(s.finished_at ?? s.created_at) }),
        el("td", { text: `${s.options?.mode ?? ""}${s.options?.velocity_only ? ", velocity only" : ""}` }),
        el("td", { text: s.status }),
        el("td", { text: s.verdict ?? "—" }),
        el("td", { text: Number.isFinite(s.chi2_dof) ? s.chi2_dof.toFixed(2) : "—" }),
        el("td", { text: String(s.n_inputs ?? "") }),
        el("td", {}, res),
        certs);
    }));
  }

  async openCertificate(id) {
    try {
      const c = await getJSON(`/api/certificates/${id}`);
      const s = await this.solves.open(c.solve_id, false);
      if (s) this.ui.showCampaign?.(s.campaign_id);
    } catch (err) {
      this.ui.error(`certificate ${id}: ${err.message}`);
    }
  }
}
