// REST access to benchd: the session token, JSON requests and readable errors.
//
// The token arrives once in the page URL (?token=..., printed by `benchd serve`) or is typed
// into the token banner (web/js/token.js); it is kept in sessionStorage for this tab's session
// and removed from the address bar so it is not bookmarked or shown over the shoulder.

const TOKEN_KEY = "benchd.token";

export function initToken() {
  const url = new URL(window.location.href);
  const fromUrl = url.searchParams.get("token");
  if (fromUrl) {
    sessionStorage.setItem(TOKEN_KEY, fromUrl);
    url.searchParams.delete("token");
    window.history.replaceState(null, "", url.pathname + url.search + url.hash);
  }
  return sessionStorage.getItem(TOKEN_KEY);
}

export function token() {
  return sessionStorage.getItem(TOKEN_KEY);
}

// A token typed into the page (a person's own, from `benchd token add`): this tab only.
export function setToken(t) {
  sessionStorage.setItem(TOKEN_KEY, t);
}

let onRefused = null; // called with the ApiError of every 401 (no token, or a refused one)
export function onTokenRefused(cb) {
  onRefused = cb;
}

export class ApiError extends Error {
  constructor(status, detail, path) {
    super(`${path}: ${status} ${formatDetail(detail)}`);
    this.status = status;
    this.detail = detail;
    this.path = path;
  }
}

// FastAPI errors: `detail` is a string, an object (our 409: state + allowed actions) or a
// list of pydantic errors (422).  Turn each into one readable sentence.
export function formatDetail(detail) {
  if (detail == null) return "";
  // A non-JSON body (an HTML error page from a proxy) is cut to its text, briefly.
  if (typeof detail === "string") {
    const text = detail.replace(/<[^>]*>/g, " ").replace(/\s+/g, " ").trim();
    return text.length > 160 ? `${text.slice(0, 160)}…` : text;
  }
  if (Array.isArray(detail)) {
    return detail
      .map((e) => (e && e.loc ? `${e.loc.join(".")}: ${e.msg}` : JSON.stringify(e)))
      .join("; ");
  }
  if (typeof detail === "object") {
    const parts = [];
    if (detail.message) parts.push(detail.message);
    else if (detail.error) parts.push(detail.error);
    if (detail.state) parts.push(`current state: ${detail.state}`);
    const allowed = detail.allowed ?? detail.allowed_actions;
    if (Array.isArray(allowed)) parts.push(`allowed now: ${allowed.join(", ") || "none"}`);
    return parts.length ? parts.join("; ") : JSON.stringify(detail);
  }
  return String(detail);
}

function authHeaders() {
  const t = token();
  return t ? { Authorization: `Bearer ${t}` } : {};
}

async function parse(resp, path) {
  const type = resp.headers.get("content-type") || "";
  const body = type.includes("json") ? await resp.json().catch(() => null) : await resp.text();
  if (!resp.ok) {
    const detail = body && typeof body === "object" && "detail" in body ? body.detail : body;
    const err = new ApiError(resp.status, detail || resp.statusText, path);
    if (resp.status === 401) onRefused?.(err);
    throw err;
  }
  return body;
}

export async function getJSON(path) {
  const resp = await fetch(path, { headers: { Accept: "application/json" }, cache: "no-store" });
  return parse(resp, path);
}

export async function postJSON(path, body) {
  const resp = await fetch(path, {
    method: "POST",
    headers: { "Content-Type": "application/json", Accept: "application/json", ...authHeaders() },
    body: JSON.stringify(body ?? {}),
  });
  return parse(resp, path);
}

export async function postFile(path, file, field = "file") {
  const form = new FormData();
  form.append(field, file, file.name);
  const resp = await fetch(path, { method: "POST", headers: authHeaders(), body: form });
  return parse(resp, path);
}
