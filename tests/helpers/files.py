"""Files the daemon tests check or hand to the daemon: a file's sha256, simulated campaigns
as the zips that ``POST /api/campaigns/import`` takes."""

from __future__ import annotations

import dataclasses
import hashlib
import io
import shutil
import tempfile
import zipfile
from pathlib import Path


def sha256(path: str) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def small_campaign_zip(n_datasets: int = 3) -> bytes:
    """The first ``n_datasets`` of a simulated standard campaign (seed 5, 50 Hz), zipped with
    its directory layout."""
    from solver.io.campaign import write_campaign
    from solver.simulator import simulate_campaign

    sim = simulate_campaign("standard", seed=5, rate_hz=50.0)
    camp = dataclasses.replace(sim.campaign, datasets=sim.campaign.datasets[:n_datasets])
    root = write_campaign(Path(tempfile.mkdtemp(prefix="benchd-zip-")) / "c", camp)
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", zipfile.ZIP_DEFLATED) as zf:
        for p in sorted(root.rglob("*")):
            zf.writestr(p.relative_to(root).as_posix(), p.read_bytes())
    return buf.getvalue()


def standard_campaign_zip(tmp: Path) -> bytes:
    """A whole simulated standard campaign (seed 7, 50 Hz), written under ``tmp`` (removed
    again) and zipped flat."""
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
