"""The technician's page against issue 12's problems 3 to 9 (results and the certificate
across a reload, plots, tablet and dark layouts, the printed certificate, thermal
coefficients), in Debian's Chromium via Playwright against a real `benchd serve` on the
simulated IMU (tests/helpers/page_daemon.py).  One daemon, one browser and one imported,
solved campaign serve the whole module; a NOT VALID solve (16 unobservable directions, one
parameter not determined) is written into the daemon's database the way the solve worker
writes one.
"""

from __future__ import annotations

import io
import json
import re
import time

import pytest
from helpers.browser import ARTIFACTS, Page
from helpers.files import standard_campaign_zip
from helpers.page_daemon import (  # noqa: F401  (page_api, page_daemon: the api and daemon fixtures)
    Api,
    open_page,
    page_api,
    page_daemon,
    template_campaign,
)
from helpers.serve import Daemon

from solver.io.result import vector_to_cal_dict
from solver.model import PARAM_NAMES

pypdf = pytest.importorskip("pypdf", reason="pip install pypdf")


def _multipart(name: str, data: bytes) -> tuple[bytes, str]:
    b = "----benchdtest"
    body = (f"--{b}\r\nContent-Disposition: form-data; name=\"file\"; filename=\"{name}\"\r\n"
            "Content-Type: application/zip\r\n\r\n").encode() + data + f"\r\n--{b}--\r\n".encode()
    return body, f"multipart/form-data; boundary={b}"


@pytest.fixture(scope="module")
def solved(api: Api, tmp_path_factory: pytest.TempPathFactory) -> dict:
    """An imported standard campaign, solved (Gauss-Newton), and its ids."""
    body, ctype = _multipart("campaign.zip", standard_campaign_zip(tmp_path_factory.mktemp("zip")))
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
        sid = st.create_solve(solved["cid"], options=src.options, inputs=src.inputs,
                              software_version="test").id
        st.update_solve(sid, status="done", result=r, finished_at=time.time())
    finally:
        st.close()
    return {"cid": solved["cid"], "sid": sid}


def _pdf_pages(data: bytes) -> list[str]:
    return [p.extract_text() or "" for p in pypdf.PdfReader(io.BytesIO(data)).pages]


def test_3_4_results_and_certificate_survive_a_reload(
        browser: object, daemon: Daemon, api: Api, solved: dict) -> None:
    cid, sid = solved["cid"], solved["sid"]
    template_campaign(api)  # a newer campaign: the link must win over the default choice
    pg = open_page(browser, daemon, f"#/solve/{sid}")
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
    pg = open_page(browser, daemon, f"#/campaign/{cid}")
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


def test_5_6_plots_and_readability(browser: object, daemon: Daemon, solved: dict,
                                   invalid: dict) -> None:
    pg = open_page(browser, daemon, f"#/solve/{solved['sid']}")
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


def test_7_tablet_columns_and_dark_mode(browser: object, daemon: Daemon, solved: dict) -> None:
    pg = open_page(browser, daemon, f"#/campaign/{solved['cid']}",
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


def _issue(api: Api, sid: int) -> dict:
    c = api.post(f"/api/solves/{sid}/certificates")
    api.post(f"/api/certificates/{c['id']}/review")
    return api.post(f"/api/certificates/{c['id']}/issue")


def test_8_printed_certificate_has_its_id_and_page_n_of_N_on_every_page(
        browser: object, daemon: Daemon, api: Api, solved: dict, invalid: dict) -> None:
    cert = _issue(api, solved["sid"])
    assert cert["status"] == "issued" and cert["valid"]
    pg = open_page(browser, daemon)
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
        sid = st.create_solve(solved["cid"], options=src.options, inputs=src.inputs,
                              software_version="test").id
        st.update_solve(sid, status="done", result=r, finished_at=time.time())
    finally:
        st.close()
    pg = open_page(browser, daemon, f"#/solve/{sid}")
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
