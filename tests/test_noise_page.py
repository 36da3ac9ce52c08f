"""The page's noise view (web/js/noise.js): a static run's report at #/noise/{id} in Chromium,
with the log-log Allan plots and the fitted terms."""

from __future__ import annotations

import json
import time
import urllib.request

import pytest
from helpers.browser import Page
from helpers.serve import Daemon

from solver.model import Calibration


def _post(d: Daemon, path: str, body: dict) -> dict:
    req = urllib.request.Request(d.base + path, data=json.dumps(body).encode(), method="POST",
                                 headers={"Content-Type": "application/json",
                                          "Authorization": f"Bearer {d.token}"})
    with urllib.request.urlopen(req, timeout=30) as r:
        return json.loads(r.read())


@pytest.mark.slow
def test_noise_view_shows_plots_terms_and_downloads(tmp_path, browser):
    d = Daemon(tmp_path, "--sim-speed", "200", "--sim-rate", "5")
    try:
        deadline = time.monotonic() + 30
        while not d.get("/api/device").get("samples") and time.monotonic() < deadline:
            time.sleep(0.2)
        spec = {**d.get("/api/bench/config")["campaign_template"],
                "initial_calibration": Calibration.nominal().to_dict()}
        cid = _post(d, "/api/campaigns", spec)["id"]
        plate = next(iter(spec["plates"]))
        did = _post(d, f"/api/campaigns/{cid}/datasets",
                    {"plate": plate, "kind": "static", "duration_s": 1200.0})["id"]
        _post(d, f"/api/datasets/{did}/actions", {"action": "locked"})
        deadline = time.monotonic() + 120
        while d.get(f"/api/datasets/{did}")["state"] == "static":
            assert time.monotonic() < deadline, d.log()
            time.sleep(0.2)
        assert d.get(f"/api/datasets/{did}")["state"] == "complete"
        # the first request computes the report (imports scipy/allantools in the daemon)
        with urllib.request.urlopen(f"{d.base}/api/datasets/{did}/noise", timeout=300) as r:
            assert json.loads(r.read())["format"] == "benchd-noise/1"
        pg = Page(browser, d, viewport={"width": 1200, "height": 900})
        try:
            p = pg.page
            p.evaluate(f"window.location.hash = '#/noise/{did}'")
            try:
                p.wait_for_selector("#noise table.noise-terms", timeout=120_000)
            except Exception:
                pg.shot("noise-view-timeout")
                raise AssertionError(f"no noise view: {p.inner_text('body')[:500]!r} "
                                     f"errors {pg.errors}") from None
            text = p.inner_text("#noise")
            assert f"Noise report · dataset {did}" in text
            assert "ARW (°/√h)" in text and "VRW (m/s/√h)" in text and "unresolved" in text
            assert p.locator("#noise .noise-plot canvas").count() == 2  # gyro and accel
            assert p.get_attribute("#noise a[href$='/noise.yaml']", "href") == \
                f"/api/datasets/{did}/noise.yaml"
            pg.shot("noise-view")
            assert pg.errors == [], pg.errors
        finally:
            pg.close()
    finally:
        d.stop()
