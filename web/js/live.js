// The live stream: one EventSource on /api/events with its own reconnect, plus a 1 Hz poll of
// /api/device that decides the "device lost" and "daemon lost" banners even when the stream
// is quiet.  Every message is one JSON object with a `class` field (benchd/events.py).

import { getJSON } from "./api.js";

const CLASSES = ["hello", "sample", "transition", "stillness", "counters", "dataset", "solve", "device", "dropped"];
const RAD2DEG = 180 / Math.PI;

export function connectEvents(onEvent, onStream) {
  let es = null;
  let retry = 1000;
  let lastMsg = performance.now();

  const handle = (ev) => {
    lastMsg = performance.now();
    let d;
    try {
      d = JSON.parse(ev.data);
    } catch {
      return; // not JSON: ignore (comments and keep-alives never reach here)
    }
    onEvent(d.class ?? ev.type, d);
  };

  const open = () => {
    es = new EventSource("/api/events");
    es.onopen = () => {
      retry = 1000;
      lastMsg = performance.now();
      onStream(true);
    };
    es.onerror = () => {
      onStream(false);
      // The browser retries by itself while CONNECTING; after CLOSED we must reopen.
      if (es.readyState === EventSource.CLOSED) {
        setTimeout(open, retry);
        retry = Math.min(retry * 2, 10000);
      }
    };
    es.onmessage = handle;
    for (const c of CLASSES) es.addEventListener(c, handle);
  };
  open();

  // A stream silent for 15 s is stuck (e.g. a proxy holding it): start a new one.
  setInterval(() => {
    if (es && es.readyState === EventSource.OPEN && performance.now() - lastMsg > 15000) {
      es.close();
      onStream(false);
      open();
    }
  }, 5000);
}

// Polls /api/device; onDevice(dev) on success, onDevice(null) when the daemon does not answer.
export function pollDevice(onDevice, periodMs = 1000) {
  let busy = false;
  const tick = async () => {
    if (busy) return;
    busy = true;
    try {
      onDevice(await getJSON("/api/device"));
    } catch {
      onDevice(null);
    } finally {
      busy = false;
    }
  };
  tick();
  return setInterval(tick, periodMs);
}

// Sample events -> {t: [...], gyro: [[deg/s x3]...], accel: [[m/s^2 x3]...]}.
// benchd sends one decimated sample per event ({t_device, gyro_mean, accel_mean, gyro, accel}:
// the batch mean is the anti-aliased value, used when present).  Increment-kind devices send
// delta-angle / delta-velocity per sample: times the sample rate gives rates for the plot.
// A batch in columns ({t: [..], gyro: [[..]..]}) is accepted too.
export function normalizeSamples(d, kind = "rate", rateHz = null) {
  let t = [];
  let g = [];
  let a = [];
  const time = d.t_device ?? d.t;
  if (Array.isArray(time)) {
    t = time;
    g = d.gyro_mean ?? d.gyro;
    a = d.accel_mean ?? d.accel;
  } else if (Number.isFinite(time)) {
    t = [time];
    g = [d.gyro_mean ?? d.gyro];
    a = [d.accel_mean ?? d.accel];
  }
  if (!t.length || !Array.isArray(g[0]) || !Array.isArray(a[0])) return { t: [], gyro: [], accel: [] };
  const k = kind === "increment" && Number.isFinite(rateHz) ? rateHz : 1;
  return {
    t,
    gyro: g.map((r) => r.map((v) => v * k * RAD2DEG)),
    accel: a.map((r) => r.map((v) => v * k)),
  };
}
