// Protocol guidance for the technician: state in words, the one next action, which actions
// are allowed now.  The daemon's protocol object is the authority (it refuses a forbidden
// action with 409); this table only mirrors it so that a forbidden button is disabled before
// anyone presses it.  When the daemon sends `allowed_actions` / `next_action`, those win.

export const STATE_WORDS = {
  none: "no dataset",
  armed: "armed",
  plate_start: "plate start",
  ready: "ready",
  motion: "motion",
  plate_stop: "plate stop",
  complete: "complete",
  aborted: "aborted",
  rejected: "rejected",
  interrupted: "interrupted",
};

export const TERMINAL = new Set(["complete", "aborted", "rejected", "interrupted"]);

// Technician actions accepted in each state (benchd/protocol.py is the authority).
const ALLOWED = {
  armed: ["locked", "abort"],
  plate_start: ["abort"],
  ready: ["unlocked", "abort"],
  motion: ["locked", "abort"],
  plate_stop: ["abort"],
};

export function allowedActions(ds) {
  if (!ds) return [];
  const fromServer = ds.allowed_actions ?? ds.allowed;
  if (Array.isArray(fromServer)) return fromServer;
  return ALLOWED[ds.state] ?? [];
}

function restLeft(still, minRest) {
  if (!still) return null;
  for (const k of ["rest_remaining_s", "remaining_s"]) {
    if (Number.isFinite(still[k])) return Math.max(0, still[k]);
  }
  if (Number.isFinite(still.still_for_s) && Number.isFinite(minRest)) {
    return Math.max(0, minRest - still.still_for_s);
  }
  return null;
}

// The one next action in words.  `still` is the latest stillness event (or null).
export function nextAction(ds, still, minRest) {
  if (!ds) return "Choose a plate and arm a dataset.";
  const plate = ds.plate ?? "?";
  const left = restLeft(still, minRest);
  const hold = left == null ? "Hold still" : `Hold still — ${Math.ceil(left)} s`;
  switch (ds.state) {
    case "armed":
      return `Lock the IMU on plate ${plate}`;
    case "plate_start":
      return hold;
    case "ready":
      return "Unlock and move";
    case "motion":
      return `Re-lock on plate ${plate}`;
    case "plate_stop":
      return hold;
    case "complete":
      return "Dataset complete — arm the next one.";
    case "aborted":
      return "Aborted — arm a new dataset when ready.";
    case "rejected":
      return `Rejected — repeat it: arm a new dataset on plate ${plate}.`;
    case "interrupted":
      return "Interrupted — check the device, then arm a new dataset.";
    default:
      return ds.next_action ?? "";
  }
}

// Labels of the action buttons follow the protocol step.
export function actionLabels(ds) {
  const plate = ds?.plate ?? "";
  const relock = ds && (ds.state === "motion" || ds.state === "plate_stop");
  return {
    locked: relock ? `Re-locked on ${plate}` : `Locked on ${plate || "plate"}`,
    unlocked: "Unlocked",
    abort: "Abort",
  };
}

// 2714.9 -> "45 min 15 s"; 17.6 -> "17.6 s"; 7300 -> "2 h 1 min".
export function humanDuration(s) {
  if (!Number.isFinite(s)) return "—";
  if (s < 60) return `${s.toFixed(1)} s`;
  const h = Math.floor(s / 3600);
  const m = Math.floor((s % 3600) / 60);
  const sec = Math.floor(s % 60);
  return h ? `${h} h ${m} min` : `${m} min ${sec} s`;
}
