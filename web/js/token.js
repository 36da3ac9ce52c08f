// The access-token banner: shown when the tab has no token or the daemon refused it (401),
// with a field to paste one (a person's token from `benchd token add`, or the one
// `benchd serve` printed).  The token stays in this tab's sessionStorage (api.js).

import { onTokenRefused, setToken, token } from "./api.js";

const $ = (id) => document.getElementById(id);

export function tokenBanner() {
  const banner = $("banner-token");
  const say = (text) => {
    $("banner-token-text").textContent = text;
    banner.hidden = false;
  };
  if (!token()) say("No access token: paste yours here, or open the URL that benchd serve printed (…/?token=…), to act on the bench.");
  onTokenRefused((err) => {
    say(token() ? `The daemon refused this tab's token (${err.message}): paste a valid one.`
      : "No access token: paste yours here to act on the bench.");
  });
  $("token-form").addEventListener("submit", (ev) => {
    ev.preventDefault();
    const t = $("token-input").value.trim();
    if (!t) return;
    setToken(t);
    $("token-input").value = "";
    banner.hidden = true;
  });
}
