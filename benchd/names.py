"""One name per thing, used by the API, the page and the certificate alike.

A dataset is ``ds0037`` everywhere (bench card, datasets table, CSV download ``ds0037.csv``,
the solve's inputs and residuals, the certificate).  A campaign is "Campaign 3" unless it was
given a name.  The verdict of a result is its ``quality.verdict`` (benchd-result/1 since the
solver-trust work); older results lack it, so it is derived from what they do carry.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

VERDICTS = ("ok", "suspect", "not determined")


def dataset_name(dataset_id: int) -> str:
    return f"ds{int(dataset_id):04d}"


def campaign_label(c: Mapping[str, Any]) -> str:
    name = (c.get("name") or "").strip()
    return name or f"Campaign {c.get('id')}"


def verdict_of(result: Mapping[str, Any]) -> tuple[str, list[str]]:
    """(verdict, reasons).  A result without ``quality`` gets a verdict derived from its
    convergence flag and observability list, with a reason saying so."""
    q = result.get("quality")
    if isinstance(q, Mapping) and q.get("verdict") in VERDICTS:
        return str(q["verdict"]), [str(r) for r in q.get("reasons") or []]
    reasons: list[str] = []
    verdict = "ok"
    if result.get("converged") is False:
        verdict = "suspect"
        reasons.append(str(result.get("message") or "the solve did not converge"))
    unobs = list(result.get("unobservable") or [])
    if unobs:
        verdict = "not determined"
        reasons.append(f"{len(unobs)} parameter combination(s) are not observable from "
                       "these datasets")
    if verdict != "ok":
        reasons.append("verdict derived by benchd: this result file predates quality "
                       "verdicts")
    return verdict, reasons
