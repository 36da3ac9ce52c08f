// One name per thing, as the daemon names it (benchd/names.py): a dataset is "ds0037" on the
// bench card, in the datasets table, in its CSV download and in the certificate; a campaign
// is its given name or "Campaign 3".

export function dsName(id) {
  return id == null ? "—" : `ds${String(id).padStart(4, "0")}`;
}

export function campaignLabel(c) {
  if (!c) return "—";
  const name = (c.name ?? "").trim();
  return name || `Campaign ${c.id}`;
}

// "Campaign 3 · IMU SIM-1 (model) · 2026-12-18": the dropdown and the history list.
export function campaignTitle(c) {
  const serial = c.imu?.serial ?? c.imu_serial ?? "?";
  const model = c.imu?.model ?? c.imu_model ?? "";
  const when = Number.isFinite(c.created_at) ? ` · ${new Date(c.created_at * 1000).toISOString().slice(0, 10)}` : "";
  return `${campaignLabel(c)} · IMU ${serial}${model ? ` (${model})` : ""}${when}`;
}

export function when(t) {
  return Number.isFinite(t) ? new Date(t * 1000).toISOString().slice(0, 16).replace("T", " ") + " UTC" : "—";
}
