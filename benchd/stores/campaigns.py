"""Campaigns (and the IMU each names): the campaign.json document without ``datasets``,
checked with the solver's own parser and against size limits before it is stored, so the
daemon accepts exactly what ``benchd solve`` accepts.  Campaigns are lab-wide: any bench
reads them."""

from __future__ import annotations

import json
from collections.abc import Iterable, Mapping
from typing import TYPE_CHECKING, Any

from sqlalchemy import Connection, func, insert, select

from benchd import schema as S
from benchd.stores.audit import AuditStore
from benchd.stores.datasets import DatasetStore
from benchd.stores.db import Database, new_id, now_or, row_dict
from benchd.stores.errors import InvalidInput, NotFound
from benchd.stores.imus import ImuStore
from benchd.stores.rows import CampaignDetail, CampaignRow

if TYPE_CHECKING:
    from solver.io.campaign_header import CampaignHeader

# Limits of a stored campaign document (campaign.json without datasets): a spec is stored
# once and returned by every GET /api/campaigns, so it must stay small and serializable.
SPEC_KEYS = frozenset({"format", "name", "imu", "site", "sample_kind", "sample_rate_hz",
                       "plates", "noise", "initial_calibration", "datasets"})
MAX_SPEC_DEPTH = 16
MAX_SPEC_BYTES = 256 << 10
MAX_EXTRA_KEYS = 32
MAX_KEY_CHARS = 100


def _depth_and_keys(v: Any, where: str, depth: int = 1) -> int:
    """The nesting depth of a JSON value (iteratively bounded: never recurses past the
    limit); raises InvalidInput naming the path where it is too deep or a key is bad."""
    if depth > MAX_SPEC_DEPTH:
        raise InvalidInput(f"{where}: nested deeper than {MAX_SPEC_DEPTH} levels")
    if isinstance(v, Mapping):
        deepest = depth
        for k, x in v.items():
            if not isinstance(k, str) or len(k) > MAX_KEY_CHARS:
                raise InvalidInput(f"{where}: key {str(k)[:40]!r}... is not a string of at most "
                                   f"{MAX_KEY_CHARS} characters")
            deepest = max(deepest, _depth_and_keys(x, f"{where}.{k}", depth + 1))
        return deepest
    if isinstance(v, (list, tuple)):
        deepest = depth
        for i, x in enumerate(v):
            deepest = max(deepest, _depth_and_keys(x, f"{where}[{i}]", depth + 1))
        return deepest
    return depth


def check_spec_limits(doc: Mapping[str, Any], where: str = "campaign") -> None:
    """Depth, size and unknown keys of a campaign document, checked before it is stored:
    at most MAX_EXTRA_KEYS keys beyond the campaign.json fields, nesting at most
    MAX_SPEC_DEPTH levels, at most MAX_SPEC_BYTES as JSON."""
    extra = sorted(str(k) for k in doc if k not in SPEC_KEYS)
    if len(extra) > MAX_EXTRA_KEYS:
        raise InvalidInput(f"{where}: {len(extra)} unknown keys (e.g. {extra[:3]}); at most "
                           f"{MAX_EXTRA_KEYS} extra keys are kept beside the campaign.json "
                           f"fields {sorted(SPEC_KEYS - {'datasets'})}")
    _depth_and_keys(doc, where)
    try:
        size = len(json.dumps(doc))  # NaN/inf: named by the solver's parser after this
    except (TypeError, ValueError) as err:
        raise InvalidInput(f"{where}: not storable as JSON: {err}") from None
    if size > MAX_SPEC_BYTES:
        raise InvalidInput(f"{where}: {size} bytes as JSON; at most {MAX_SPEC_BYTES} are "
                           "stored (keep large attachments out of the campaign document)")


def validate_spec(spec: Mapping[str, Any]) -> tuple[dict[str, Any], CampaignHeader, str]:
    """The campaign.json document without ``datasets``, checked by the solver's header
    parser and against the size limits (before anything is stored)."""
    from solver.io.campaign_header import FORMAT, CampaignHeader
    from solver.io.fields import CampaignError

    if not isinstance(spec, Mapping):
        raise InvalidInput("campaign: expected a JSON object")
    doc = {k: v for k, v in spec.items() if k != "datasets"}
    check_spec_limits(doc)
    doc.setdefault("format", FORMAT)
    try:
        header = CampaignHeader.from_document(doc, where="campaign")
    except CampaignError as err:
        raise InvalidInput(str(err)) from None
    name = doc.get("name", "")
    if not isinstance(name, str):
        raise InvalidInput(f"campaign.name: expected a string, got {name!r}")
    return doc, header, name



class CampaignStore:
    def __init__(self, db: Database, audit: AuditStore, imus: ImuStore,
                 datasets: DatasetStore) -> None:
        self.db, self.audit, self.imus, self.datasets = db, audit, imus, datasets

    def _insert(
        self, conn: Connection, doc: dict[str, Any], header: CampaignHeader, name: str,
        actor: str, t: float,
    ) -> int:
        imu_id = self.imus.id_for(conn, header.imu_serial, header.imu_model, t)
        res = conn.execute(
            insert(S.campaigns).values(
                imu_id=imu_id, name=name, site=doc["site"], plates=doc["plates"],
                initial_calibration=doc["initial_calibration"], noise=doc["noise"],
                sample_kind=header.sample_kind, sample_rate_hz=header.sample_rate_hz,
                spec=doc, created_at=t, created_by=actor,
            )
        )
        return new_id(res)

    def create(
        self, spec: Mapping[str, Any], actor: str = "api", now: float | None = None
    ) -> CampaignDetail:
        """Validate ``spec`` (the campaign.json fields without ``datasets``) with the solver's
        own parser and store it.  Unknown extra keys are kept in ``spec``."""
        doc, header, name = validate_spec(spec)
        t = now_or(now)
        with self.db.tx() as conn:
            cid = self._insert(conn, doc, header, name, actor, t)
            self.audit.write(conn, actor, "create_campaign", f"campaign:{cid}",
                             {"imu_serial": header.imu_serial}, t)
        return self.get(cid)

    def import_(
        self, spec: Mapping[str, Any], datasets: Iterable[Mapping[str, Any]],
        actor: str = "api", now: float | None = None,
    ) -> CampaignDetail:
        """A campaign with already sealed datasets, in one transaction (all or nothing).

        ``datasets``: ``[{"plate", "sample_path", "checksum", "n_samples", "reason"}]``; each
        becomes a ``complete`` dataset with one transition ``armed -> complete``.
        """
        doc, header, name = validate_spec(spec)
        items = [dict(d) for d in datasets]
        for i, d in enumerate(items):
            if d.get("plate") not in doc["plates"]:
                raise InvalidInput(f"datasets[{i}].plate: unknown plate {d.get('plate')!r}")
            if not (isinstance(d.get("checksum"), str) and len(d["checksum"]) == 64):
                raise InvalidInput(f"datasets[{i}].checksum: expected a sha256 hex digest")
        t = now_or(now)
        with self.db.tx() as conn:
            cid = self._insert(conn, doc, header, name, actor, t)
            for d in items:
                self.datasets.insert_sealed(conn, cid, d, actor, t)
            self.audit.write(conn, actor, "import_campaign", f"campaign:{cid}",
                             {"imu_serial": header.imu_serial, "datasets": len(items)}, t)
        return self.get(cid)

    @staticmethod
    def _query() -> Any:
        return select(S.campaigns, S.imus.c.serial.label("imu_serial"),
                      S.imus.c.model.label("imu_model")).join(S.imus)

    def get(self, campaign_id: int) -> CampaignDetail:
        """The campaign, with the number of its datasets in each state."""
        with self.db.read() as conn:
            r = conn.execute(self._query().where(S.campaigns.c.id == campaign_id)).first()
            if r is None:
                raise NotFound("campaign", campaign_id)
            out = row_dict(r)
            counts = conn.execute(
                select(S.datasets.c.state, func.count())
                .where(S.datasets.c.campaign_id == campaign_id)
                .group_by(S.datasets.c.state)
            )
            out["dataset_states"] = {s: int(n) for s, n in counts}
        return CampaignDetail.model_validate(out)

    def list(self) -> list[CampaignRow]:
        with self.db.read() as conn:
            q = self._query().order_by(S.campaigns.c.id)
            return [CampaignRow.model_validate(row_dict(r)) for r in conn.execute(q)]
