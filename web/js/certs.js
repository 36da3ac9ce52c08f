// Certificates of the shown solve: preview, the register's drafts / reviewed / issued ones
// with who and when, the lifecycle buttons (draft -> reviewed -> issued) and downloads.
// A solve whose verdict is not "ok" gets only a draft marked NOT VALID (the daemon refuses
// review and issue with 409, so the buttons are not offered).

import { formatDetail, getJSON, postJSON } from "./api.js";
import { el } from "./dom.js";
import { when } from "./names.js";

const $ = (id) => document.getElementById(id);

export class Certificates {
  constructor(ui) {
    this.ui = ui;
    this.solve = null;
    $("cert-draft").addEventListener("click", () => this.draft());
  }

  async show(solve) {
    this.solve = solve;
    $("cert-link").href = `/api/solves/${solve.id}/certificate.html`;
    await this.refresh();
  }

  async refresh() {
    const s = this.solve;
    if (!s) return;
    let list = [];
    try {
      list = await getJSON(`/api/certificates?solve_id=${s.id}`);
    } catch (err) {
      this.ui.error(`certificates: ${err.message}`);
    }
    const issued = await this.lastIssued(s.campaign_id);
    const body = $("cert-list");
    body.replaceChildren();
    $("cert-empty").hidden = list.length > 0;
    for (const c of list) body.append(this.row(c));
    const sup = $("cert-supersedes");
    sup.replaceChildren(el("option", { value: "", text: "replaces nothing" }));
    for (const c of issued) sup.append(el("option", { value: String(c.id), text: `replaces ${c.number}` }));
  }

  async lastIssued(campaignId) {
    try {
      return (await getJSON(`/api/certificates?campaign_id=${campaignId}`)).filter((c) => c.status === "issued");
    } catch {
      return [];
    }
  }

  row(c) {
    const steps = [
      `drafted by ${c.created_by}, ${when(c.created_at)}`,
      c.reviewed_by ? `reviewed by ${c.reviewed_by}, ${when(c.reviewed_at)}` : null,
      c.issued_by ? `issued by ${c.issued_by}, ${when(c.issued_at)}` : null,
    ].filter(Boolean);
    const actions = el("td", { class: "cert-actions" });
    const html = `/api/certificates/${c.id}/certificate.html`;
    actions.append(el("a", { href: html, target: "_blank", rel: "noopener", text: "Open" }), " ",
      el("a", { href: `/api/certificates/${c.id}/certificate.pdf`, download: `${c.number}.pdf`, text: "PDF" }));
    const next = c.valid ? { draft: "review", reviewed: "issue" }[c.status] : null;
    if (next) {
      const b = el("button", { type: "button", text: next === "review" ? "Mark reviewed" : "Issue", "data-step": next });
      b.addEventListener("click", () => this.step(c, next));
      actions.append(" ", b);
    }
    const tr = el("tr", { "data-status": c.status, "data-valid": String(c.valid) },
      el("td", { text: c.number }),
      el("td", { text: c.valid ? c.status : `${c.status} · NOT VALID AS A CALIBRATION` }),
      el("td", { text: steps.join("; ") + (c.sha256 ? `; sha256 ${c.sha256.slice(0, 16)}…` : "") }),
      actions);
    return tr;
  }

  async draft() {
    if (!this.solve) return;
    const sup = $("cert-supersedes").value;
    try {
      const c = await postJSON(`/api/solves/${this.solve.id}/certificates`, sup ? { supersedes_id: Number(sup) } : {});
      this.ui.info(`Certificate ${c.number} drafted${c.valid ? "" : " — NOT VALID AS A CALIBRATION (see the verdict)"}.`);
    } catch (err) {
      this.ui.error(`certificate: ${formatDetail(err.detail) || err.message}`);
    }
    await this.refresh();
  }

  async step(c, step) {
    try {
      await postJSON(`/api/certificates/${c.id}/${step}`, {});
    } catch (err) {
      this.ui.error(`${step} ${c.number}: ${formatDetail(err.detail) || err.message}`);
    }
    await this.refresh();
  }
}
