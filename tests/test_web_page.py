"""The technician's page against issue 12's eight problems, in Debian's Chromium via Playwright
against a real `benchd serve` on the simulated IMU (50 Hz, so a form left at an old default of
100 Hz could not record).  One daemon, one browser and one imported, solved campaign serve
the whole module; a NOT VALID solve (16 unobservable directions, one parameter not
determined) is written into the daemon's database the way the solve worker writes one.
"""

from __future__ import annotations

import io
import json
import re
import time
import urllib.request
from collections.abc import Iterator
from pathlib import Path

import pytest
from test_web_browser import CHROME_ARGS, CHROMIUM, Daemon, Page, _campaign_zip, sync_api

from solver.io.result import vector_to_cal_dict
from solver.model import PARAM_NAMES, Calibration

pypdf = pytest.importorskip("pypdf", reason="pip install pypdf")

ROOT = Path(__file__).resolve().parents[1]
ARTIFACTS = ROOT / "test-artifacts"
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


@pytest.fixture(scope="module")
def daemon(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Daemon]:
    d = Daemon(tmp_path_factory.mktemp("benchd-page"), "--sim-speed", "8", "--sim-rate", RATE)
    d.data_dir = Path(d.proc.args[d.proc.args.index("--data-dir") + 1])
    deadline = time.monotonic() + 30
    while not d.get("/api/device")["connected"] and time.monotonic() < deadline:
        time.sleep(0.1)
    yield d
    d.stop()


@pytest.fixture(scope="module")
def api(daemon: Daemon) -> Api:
    return Api(daemon)


@pytest.fixture(scope="module")
def browser() -> Iterator[object]:
    with sync_api.sync_playwright() as p:
        b = p.chromium.launch(executable_path=str(CHROMIUM), args=CHROME_ARGS)
        yield b
        b.close()


def _open(browser: object, daemon: Daemon, hash_: str = "", **ctx: object) -> Page:
    ctx.setdefault("viewport", {"width": 1366, "height": 900})
    pg = Page(browser, daemon, **ctx)
    if hash_:
        pg.page.goto(daemon.url + hash_)
        pg.page.wait_for_function("window.__probe?.ready === true")
    return pg


@pytest.fixture()
def page(browser: object, daemon: Daemon) -> Iterator[Page]:
    pg = _open(browser, daemon)
    yield pg
    errors = list(pg.errors)
    pg.close()
    assert errors == [], f"console errors on the page: {errors}"


def _template_campaign(api: Api, **extra: object) -> int:
    t = dict(api.get("/api/bench/config")["campaign_template"])
    spec = {**t, "initial_calibration": Calibration.nominal().to_dict(), **extra}
    return int(api.post("/api/campaigns", spec)["id"])


def _multipart(name: str, data: bytes) -> tuple[bytes, str]:
    b = "----benchdtest"
    body = (f"--{b}\r\nContent-Disposition: form-data; name=\"file\"; filename=\"{name}\"\r\n"
            "Content-Type: application/zip\r\n\r\n").encode() + data + f"\r\n--{b}--\r\n".encode()
    return body, f"multipart/form-data; boundary={b}"


@pytest.fixture(scope="module")
def solved(api: Api, tmp_path_factory: pytest.TempPathFactory) -> dict:
    """An imported standard campaign, solved (Gauss-Newton), and its ids."""
    body, ctype = _multipart("campaign.zip", _campaign_zip(tmp_path_factory.mktemp("zip")))
    cid = api.post("/api/campaigns/import", data=body, ctype=ctype)["id"]
    sid = api.post(f"/api/campaigns/{cid}/solves", {"mode": "gauss-newton"})["id"]
    deadline = time.monotonic() + 180
    while api.get(f"/api/solves/{sid}")["status"] not in ("done", "failed", "cancelled"):
        assert time.monotonic() < deadline, "solve did not finish in 180 s"
        time.sleep(0.5)
    assert api.get(f"/api/solves/{sid}")["status"] == "done"
    return {"cid": cid, "sid": sid}


@pytest.fixture(scope="module")
def invalid(api: Api, daemon: Daemon, solved: dict) -> dict:
    """A done solve whose verdict is "not determined": 16 unobservable directions and one
    parameter not determined (sigma null), stored as the worker stores a result."""
    from benchd.storage import Storage

    r = dict(api.get(f"/api/solves/{solved['sid']}")["result"])
    r["unobservable"] = [f"direction {k}: gyro.quadratic.x - accel.bias.z" for k in range(16)]
    r["quality"] = {"verdict": "not determined", "chi2_p_value": 0.5,
                    "reasons": ["16 parameter combinations are not observable"]}
    sig = [1e-6] * 30
    sig[PARAM_NAMES.index("gyro.quadratic.x")] = 0.0
    r["sigma"] = vector_to_cal_dict(sig)
    r["sigma"]["gyro"]["quadratic"][0] = None
    r["outliers"] = [{"file": "ds0003.csv", "plate": "level", "statistic": 4.2, "p_value": 1e-4,
                      "excluded": True, "cause": "end attitude 40 arcsec off"}]
    r["noise"] = {"declared": {}, "measured": {"arw_deg_per_sqrt_h": [0.011, 0.012, 0.010],
                                              "vrw_m_per_s_per_sqrt_h": [0.05, 0.05, 0.06]},
                  "used": "measured", "warnings": []}
    r["gravity"] = {"value_m_s2": 9.79612, "source": "normal", "formula": "WGS-84",
                    "sigma_mgal": 5.0, "deflection_arcsec": None}
    r["parameters"] = [{**p, "determined": p["name"] != "gyro.quadratic.x",
                        "sigma": None if p["name"] == "gyro.quadratic.x" else p["sigma"]}
                       for p in r["parameters"]]
    st = Storage(f"sqlite:///{daemon.data_dir / 'benchd.sqlite'}", data_dir=daemon.data_dir)
    try:
        src = st.get_solve(solved["sid"])
        sid = st.create_solve(solved["cid"], options=src["options"], inputs=src["inputs"],
                              software_version="test")["id"]
        st.update_solve(sid, status="done", result=r, finished_at=time.time())
    finally:
        st.close()
    return {"cid": solved["cid"], "sid": sid}


def _pdf_pages(data: bytes) -> list[str]:
    return [p.extract_text() or "" for p in pypdf.PdfReader(io.BytesIO(data)).pages]


def _snap(p: object) -> dict:
    return p.evaluate("""() => ({
        sel: document.getElementById('campaign-select').value,
        sum: document.getElementById('campaign-summary').dataset.campaignId ?? null,
        shown: !document.getElementById('campaign-summary').hidden,
        bench: document.getElementById('bench-campaign').textContent,
        ds: document.getElementById('ds-id').textContent})""")


# --- 1. wrong campaign ------------------------------------------------------------------------


def test_1_fresh_loads_never_disagree_and_switch_clears_the_card(
        browser: object, daemon: Daemon, api: Api) -> None:
    a = _template_campaign(api)
    plate = next(iter(api.get(f"/api/campaigns/{a}")["plates"]))
    did = api.post(f"/api/campaigns/{a}/datasets", {"plate": plate})["id"]
    b = _template_campaign(api)  # the newest: an old page's default, racing the active one
    # 30 fresh loads: new tabs, nothing remembered (localStorage cleared before any script).
    ctx = browser.new_context(viewport={"width": 1366, "height": 900})
    ctx.add_init_script("localStorage.clear()")
    errors: list[str] = []
    took: list[float] = []
    try:
        for k in range(30):
            p = ctx.new_page()
            p.on("pageerror", lambda e: errors.append(str(e)))
            t0 = time.monotonic()
            p.goto(daemon.url, wait_until="commit")
            # Watch every frame from the start: the dropdown never disagrees with the summary.
            p.evaluate("""() => { window.__bad = []; const tick = () => {
                const s = document.getElementById('campaign-summary');
                const v = document.getElementById('campaign-select');
                if (s && v && !s.hidden && s.dataset.campaignId !== v.value)
                  window.__bad.push([v.value, s.dataset.campaignId]);
                requestAnimationFrame(tick); }; tick(); }""")
            p.wait_for_function(
                "id => document.getElementById('campaign-summary')?.dataset.campaignId === id"
                " && document.getElementById('ds-id').textContent !== '—'",
                arg=str(a), timeout=20000)
            s = _snap(p)
            assert p.evaluate("window.__bad") == [], f"load {k}"
            # The active dataset's campaign wins; the card names it and the dataset.
            assert s["sel"] == str(a) and s["bench"] == f"Campaign {a}", s
            assert s["ds"] == f"ds{did:04d}", s
            p.close()
            took.append(time.monotonic() - t0)
        print(f"\n30 fresh loads: median {sorted(took)[15]:.2f} s to the settled campaign")
        assert errors == []
    finally:
        ctx.close()
    try:
        # Switching to B while A's dataset is active: the card keeps naming A, Arm stays off.
        pg = _open(browser, daemon)
        try:
            p = pg.page
            p.wait_for_function(f"document.getElementById('campaign-select').value === '{a}'")
            p.select_option("#campaign-select", str(b))
            p.wait_for_function(
                f"document.getElementById('campaign-summary').dataset.campaignId === '{b}'")
            assert _snap(p)["bench"] == f"Campaign {a}"
            assert p.is_visible("#bench-campaign-other") and p.is_disabled("#arm-btn")
            api.post(f"/api/datasets/{did}/actions", {"action": "abort"})
            # Once it ended, a campaign switch leaves no dataset of another campaign on the card.
            p.select_option("#campaign-select", str(a))
            p.wait_for_selector("#state[data-state='aborted']", timeout=20000)
            p.select_option("#campaign-select", str(b))
            p.wait_for_function("document.getElementById('ds-id').textContent === '—'",
                                timeout=20000)
            assert _snap(p)["bench"] == f"Campaign {b}"
            p.wait_for_selector("#arm-btn:enabled", timeout=20000)
            assert pg.errors == []
        finally:
            pg.close()
    finally:
        if api.get(f"/api/datasets/{did}")["state"] == "armed":
            api.post(f"/api/datasets/{did}/actions", {"action": "abort"})


def _viewing_b_while_a_records(browser: object, daemon: Daemon, api: Api) -> tuple:
    """Campaign A with an armed dataset, a page showing campaign B (the card names A)."""
    a = _template_campaign(api)
    plate = next(iter(api.get(f"/api/campaigns/{a}")["plates"]))
    did = api.post(f"/api/campaigns/{a}/datasets", {"plate": plate})["id"]
    b = _template_campaign(api)
    pg = _open(browser, daemon)
    p = pg.page
    p.wait_for_function(f"document.getElementById('campaign-select').value === '{a}'",
                        timeout=20000)
    p.wait_for_function(f"document.getElementById('ds-id').textContent === 'ds{did:04d}'",
                        timeout=20000)
    p.select_option("#campaign-select", str(b))
    p.wait_for_function(
        f"document.getElementById('campaign-summary').dataset.campaignId === '{b}'",
        timeout=20000)
    return a, b, did, pg


def test_1_a_a_slow_campaign_choice_is_not_undone_by_a_reload(
        browser: object, daemon: Daemon, api: Api) -> None:
    """The dataset ends while the technician's switch back to its campaign is still being
    fetched: the page's reload after the end (300 ms later) must not supersede that choice
    with the campaign shown before (a fresh-clone run failed test_1 on this under load)."""
    a, b, did, pg = _viewing_b_while_a_records(browser, daemon, api)
    p = pg.page
    held: list[object] = []

    def hold_first(route: object) -> None:
        if not held:
            held.append((route, route.fetch()))  # answered now, delivered after the reload
        else:
            route.continue_()

    try:
        reloads = p.evaluate("__probe.campaignReloads")
        p.route(re.compile(rf".*/api/campaigns/{a}$"), hold_first)
        api.post(f"/api/datasets/{did}/actions", {"action": "abort"})
        p.select_option("#campaign-select", str(a))
        deadline = time.monotonic() + 20
        while not held and time.monotonic() < deadline:
            p.wait_for_timeout(50)  # route handlers run on this thread
        assert held, "the page did not fetch the campaign chosen"
        # The page saw the end and started its reload (a request for the same address waits
        # in the browser behind the held one, so it is counted by the page, not the route).
        p.wait_for_function("n => __probe.campaignReloads > n", arg=reloads,
                            timeout=20000)
        held[0][0].fulfill(response=held[0][1])
        try:
            p.wait_for_function(
                f"document.getElementById('campaign-summary').dataset.campaignId === '{a}'"
                " && document.getElementById('state').dataset.state === 'aborted'",
                timeout=20000)
        except Exception:
            raise AssertionError((_snap(p), p.evaluate("__probe.last.dataset"),
                                  p.evaluate("__probe.campaignReloads"), reloads,
                                  p.text_content("#state"), pg.errors)) from None
        assert p.input_value("#campaign-select") == str(a)
        assert pg.errors == []
    finally:
        pg.close()


def test_1_b_a_dataset_that_ended_elsewhere_returns_with_its_campaign(
        browser: object, daemon: Daemon, api: Api) -> None:
    """Aborted by a script while another campaign is shown: it leaves the card at once (the
    card never names B with A's finished dataset), and it is back when A is chosen again."""
    a, b, did, pg = _viewing_b_while_a_records(browser, daemon, api)
    p = pg.page
    try:
        api.post(f"/api/datasets/{did}/actions", {"action": "abort"})
        p.wait_for_function("document.getElementById('ds-id').textContent === '—'",
                            timeout=20000)
        assert _snap(p)["bench"] == f"Campaign {b}"
        p.wait_for_selector("#arm-btn:enabled", timeout=20000)
        p.select_option("#campaign-select", str(a))
        p.wait_for_selector("#state[data-state='aborted']", timeout=20000)
        assert p.text_content("#ds-id") == f"ds{did:04d}"
        assert _snap(p)["bench"] == f"Campaign {a}"
        assert pg.errors == []
    finally:
        pg.close()


def test_1_c_a_token_is_pasted_into_the_banner_and_a_refused_one_says_so(
        browser: object, daemon: Daemon, api: Api) -> None:
    """Opened without ?token=: the banner asks for one; a wrong one is refused in words (401)
    and creates nothing; the right one, pasted, lets the page create a campaign."""
    ctx = browser.new_context(viewport={"width": 1366, "height": 900})
    try:
        p = ctx.new_page()
        p.goto(daemon.base + "/")
        p.wait_for_selector("#banner-token:not([hidden])", timeout=20000)
        assert "No access token" in p.text_content("#banner-token-text")
        p.wait_for_function(
            "document.querySelector('input[name=\"imu.serial\"]').value !== ''", timeout=20000)
        before = len(api.get("/api/campaigns"))
        p.fill("#token-input", "not-the-token")
        p.click("#token-use")
        assert p.is_hidden("#banner-token")
        p.click("#new-campaign summary")
        p.click("#create-campaign")
        p.wait_for_selector("#banner-token:not([hidden])", timeout=20000)
        assert "refused this tab's token" in p.text_content("#banner-token-text")
        assert "401" in p.text_content("#banner-token-text")
        assert len(api.get("/api/campaigns")) == before
        p.fill("#token-input", daemon.token)
        p.click("#token-use")
        assert p.is_hidden("#banner-token")
        p.click("#create-campaign")
        p.wait_for_function(f"() => document.getElementById('campaign-select').options.length"
                            f" > {before + 1}", timeout=20000)
        assert len(api.get("/api/campaigns")) == before + 1
        assert p.is_hidden("#banner-token")
        assert p.evaluate("Object.keys(localStorage).some(k => k.includes('token'))") is False
    finally:
        ctx.close()


def _hold_next_poll(p: object, did: int, state: str) -> tuple:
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


def test_1_d_an_older_answer_never_turns_the_card_back(
        browser: object, daemon: Daemon, api: Api) -> None:
    """A GET of the dataset sent while it was armed, answered after the events of 'locked'
    and the start rest: the card must stay at ready (under load a CI run read "Hold still"
    after the page had shown ready: the 1 s poll's older answer had turned it back)."""
    a = _template_campaign(api)
    plate = next(iter(api.get(f"/api/campaigns/{a}")["plates"]))
    did = api.post(f"/api/campaigns/{a}/datasets", {"plate": plate})["id"]
    pg = _open(browser, daemon)
    p = pg.page
    try:
        p.wait_for_function(f"document.getElementById('ds-id').textContent === 'ds{did:04d}'"
                            " && document.getElementById('state').dataset.state === 'armed'",
                            timeout=30000)
        p.evaluate("""() => { window.__states = [];
            new MutationObserver(() => window.__states.push(
                document.getElementById('state').dataset.state)).observe(
                document.getElementById('state'), {attributes: true}); }""")
        route, armed = _hold_next_poll(p, did, "armed")  # delivered after ready
        api.post(f"/api/datasets/{did}/actions", {"action": "locked"})
        p.wait_for_selector("#state[data-state='ready']", timeout=30000)  # from the events
        path = f"/api/datasets/{did}"
        answered = p.evaluate("path => __probe.answers[path] ?? 0", path)
        route.fulfill(response=armed)
        p.wait_for_function("([path, n]) => (__probe.answers[path] ?? 0) > n",
                            arg=[path, answered], timeout=30000)
        p.evaluate("() => new Promise((r) => setTimeout(r, 300))")
        states = p.evaluate("window.__states")
        after = states[states.index("ready"):]
        assert not {"armed", "plate_start"} & set(after), states
        assert p.get_attribute("#state", "data-state") == "ready"
        assert "Unlock and move" in p.inner_text("#next-action")
        assert pg.errors == []
    finally:
        pg.close()
        if api.get(f"/api/datasets/{did}")["state"] not in ("aborted", "complete", "rejected"):
            api.post(f"/api/datasets/{did}/actions", {"action": "abort"})


def test_1_e_a_late_answer_does_not_bring_back_a_dataset_set_aside(
        browser: object, daemon: Daemon, api: Api) -> None:
    """Campaign B shown while A's dataset is armed; the poll's GET of it, sent while armed, is
    answered after the abort had set it aside: the card must stay empty and name B (a loaded
    run read "Campaign A" there: the older answer was compared with the empty card only)."""
    a, b, did, pg = _viewing_b_while_a_records(browser, daemon, api)
    p = pg.page
    try:
        route, armed = _hold_next_poll(p, did, "armed")  # delivered after the abort
        api.post(f"/api/datasets/{did}/actions", {"action": "abort"})
        p.wait_for_function("document.getElementById('ds-id').textContent === '—'",
                            timeout=20000)
        p.evaluate("""() => { window.__ids = [];
            new MutationObserver(() => window.__ids.push(
                document.getElementById('ds-id').textContent)).observe(
                document.getElementById('ds-id'), {childList: true, characterData: true,
                                                   subtree: true}); }""")
        path = f"/api/datasets/{did}"
        answered = p.evaluate("path => __probe.answers[path] ?? 0", path)
        route.fulfill(response=armed)
        p.wait_for_function("([path, n]) => (__probe.answers[path] ?? 0) > n",
                            arg=[path, answered], timeout=30000)
        p.evaluate("() => new Promise((r) => setTimeout(r, 300))")
        ids = p.evaluate("window.__ids")  # every text the card's dataset id took meanwhile
        assert set(ids) <= {"—"} and _snap(p)["ds"] == "—", ids
        assert _snap(p)["bench"] == f"Campaign {b}"
        # Set aside, not lost: choosing A again shows it, aborted.
        p.select_option("#campaign-select", str(a))
        p.wait_for_selector("#state[data-state='aborted']", timeout=20000)
        assert p.text_content("#ds-id") == f"ds{did:04d}"
        assert pg.errors == []
    finally:
        pg.close()


# --- 2. a first campaign that records; 4. one name; 7. focus and Abort confirmation ------------


def test_2_4_7_campaign_from_the_form_records_without_edits(page: Page, api: Api) -> None:
    p = page.page
    p.wait_for_function(
        "document.querySelector('input[name=\"imu.serial\"]').value !== ''", timeout=15000)
    before = {c["id"] for c in api.get("/api/campaigns")}
    p.click("#new-campaign summary")
    assert p.input_value('input[name="sample_rate_hz"]') == str(float(RATE)).rstrip("0").rstrip(".")
    p.click("#create-campaign")  # no edit at all
    p.wait_for_function(
        "ids => { const v = document.getElementById('campaign-select').value;"
        " return v !== '' && !ids.includes(Number(v)); }", arg=sorted(before), timeout=20000)
    cid = int(p.input_value("#campaign-select"))
    assert api.get(f"/api/campaigns/{cid}")["sample_rate_hz"] == float(RATE)
    # The info banner floats: it does not push the bench down.
    assert p.evaluate("getComputedStyle(document.getElementById('banner-error')).position") \
        == "fixed"
    assert p.is_hidden("#arm-reason")
    p.focus("#arm-btn")
    p.keyboard.press("Enter")  # 7: by keyboard
    p.wait_for_selector("#state[data-state='armed']", timeout=20000)
    ds = api.get(f"/api/campaigns/{cid}")["datasets"][-1]
    name = f"ds{ds['id']:04d}"
    # 7: the focus moved to the next action, not to the page body.
    assert p.evaluate("document.activeElement.id") == "act-locked"
    # 4: one name on the card, in the table and in the download.
    assert p.text_content("#ds-id") == name
    p.wait_for_function(
        "n => [...document.querySelectorAll('#datasets-table tbody tr td:first-child')]"
        ".some(td => td.textContent === n)", arg=name, timeout=20000)
    link = p.locator("#datasets-table tbody tr", has_text=name).locator("a")
    assert link.get_attribute("download") == f"{name}.csv"
    # 7: Abort asks for a confirmation on the same button.
    p.click("#act-abort")
    assert p.inner_text("#act-abort") == "Confirm abort"
    p.wait_for_timeout(300)
    assert api.get(f"/api/datasets/{ds['id']}")["state"] == "armed"
    p.click("#act-abort")
    p.wait_for_selector("#state[data-state='aborted']", timeout=20000)
    # 2: a campaign for another rate shows the mismatch before Arm, and Arm is disabled.
    other = _template_campaign(api, sample_rate_hz=100.0)
    p.focus("#campaign-select")  # the list refreshes when the technician goes to it
    p.select_option("#campaign-select", str(other))
    p.wait_for_selector("#arm-reason:not([hidden])", timeout=20000)
    assert "100 Hz" in p.inner_text("#arm-reason") and f"{RATE} Hz" in p.inner_text("#arm-reason")
    assert p.is_disabled("#arm-btn")


def test_2_a_late_campaign_list_does_not_undo_a_new_campaign(
        browser: object, daemon: Daemon, api: Api) -> None:
    """The page's first GET /api/campaigns is held until the technician has created a campaign:
    that list, older than the creation, must neither select an older campaign nor drop the new
    one from the dropdown (CI failed once on this race under load)."""
    _template_campaign(api)  # an older campaign the stale list would fall back to
    ctx = browser.new_context(viewport={"width": 1366, "height": 900})
    held: list[object] = []
    first = [True]

    def hold_first_list(route: object) -> None:
        if route.request.method == "GET" and first[0]:
            first[0] = False
            held.append((route, route.fetch()))  # answered now, delivered later: a stale list
        else:
            route.continue_()

    try:
        p = ctx.new_page()
        errors: list[str] = []
        p.on("console", lambda m: errors.append(m.text) if m.type == "error" else None)
        p.route(re.compile(r".*/api/campaigns$"), hold_first_list)
        p.goto(daemon.url)
        p.wait_for_function(
            "document.querySelector('input[name=\"imu.serial\"]').value !== ''", timeout=15000)
        deadline = time.monotonic() + 15
        while not held and time.monotonic() < deadline:
            p.wait_for_timeout(50)  # the route handler's fetch completes on this thread
        assert len(held) == 1, "the page's first campaign list was not requested"
        before = sorted(c["id"] for c in api.get("/api/campaigns"))
        p.click("#new-campaign summary")
        p.click("#create-campaign")
        p.wait_for_function(
            "ids => { const v = document.getElementById('campaign-select').value;"
            " return v !== '' && !ids.includes(Number(v)) &&"
            " document.getElementById('campaign-summary')?.dataset.campaignId === v; }",
            arg=before, timeout=20000)
        new_id = p.input_value("#campaign-select")
        with p.expect_request_finished(lambda r: r.url.endswith("/api/campaigns")):
            held[0][0].fulfill(response=held[0][1])
        # Let the page act on the stale answer (and fetch whatever it would select).
        p.evaluate("() => new Promise((r) => setTimeout(r, 500))")
        assert p.input_value("#campaign-select") == new_id
        assert p.evaluate("document.getElementById('campaign-summary').dataset.campaignId") \
            == new_id
        assert new_id in p.eval_on_selector_all(
            "#campaign-select option", "os => os.map(o => o.value)")
        assert errors == []
    finally:
        ctx.close()


# --- 3. history; 4. names in the certificate ---------------------------------------------------


def test_3_4_results_and_certificate_survive_a_reload(
        browser: object, daemon: Daemon, api: Api, solved: dict) -> None:
    cid, sid = solved["cid"], solved["sid"]
    _template_campaign(api)  # a newer campaign: the link must win over the default choice
    pg = _open(browser, daemon, f"#/solve/{sid}")
    try:
        p = pg.page
        p.wait_for_selector(f"#results[data-solve-id='{sid}']:not([hidden])", timeout=15000)
        p.wait_for_function(
            "id => document.getElementById('campaign-summary').dataset.campaignId === id",
            arg=str(cid), timeout=20000)
        p.wait_for_timeout(1000)  # a late default choice would replace it now
        assert p.get_attribute("#results", "data-solve-id") == str(sid)
        assert p.input_value("#campaign-select") == str(cid)
        p.click("#cert-draft")
        p.wait_for_selector("#cert-list tr[data-status='draft']", timeout=20000)
        number = p.inner_text("#cert-list tr td:first-child")
        p.reload()
        p.wait_for_selector(f"#results[data-solve-id='{sid}']:not([hidden])", timeout=15000)
        p.wait_for_selector("#cert-list tr[data-status='draft']", timeout=20000)
        assert p.inner_text("#cert-list tr td:first-child") == number
        assert "#/solve/" in p.url
        # The history lists the solve with its result download and certificate.
        row = p.locator("#history-solves tbody tr", has_text=f"Solve {sid}")
        row.wait_for(timeout=20000)
        assert number in row.inner_text()
        href = row.locator("a", has_text="result.json").get_attribute("href")
        status, body, _ = api.raw(href)
        assert status == 200 and json.loads(body)["format"] == "benchd-result/1"
        # 4: the datasets table and the certificate name the datasets alike.
        names = p.eval_on_selector_all("#datasets-table tbody tr td:first-child",
                                       "els => els.map(e => e.textContent)")
        _, cert, _ = api.raw(f"/api/solves/{sid}/certificate.html")
        assert sorted(set(re.findall(r"ds\d{4}", cert.decode()))) == sorted(names)
        p.locator("#solve").scroll_into_view_if_needed()
        p.evaluate("document.getElementById('solve').scrollIntoView()")
        page_shot(pg, "doc-results", full_page=False)  # docs/img/results.png
        assert pg.errors == []
    finally:
        pg.close()
    # A fresh browser on the campaign's link shows its latest done solve without a click.
    pg = _open(browser, daemon, f"#/campaign/{cid}")
    try:
        pg.page.wait_for_selector("#results:not([hidden])", timeout=15000)
        assert int(pg.page.get_attribute("#results", "data-solve-id")) >= sid
        assert pg.errors == []
    finally:
        pg.close()
    assert {s["id"] for s in api.get("/api/solves")} >= {sid}
    assert {c["id"] for c in api.get("/api/campaigns")} >= {cid}
    assert len(api.get(f"/api/datasets?campaign_id={cid}")) == len(names)


def page_shot(pg: Page, name: str, full_page: bool = True) -> None:
    ARTIFACTS.mkdir(exist_ok=True)
    pg.page.screenshot(path=str(ARTIFACTS / f"{name}.png"), full_page=full_page)


# --- 5. plots; 6. readability ------------------------------------------------------------------


def test_5_6_plots_and_readability(browser: object, daemon: Daemon, solved: dict,
                                   invalid: dict) -> None:
    pg = _open(browser, daemon, f"#/solve/{solved['sid']}")
    try:
        p = pg.page
        p.wait_for_selector("#results:not([hidden])", timeout=15000)
        p.wait_for_function("__probe.trace('plot-gyro')?.updates > 3", timeout=15000)
        # 5: the live gyro axis has several distinct tick labels, not a single "0".
        # (The first redraws hold a point or two: wait for a 20 s window's worth of data.)
        p.wait_for_function("__probe.trace('plot-gyro').t.length > 20", timeout=15000)
        # Every redraw for 3 s, not one that happens to pass: at rest the gyro spans about
        # +-0.004 deg/s, and uPlot's own increment (0.005) left a lone "0" in 1728 of 2844 looks
        # every 20 ms (plots.js ySplits steps down until two labels fit; docs/reliability.md).
        seen = p.evaluate("""() => new Promise((done) => {
            const u = __probe.trace('plot-gyro').plot, seen = [];
            const id = setInterval(() => seen.push([...(u.axes[1]._values ?? [])]), 20);
            setTimeout(() => { clearInterval(id); done(seen); }, 3000); })""")
        assert len(seen) > 10, seen
        lone = [v for v in seen if len({t for t in v if t}) < 2]
        assert lone == [], (len(lone), len(seen), lone[:3])
        assert "--" not in p.inner_text("#results") and "--" not in p.inner_text("#bench")
        # 5: velocity residuals on a log axis, every "after" bar drawn (positive).
        distr = p.evaluate("__probe.plot('plot-res-vel').scales.y.distr")
        assert distr == 3
        after = p.evaluate("__probe.plot('plot-res-vel').data[2]")
        assert all(v is not None and v > 0 for v in after)
        assert "in-sample" in p.inner_text("#validation-title")
        # 6: names in words, grouped, µg, U (k=2), the header kept visible, digits sensible.
        cells = p.eval_on_selector_all("#params-table tbody td",
                                       "els => els.map(e => e.textContent)")
        assert not [c for c in cells if re.fullmatch(r"\w+\.\w+\.\w+", c)]
        assert any("µg" in c for c in cells) and not any(re.search(r"\bug\b", c) for c in cells)
        # At most 4 significant digits (the old table printed 0.000 and 1234.567).
        nums = [c for c in cells if re.fullmatch(r"-?\d+(\.\d+)?", c)]
        assert nums and all(len(c.lstrip("-").replace(".", "").lstrip("0")) <= 4 for c in nums)
        assert "U (k=2)" in p.inner_text("#params-table thead")
        assert p.evaluate(
            "getComputedStyle(document.querySelector('#params-table thead th')).position"
        ) == "sticky"
        # 6: readable from 2 m: a big countdown, no device URL in the stillness card.
        # Set and read in one script: the page's next live update rewrites data-resting
        # (it did between two evaluate calls on a loaded host: 27.2 px, the moving size).
        assert p.evaluate("""(() => { const e = document.querySelector('.countdown');
            e.dataset.resting = 'true';
            return parseFloat(getComputedStyle(e).fontSize); })()""") >= 32
        assert "://" not in p.inner_text(".still")
        words = p.evaluate("import('/js/protocol.js').then(m => m.humanDuration(2714.9))")
        assert words == "45 min 14 s"
        p.set_viewport_size({"width": 800, "height": 1280})
        # One script again, or a live update could rewrite the text before it is measured.
        h = p.evaluate("(() => { const e = document.getElementById('state');"
                       " e.textContent = 'PLATE START';"
                       " return e.getBoundingClientRect().height /"
                       " parseFloat(getComputedStyle(e).fontSize); })()")
        assert h < 1.8, f"'PLATE START' wraps ({h:.2f} lines of font size)"
        page_shot(pg, "bench-tablet", full_page=False)
        # 6: the NOT VALID solve: verdict first, "not determined", one observability sentence.
        p.goto(daemon.base + f"/#/solve/{invalid['sid']}")
        p.wait_for_selector(f"#results[data-solve-id='{invalid['sid']}']:not([hidden])",
                            timeout=15000)
        assert p.get_attribute("#res-verdict", "data-verdict") == "not determined"
        assert "NOT DETERMINED" in p.inner_text("#res-verdict")
        assert "16 parameter combinations" in p.inner_text("#res-reasons")
        assert p.locator("#params-table tr[data-determined='false']").count() == 1
        assert "not determined" in p.inner_text("#params-table tr[data-determined='false']")
        sentence = p.inner_text("#res-obs-sentence")
        assert sentence.startswith("16 combination(s)") and sentence.count(".") <= 3
        assert p.evaluate("document.querySelector('#res-obs details').open") is False
        assert p.locator("#res-obs-list li").count() == 16
        quality = p.inner_text("#res-quality")
        for needle in ("Outlier ds0003", "excluded from the fit", "the fit used the measured",
                       "normal gravity, not surveyed"):
            assert needle in quality, needle
        assert pg.errors == []
    finally:
        pg.close()


# --- 7. flow: tablet columns, dark mode --------------------------------------------------------


def test_7_tablet_columns_and_dark_mode(browser: object, daemon: Daemon, solved: dict) -> None:
    pg = _open(browser, daemon, f"#/campaign/{solved['cid']}",
               viewport={"width": 800, "height": 1280}, has_touch=True, color_scheme="dark")
    try:
        p = pg.page
        p.wait_for_selector("#datasets-table tbody tr", timeout=15000)
        clip = p.evaluate("""(() => { const t = document.getElementById('datasets-table');
            return t.scrollWidth - t.parentElement.clientWidth; })()""")
        assert clip <= 0, f"datasets table clipped by {clip} px on the tablet"
        bg = p.evaluate("getComputedStyle(document.body).backgroundColor")
        rgb = [int(x) for x in re.findall(r"\d+", bg)[:3]]
        assert sum(rgb) < 150, f"dark preference ignored: {bg}"
        assert pg.errors == []
    finally:
        pg.close()


# --- 8. the certificate ------------------------------------------------------------------------


def _issue(api: Api, sid: int) -> dict:
    c = api.post(f"/api/solves/{sid}/certificates")
    api.post(f"/api/certificates/{c['id']}/review")
    return api.post(f"/api/certificates/{c['id']}/issue")


def test_8_printed_certificate_has_its_id_and_page_n_of_N_on_every_page(
        browser: object, daemon: Daemon, api: Api, solved: dict, invalid: dict) -> None:
    cert = _issue(api, solved["sid"])
    assert cert["status"] == "issued" and cert["valid"]
    pg = _open(browser, daemon)
    try:
        p = pg.page
        p.goto(daemon.base + f"/api/certificates/{cert['id']}/certificate.html")
        page_shot(pg, "doc-certificate", full_page=False)  # docs/img/certificate.png
        html = p.content()
        # Imported datasets carry no measurement date: said so, not the import instant.
        assert "imported from a campaign file without measurement dates" in html
        assert "Temperature</td><td>not recorded" in html
        pages = _pdf_pages(p.pdf(format="A4"))
        assert len(pages) >= 2
        for i, text in enumerate(pages, 1):
            assert cert["number"] in text, f"page {i} lacks the certificate number"
            assert f"page {i} of {len(pages)}" in text, f"page {i}: {text[:200]}"
            assert "NOT VALID" not in text
        # The server's PDF (headless Chromium --print-to-pdf) carries the same.
        status, body, headers = api.raw(f"/api/certificates/{cert['id']}/certificate.pdf")
        assert status == 200 and headers["content-type"] == "application/pdf"
        server_pages = _pdf_pages(body)
        for i, text in enumerate(server_pages, 1):
            assert cert["number"] in text and f"page {i} of {len(server_pages)}" in text
        # A NOT VALID solve yields only a draft, marked with its reasons on every page.
        bad = api.post(f"/api/solves/{invalid['sid']}/certificates")
        assert bad["valid"] is False
        p.goto(daemon.base + f"/api/certificates/{bad['id']}/certificate.html")
        html = p.content()
        for needle in ("Outlying datasets", "measured from the rests", "not determined",
                       "9.796120 m/s²"):
            assert needle in html, needle
        bad_pages = _pdf_pages(p.pdf(format="A4"))
        for i, text in enumerate(bad_pages, 1):
            flat = " ".join(text.split())
            assert "NOT VALID AS A CALIBRATION" in flat, f"page {i} lacks the marking"
            assert "16 parameter combinations" in flat, f"page {i} lacks the reason"
            assert f"page {i} of {len(bad_pages)}" in flat
        page_shot(pg, "certificate-not-valid", full_page=False)
    finally:
        pg.close()


def test_9_thermal_coefficients_stay_out_of_the_parameter_table(
        browser: object, daemon: Daemon, api: Api, solved: dict) -> None:
    """A result with temperature coefficients (issue 14): its 30 extra ``parameters``
    entries (``NAME.k1``) are not rows of the calibration table; the quality list says how
    many are determined and where they are."""
    from benchd.storage import Storage

    r = dict(api.get(f"/api/solves/{solved['sid']}")["result"])
    block = {n: {"value": 1.0, "sigma": 0.1, "unit": "ppm/degC", "determined": n != "gyro.bias.x"}
             for n in PARAM_NAMES}
    r["thermal"] = {"order": 1, "reference_temp_c": 25.0, "span_c": 30.0,
                    "coefficients": {"k1": block}, "notes": []}
    r["parameters"] = list(r["parameters"]) + [
        {"name": f"{n}.k1", "unit": "ppm/degC", "estimate": 1.0, "sigma": 0.1,
         "determined": True} for n in PARAM_NAMES]
    st = Storage(f"sqlite:///{daemon.data_dir / 'benchd.sqlite'}", data_dir=daemon.data_dir)
    try:
        src = st.get_solve(solved["sid"])
        sid = st.create_solve(solved["cid"], options=src["options"], inputs=src["inputs"],
                              software_version="test")["id"]
        st.update_solve(sid, status="done", result=r, finished_at=time.time())
    finally:
        st.close()
    pg = _open(browser, daemon, f"#/solve/{sid}")
    try:
        p = pg.page
        p.wait_for_selector(f"#results[data-solve-id='{sid}']:not([hidden])", timeout=15000)
        rows = p.locator("#params-table tbody tr:not(.group)").count()
        assert rows == 30
        quality = p.inner_text("#res-quality")
        assert "Temperature coefficients k1 (T0 = 25" in quality
        assert "29 of 30 determined" in quality
        assert pg.errors == []
    finally:
        pg.close()
