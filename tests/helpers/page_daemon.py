"""What the page tests of issue 12 (test_web_page_campaign, test_web_page_results) share:
a real `benchd serve` on the simulated IMU at 50 Hz (so a form left at an old default of
100 Hz could not record), one per test module (the ``daemon`` fixture, imported as
``page_daemon``), its REST client :class:`Api` (the ``api`` fixture, imported as
``page_api``), a page opened on it in a fresh browser context, and a campaign from the
daemon's template.
"""

from __future__ import annotations

import json
import re
import time
import urllib.request
from collections.abc import Iterator
from pathlib import Path

import pytest

from helpers.browser import Page
from helpers.serve import Daemon
from solver.model import Calibration

RATE = "50"


class Api:
    def __init__(self, d: Daemon) -> None:
        self.d = d

    def get(self, path: str) -> object:
        return self.d.get(path)

    def raw(self, path: str) -> tuple[int, bytes, dict]:
        try:
            with urllib.request.urlopen(self.d.base + path, timeout=120) as r:
                return r.status, r.read(), {k.lower(): v for k, v in r.headers.items()}
        except urllib.error.HTTPError as err:
            return err.code, err.read(), {k.lower(): v for k, v in err.headers.items()}

    def post(self, path: str, body: object = None, data: bytes | None = None,
             ctype: str = "application/json") -> object:
        req = urllib.request.Request(
            self.d.base + path, method="POST",
            data=data if data is not None else json.dumps(body or {}).encode(),
            headers={"Authorization": f"Bearer {self.d.token}", "Content-Type": ctype})
        with urllib.request.urlopen(req, timeout=30) as r:
            return json.loads(r.read())


@pytest.fixture(scope="module", name="daemon")
def page_daemon(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Daemon]:
    d = Daemon(tmp_path_factory.mktemp("benchd-page"), "--sim-speed", "8", "--sim-rate", RATE)
    d.data_dir = Path(d.proc.args[d.proc.args.index("--data-dir") + 1])
    deadline = time.monotonic() + 30
    while not d.get("/api/device")["connected"] and time.monotonic() < deadline:
        time.sleep(0.1)
    yield d
    d.stop()


@pytest.fixture(scope="module", name="api")
def page_api(daemon: Daemon) -> Api:
    return Api(daemon)


def open_page(browser: object, daemon: Daemon, hash_: str = "", **ctx: object) -> Page:
    ctx.setdefault("viewport", {"width": 1366, "height": 900})
    pg = Page(browser, daemon, **ctx)
    if hash_:
        pg.page.goto(daemon.url + hash_)
        pg.page.wait_for_function("window.__probe?.ready === true")
    return pg


def template_campaign(api: Api, **extra: object) -> int:
    t = dict(api.get("/api/bench/config")["campaign_template"])
    spec = {**t, "initial_calibration": Calibration.nominal().to_dict(), **extra}
    return int(api.post("/api/campaigns", spec)["id"])


def hold_next_poll(p: object, did: int, state: str) -> tuple:
    """Hold the page's next GET of dataset ``did`` (its 1 s poll): answered by the daemon now,
    delivered to the page only when the test fulfils it. Returns (route, response)."""
    held: list[tuple] = []

    def hold_first(route: object) -> None:
        if not held:
            held.append((route, route.fetch()))
        else:
            route.continue_()

    p.route(re.compile(rf".*/api/datasets/{did}$"), hold_first)
    deadline = time.monotonic() + 20
    while not held and time.monotonic() < deadline:
        p.wait_for_timeout(50)  # the page polls its active dataset once a second
    assert held, f"the page did not poll its {state} dataset"
    assert held[0][1].json()["state"] == state
    return held[0]
