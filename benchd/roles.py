"""Roles of the people who use a bench, and the role each mutating route needs.

=================  ==========================================================
technician         records datasets (arm, lock/unlock, abort, static runs)
engineer           campaigns (create, import), solves (start, cancel), drafts certificates
quality_manager    reviews and issues certificates
admin              people's tokens (add, list, revoke)
=================  ==========================================================

A token holds one or more roles; a role grants only its own routes (an admin who also
records datasets holds both roles).  :data:`ROUTE_ROLES` names the role of every mutating
route by its method and path template; a mutating route missing from it is refused to
everyone but admin (fail closed), and tests/test_roles.py walks the OpenAPI schema so a new
route cannot be forgotten.  The single shared token of a one-bench setup holds every role.
"""

from __future__ import annotations

ROLES = ("technician", "engineer", "quality_manager", "admin")
MUTATING = ("POST", "PUT", "PATCH", "DELETE")

ROUTE_ROLES: dict[tuple[str, str], str] = {
    ("POST", "/api/campaigns/{campaign_id}/datasets"): "technician",
    ("POST", "/api/datasets/{dataset_id}/actions"): "technician",
    ("POST", "/api/campaigns"): "engineer",
    ("POST", "/api/campaigns/import"): "engineer",
    ("POST", "/api/campaigns/{campaign_id}/solves"): "engineer",
    ("POST", "/api/solves/{solve_id}/cancel"): "engineer",
    ("POST", "/api/solves/{solve_id}/certificates"): "engineer",
    ("POST", "/api/certificates/{cert_id}/review"): "quality_manager",
    ("POST", "/api/certificates/{cert_id}/issue"): "quality_manager",
    ("POST", "/api/tokens"): "admin",
    ("POST", "/api/tokens/{token_id}/revoke"): "admin",
    # reads that need a role (not state changes, but not open to the bound interface)
    ("GET", "/api/tokens"): "admin",
}


def role_needed(method: str, path: str) -> str:
    """The role a request on this route template needs (admin for an unlisted one)."""
    return ROUTE_ROLES.get((method.upper(), path), "admin")


def parse_roles(text: str | list[str] | tuple[str, ...], where: str = "--role") -> list[str]:
    """``"technician,engineer"`` or a list -> checked, de-duplicated roles in ROLES order."""
    items = text.split(",") if isinstance(text, str) else list(text)
    roles = {r.strip().replace("-", "_").replace(" ", "_").lower() for r in items if r.strip()}
    bad = sorted(roles - set(ROLES))
    if bad or not roles:
        raise ValueError(f"{where}: unknown role(s) {bad or [text]}; allowed {', '.join(ROLES)}")
    return [r for r in ROLES if r in roles]
