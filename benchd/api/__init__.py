"""REST routers, one module per resource; :func:`benchd.app.create_app` includes them all."""

from benchd.api import (
    campaigns,
    certificates,
    datasets,
    device,
    events,
    health,
    history,
    imus,
    metrics,
    noise,
    plans,
    solves,
    tokens,
)

ROUTERS = (
    health.router,
    device.router,
    campaigns.router,
    plans.router,
    datasets.router,
    noise.router,
    history.router,  # before solves: /api/solves (list) next to /api/solves/{id}
    solves.router,
    certificates.router,
    imus.router,
    tokens.router,
    events.router,
    metrics.router,
)
