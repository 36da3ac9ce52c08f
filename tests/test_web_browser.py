"""The technician's page in real headless Chromium against a real `benchd serve`.

The daemon runs as a subprocess on a free port with a temp data dir and the simulated bench
(simulated serial IMU behind a pty) at an accelerated clock.  Playwright drives Debian's
/usr/bin/chromium (never a downloaded browser).  Screenshots go to test-artifacts/.

Needs: `pip install playwright` (Python package only), `apt-get install chromium`,
`npm ci` in web/ (uPlot).  Without them the tests are skipped with the reason.
"""

from __future__ import annotations

import io
import json
import os
import re
import shutil
import signal
import socket
import subprocess
import sys
import threading
import time
import urllib.request
import zipfile
from collections.abc import Iterator
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
ARTIFACTS = ROOT / "test-artifacts"
CHROMIUM = Path("/usr/bin/chromium")
UPLOT = ROOT / "web" / "node_modules" / "uplot" / "dist" / "uPlot.iife.min.js"
CHROME_ARGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
]
SIM_SPEED = "8"  # simulated clock acceleration: a 5 s rest takes ~0.6 s
SIM_RATE = "100"  # Hz
URL_RE = re.compile(r"(http://127\.0\.0\.1:\d+/\?token=[\w\-]+)")

sync_api = pytest.importorskip("playwright.sync_api", reason="pip install playwright")
if not CHROMIUM.exists():
    pytest.skip("Debian chromium missing: apt-get install -y chromium", allow_module_level=True)
if not UPLOT.exists():
    pytest.skip("uPlot missing: run `npm ci` in web/", allow_module_level=True)
if not (ROOT / "benchd" / "serve.py").exists():
    pytest.skip("benchd serve not available yet (benchd/serve.py)", allow_module_level=True)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Daemon:
    """`benchd serve` as a subprocess; its output is kept for failure messages."""

    def __init__(self, data_dir: Path, *extra: str) -> None:
        self.port = _free_port()
        benchd = Path(sys.executable).with_name("benchd")
        env = {**os.environ, "PYTHONUNBUFFERED": "1"}
        env.pop("BENCHD_DATABASE_URL", None)  # this test uses the embedded SQLite default
        # The simulated IMU runs 8x faster than the wall clock: the 60 s motion limit is 7.5 s
        # of wall time, which a browser (screenshots, a loaded host) can spend between seeing
        # the IMU still and pressing Locked, and the dataset was rejected under load.  These
        # tests are about the page; the protocol's limits are tested in test_protocol*.py.
        env.setdefault("BENCHD_MAX_MOTION_S", "1200")
        env.setdefault("BENCHD_MOTION_START_TIMEOUT_S", "600")
        cmd = [str(benchd), "serve", "--port", str(self.port), "--data-dir", str(data_dir)]
        cmd += list(extra) or ["--sim-speed", SIM_SPEED, "--sim-rate", SIM_RATE]
        self.proc = subprocess.Popen(
            cmd,
            cwd=data_dir,
            env=env,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
            start_new_session=True,
        )
        self.lines: list[str] = []
        self.url: str | None = None
        threading.Thread(target=self._read, daemon=True).start()
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and (self.url is None or not self._healthy()):
            if self.proc.poll() is not None:
                raise RuntimeError(f"benchd serve exited {self.proc.returncode}:\n{self.log()}")
            time.sleep(0.2)
        if self.url is None or not self._healthy():
            self.stop()
            raise RuntimeError(f"benchd serve did not come up in 60 s:\n{self.log()}")
        self.base = f"http://127.0.0.1:{self.port}"
        self.token = self.url.split("token=", 1)[1]

    def _read(self) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            self.lines.append(line)
            m = URL_RE.search(line)
            if m and self.url is None:
                self.url = m.group(1)

    def _healthy(self) -> bool:
        try:
            with urllib.request.urlopen(f"http://127.0.0.1:{self.port}/api/health", timeout=2):
                return True
        except OSError:
            return False

    def log(self) -> str:
        return "".join(self.lines[-60:])

    def get(self, path: str) -> object:
        with urllib.request.urlopen(self.base + path, timeout=10) as r:
            return json.loads(r.read())

    def stop(self) -> None:
        if self.proc.poll() is None:
            os.killpg(self.proc.pid, signal.SIGTERM)
            try:
                self.proc.wait(10)
            except subprocess.TimeoutExpired:
                os.killpg(self.proc.pid, signal.SIGKILL)
                self.proc.wait(5)


@pytest.fixture(scope="module")
def daemon(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Daemon]:
    d = Daemon(tmp_path_factory.mktemp("benchd-web"))
    yield d
    d.stop()


@pytest.fixture(scope="module")
def browser() -> Iterator[object]:
    with sync_api.sync_playwright() as p:
        b = p.chromium.launch(executable_path=str(CHROMIUM), args=CHROME_ARGS)
        yield b
        b.close()


class Page:
    """A fresh browser context with the page loaded; collects console errors."""

    def __init__(self, browser: object, daemon: Daemon, **ctx: object) -> None:
        self.ctx = browser.new_context(**ctx)
        # What the tests read of the page (window.__probe), from the test's side.
        self.ctx.add_init_script(path=str(Path(__file__).with_name("page_probe.js")))
        self.page = self.ctx.new_page()
        self.errors: list[str] = []
        self.page.on(
            "console", lambda m: self.errors.append(m.text) if m.type == "error" else None
        )
        self.page.on("pageerror", lambda e: self.errors.append(f"pageerror: {e}"))
        self.page.goto(daemon.url)
        self.page.wait_for_function("window.__probe?.ready === true")

    def shot(self, name: str, full_page: bool = True) -> Path:
        ARTIFACTS.mkdir(exist_ok=True)
        path = ARTIFACTS / f"{name}.png"
        self.page.screenshot(path=str(path), full_page=full_page)
        return path

    def close(self) -> None:
        self.ctx.close()


@pytest.fixture()
def page(browser: object, daemon: Daemon) -> Iterator[Page]:
    pg = Page(browser, daemon, viewport={"width": 1366, "height": 900})
    yield pg
    errors = list(pg.errors)
    pg.close()
    assert errors == [], f"console errors on the page: {errors}"


def _state(pg: Page) -> str:
    return pg.page.get_attribute("#state", "data-state") or ""


def _wait_state(pg: Page, states: set[str], timeout_s: float, daemon: Daemon) -> str:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        s = _state(pg)
        if s in states:
            return s
        pg.page.wait_for_timeout(100)
    pg.shot("timeout-state")
    raise AssertionError(f"state {_state(pg)!r}, wanted {states}; daemon log:\n{daemon.log()}")


def _first_motion_duration() -> float:
    """Duration of the first motion of the simulated bench's plan [s, device time]."""
    from solver.plans import get_plan

    return get_plan("standard")[0].motion_duration


def _create_campaign_from_form(pg: Page, serial: str) -> None:
    p = pg.page
    p.click("#new-campaign summary")
    p.fill('input[name="imu.serial"]', serial)
    p.fill('input[name="imu.model"]', "benchd-sim FOG/Q-Flex")
    p.click("#create-campaign")
    p.wait_for_function(
        "s => [...document.querySelectorAll('#campaign-select option')]"
        ".some(o => o.selected && o.textContent.includes(s))",
        arg=serial,
        timeout=10000,
    )


# --- tests ----------------------------------------------------------------------------------


def test_first_load_is_small_and_token_is_kept(browser: object, daemon: Daemon) -> None:
    pg = Page(browser, daemon, viewport={"width": 1366, "height": 900})
    try:
        pg.page.wait_for_timeout(1500)
        # Bytes on the wire for the document and every finished sub-resource (fresh context,
        # no cache).  The SSE stream is still open and not counted: it is live data.
        total = pg.page.evaluate(
            """() => {
              const nav = performance.getEntriesByType('navigation')[0];
              const res = performance.getEntriesByType('resource');
              return nav.transferSize + res.reduce((s, r) => s + r.transferSize, 0);
            }"""
        )
        print(f"\nfirst load: {total / 1024:.1f} KB transferred")
        assert 10_000 < total <= 300 * 1024
        # The token left the address bar but is kept for the session.
        assert "token=" not in pg.page.url
        kept = pg.page.evaluate("sessionStorage.getItem('benchd.token')")
        assert kept == daemon.token
        assert pg.page.get_attribute("#pill-daemon", "data-ok") == "true"
        assert pg.errors == []
    finally:
        pg.close()


def test_full_dataset_from_the_page(page: Page, daemon: Daemon) -> None:
    p = page.page
    _create_campaign_from_form(page, "WEB-DS-1")
    p.select_option("#arm-plate", "level")
    p.click("#arm-btn")
    _wait_state(page, {"armed"}, 30, daemon)
    # Forbidden now: "unlocked" before any rest; its button is disabled, Locked is enabled.
    assert p.is_disabled("#act-unlocked")
    assert p.is_enabled("#act-locked")
    assert "Lock the IMU on plate level" in p.inner_text("#next-action")
    assert p.is_disabled("#arm-btn")  # one dataset at a time
    # By keyboard: focus the button and press Enter.
    p.focus("#act-locked")
    p.keyboard.press("Enter")
    _wait_state(page, {"plate_start", "ready"}, 30, daemon)
    assert p.is_disabled("#act-locked")
    _wait_state(page, {"ready"}, 30, daemon)
    assert "Unlock and move" in p.inner_text("#next-action")
    p.click("#act-unlocked")
    _wait_state(page, {"motion"}, 30, daemon)
    # The simulated IMU runs the plan's first motion, which pauses mid-way.  The technician
    # who makes the move knows when it is over: wait until the motion's duration has passed
    # (device time since "unlocked") and the page shows the IMU still again.
    p.wait_for_selector("#still[data-still='false']", timeout=30000)
    p.wait_for_function(
        """md => {
          const s = __probe.last.stillness, d = __probe.last.dataset;
          const tu = d && (d.t_unlocked ?? d.live?.t_unlocked);
          return Boolean(s && s.still && s.detector && tu != null
                         && s.detector.t - tu > md && s.detector.still_for > 1.0);
        }""",
        arg=_first_motion_duration(),
        timeout=90000,
    )
    assert p.get_attribute("#still", "data-still") == "true"
    page.shot("bench-motion-done")
    page.shot("bench-view", full_page=False)  # the one in docs/img/bench.png
    assert "Re-lock on plate level" in p.inner_text("#next-action")
    p.click("#act-locked")
    _wait_state(page, {"plate_stop", "complete"}, 30, daemon)
    final = _wait_state(page, {"complete", "rejected"}, 40, daemon)
    assert final == "complete", p.inner_text("#ds-reason")
    # The datasets table shows it, with a download link that serves its samples.
    p.wait_for_selector("#datasets-table tbody tr[data-state='complete']", timeout=20000)
    href = p.get_attribute("#datasets-table tbody tr[data-state='complete'] a", "href")
    with urllib.request.urlopen(daemon.base + href, timeout=10) as r:
        head = r.read(200).decode()
    assert head.startswith("t,gx,gy,gz,ax,ay,az")
    p.wait_for_selector("#arm-btn:enabled", timeout=20000)  # ready for the next dataset
    page.shot("bench-complete")


def test_live_plot_keeps_up(page: Page) -> None:
    p = page.page
    p.wait_for_function("__probe.trace('plot-gyro')?.pushed > 20", timeout=15000)
    before = p.evaluate(
        "(g => ({u: g.updates, s: g.pushed, t: performance.now()}))(__probe.trace('plot-gyro'))"
    )
    p.wait_for_timeout(3000)
    after = p.evaluate(
        """(g => ({u: g.updates, s: g.pushed, t: performance.now(), behind: g.pushed - g.drawn,
                   traces: g.y.length}))(__probe.trace('plot-gyro'))"""
    )
    secs = (after["t"] - before["t"]) / 1000
    rate = (after["u"] - before["u"]) / secs
    samples = (after["s"] - before["s"]) / secs
    print(
        f"\nlive plot: {rate:.1f} redraws/s with 3 traces, {samples:.1f} points/s received, "
        f"{after['behind']} point(s) not yet drawn"
    )
    assert after["traces"] == 3
    assert after["u"] > before["u"] and after["s"] > before["s"]  # it redraws as data come
    # Not falling behind: the points waiting for a redraw are drawn at the next animation
    # frames (a snapshot of the count raced a starved browser on a loaded host; the redraw
    # rate is printed, not held to a figure here).
    p.wait_for_function("(g => g.pushed - g.drawn <= 2)(__probe.trace('plot-gyro'))",
                        timeout=20000)


def _campaign_zip(tmp: Path) -> bytes:
    from solver.io.campaign import write_campaign
    from solver.simulator import simulate_campaign

    sim = simulate_campaign(plan="standard", seed=7, rate_hz=50.0)
    d = write_campaign(tmp / "camp", sim.campaign)
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", zipfile.ZIP_DEFLATED) as z:
        for f in sorted(d.iterdir()):
            z.write(f, f.name)
    shutil.rmtree(d)
    return buf.getvalue()


def test_solve_imported_campaign(page: Page, tmp_path: Path) -> None:
    p = page.page
    zpath = tmp_path / "campaign.zip"
    zpath.write_bytes(_campaign_zip(tmp_path))
    p.set_input_files("#import-file", str(zpath))
    p.click("#import-form button[type=submit]")
    p.wait_for_function(
        "document.querySelectorAll('#datasets-table tbody tr').length >= 20", timeout=30000
    )
    assert p.is_enabled("#solve-start")
    p.click("#solve-start")
    p.wait_for_selector("#results:not([hidden])", timeout=120000)
    rows = p.locator("#params-table tbody tr:not(.group)")
    assert rows.count() == 30
    # Every row has an estimate and a finite 1 sigma in human units.
    sig = p.eval_on_selector_all(
        "#params-table tbody tr:not(.group) td:nth-child(5)", "els => els.map(e => e.textContent)"
    )
    assert all(s not in ("", "—", "NaN") for s in sig), sig
    # Grouped by sensor and kind, units in the group headers.
    assert p.locator("#params-table tbody tr.group", has_text="ppm").count() >= 2
    # Plots rendered by uPlot: one convergence chart per parameter group and both residuals.
    assert p.locator("#conv-plots canvas").count() == 8
    assert p.locator("#plot-res-att canvas").count() == 1
    assert p.locator("#plot-res-vel canvas").count() == 1
    assert "Converged" in p.inner_text("#res-summary")
    assert p.is_disabled("#solve-cancel")  # nothing to cancel any more
    page.shot("results")


def test_tablet_layout_fits(browser: object, daemon: Daemon) -> None:
    pg = Page(browser, daemon, viewport={"width": 768, "height": 1024}, has_touch=True)
    try:
        pg.page.wait_for_timeout(1000)
        overflow = pg.page.evaluate(
            "document.documentElement.scrollWidth - document.documentElement.clientWidth"
        )
        assert overflow <= 0, f"page wider than the tablet by {overflow} px"
        box = pg.page.locator("#state").bounding_box()
        assert box is not None and box["width"] < 768
        pg.shot("tablet")
        assert pg.errors == []
    finally:
        pg.close()


def test_lost_device_shows_its_banner(browser: object, tmp_path: Path) -> None:
    """A real loss: the daemon reads a simulated serial IMU behind a pty that this test owns
    (through the real serial driver); closing the device ends the stream."""
    from drivers.sim_device import SimSerialDevice

    dev = SimSerialDevice("kvh1750", rate_hz=100.0, speed=1.0)
    dev.start()
    daemon = None
    try:
        daemon = Daemon(tmp_path, "--device", f"serial://{dev.path}?format=kvh1750&rate=100")
        pg = Page(browser, daemon, viewport={"width": 1366, "height": 900})
        try:
            pg.page.wait_for_selector("#pill-device[data-ok='true']", timeout=15000)
            assert pg.page.is_hidden("#banner-device")
            dev.close()
            pg.page.wait_for_selector("#banner-device", state="visible", timeout=15000)
            assert pg.page.get_attribute("#pill-device", "data-ok") == "false"
            assert pg.page.is_disabled("#arm-btn")  # nothing to record from
            # The live numbers and traces are greyed: they are no longer current.
            assert pg.page.evaluate(
                "parseFloat(getComputedStyle(document.querySelector('.still')).opacity)") < 0.6
            pg.shot("device-lost")
            # The browser logs nothing for a lost device: the daemon still answers.
            assert pg.errors == []
        finally:
            pg.close()
    finally:
        if daemon is not None:
            daemon.stop()
        dev.close()


def test_can_link_shows_its_error_classes(page: Page, browser: object, tmp_path: Path) -> None:
    """On a CAN link (simulated IMU on python-can's virtual bus, through the real CAN driver)
    the counters card shows the error frames by class; a serial link shows no such row."""
    page.page.wait_for_selector("#pill-device[data-ok='true']", timeout=15000)
    assert page.page.is_hidden("#c-can")  # the module's daemon reads a serial IMU
    daemon = Daemon(tmp_path, "--device", "sim://?transport=can&rate=100&speed=4")
    try:
        deadline = time.monotonic() + 20.0  # the driver opens in the acquisition thread
        while (dev := daemon.get("/api/device"))["samples"] == 0 and time.monotonic() < deadline:
            time.sleep(0.1)
        assert dev["can"] is not None and dev["can"]["error_frames"] == 0, dev
        pg = Page(browser, daemon, viewport={"width": 1366, "height": 900})
        try:
            pg.page.wait_for_selector("#c-can:not([hidden])", timeout=15000)
            text = pg.page.text_content("#c-can") or ""
            for cls in ("bus-off 0", "error-passive 0", "error-warning 0",
                        "arbitration lost 0", "other 0"):
                assert cls in text, text
            assert pg.page.get_attribute("#c-can", "data-bad") == "false"
            assert pg.errors == []
        finally:
            pg.close()
    finally:
        daemon.stop()
