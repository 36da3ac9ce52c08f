"""Certificate page: 17025 section 7.8 contents, parameters in human units, escaping."""

from __future__ import annotations

import re
from datetime import UTC, datetime

import numpy as np
from helpers.documents import certificate_inputs

from benchd.certificate import cal_vector, certificate_id, parameter_rows, render_certificate
from solver.model import PARAM_NAMES


def test_parameter_rows_are_human_units_of_the_vectors():
    truth, sigma, result, _, _ = certificate_inputs()
    rows = parameter_rows(result["initial_calibration"], result["calibration"], result["sigma"])
    assert [r["name"] for r in rows] == list(PARAM_NAMES)
    np.testing.assert_allclose([r["estimate"] for r in rows], truth.human(), rtol=1e-12)
    np.testing.assert_allclose(cal_vector(result["sigma"]), sigma, rtol=1e-15)
    gs = rows[PARAM_NAMES.index("gyro.scale.x")]
    assert gs["unit"] == "ppm"
    assert abs(gs["estimate"] - (truth.gyro_matrix[0, 0] - 1.0) * 1e6) < 1e-6
    assert all(r["expanded"] == 2.0 * r["sigma"] for r in rows)


def test_page_has_the_17025_contents_and_escapes_input():
    truth, _, result, campaign, datasets = certificate_inputs()
    result["quality"] = {"verdict": "ok", "reasons": [], "chi2_p_value": 0.4}
    lab = {"name": "Nav Lab", "address": "Bench 2", "customer": "ACME & Co",
           "authorised_by": "J. Doe, head of lab"}
    cert = {"number": certificate_id(7, 12) + "-1", "status": "issued",
            "created_at": 1.7e9, "created_by": "alice", "reviewed_at": 1.7e9 + 60,
            "reviewed_by": "bob", "issued_at": datetime(2026, 1, 2, tzinfo=UTC).timestamp(),
            "issued_by": "carol", "supersedes": {"number": "BENCHD-C7-S11-1",
                                                 "issued_at": 1.6e9}}
    page = render_certificate(solve={"id": 12, "options": {"mode": "gauss-newton"},
                                     "finished": 1.7e9},
                              campaign=campaign, datasets=datasets, result=result, lab=lab,
                              cert=cert)
    cid = cert["number"]
    assert page.count(cid) >= 3  # title, screen header, every printed page's margin box
    for needle in ("Calibration certificate", "Nav Lab", "ACME &amp; Co", "SN&lt;42&gt;",
                   "gauss-newton", "2026-01-02", "latitude 35.7", "χ²/dof 0.930",
                   "weakly observable", "Traceability", "J. Doe, head of lab",
                   "coverage factor k = 2", "<svg", "reproduced except in full",
                   "2023-11-14", "31.0 °C mean, 29.5 to 33.0 °C", "alice", "bob", "carol",
                   "BENCHD-C7-S11-1", "Uncertainty budget", "log scale",
                   'counter(page) " of " counter(pages)', "angle random walk 0.01 °/√h",
                   "Gyroscopes — misalignment", "x axis, y input", "µg"):
        assert needle in page, needle
    assert "SN<42>" not in page and "arw_deg_per_sqrt_h" not in page
    assert "converged True" not in page and "page 1 of 1" not in page
    assert "NOT VALID" not in page
    for d in datasets:
        assert d["sha256"] in page
    # One table row per parameter, in words, grouped: 8 group rows and 30 parameter rows.
    assert page.count("<td class='g'") == 8
    assert len(re.findall(r"<tr><td>[xyz] axis", page)) == 30


def test_not_valid_undetermined_and_imported_datasets():
    _, _, result, campaign, datasets = certificate_inputs()
    result["quality"] = {"verdict": "suspect", "reasons": ["chi2 p-value 1e-9 < 0.001"]}
    result["sigma"]["gyro"]["quadratic"][0] = None
    result["parameters"] = [{"name": n, "determined": n != "gyro.quadratic.x"}
                            for n in PARAM_NAMES]
    for d in datasets:
        d["measured_from"] = d["measured_to"] = d["temperature"] = None
    page = render_certificate(solve={"id": 3, "options": {}}, campaign=campaign,
                              datasets=datasets, result=result, lab={"name": "L"})
    # The banner and the @page footer (every printed page) carry the marking and reason.
    assert page.count("NOT VALID AS A CALIBRATION") == 2
    assert page.count("chi2 p-value 1e-9") == 2
    assert "not determined" in page
    assert "3 dataset(s) imported from a campaign file without measurement dates" in page
    assert "Temperature</td><td>not recorded" in page
    assert "PREVIEW — not issued" in page
