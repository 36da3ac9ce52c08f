"""REST routers, one module per resource; :func:`benchd.app.create_app` includes them all."""

from benchd.api import campaigns, datasets, device, events, health, metrics, solves

ROUTERS = (
    health.router,
    device.router,
    campaigns.router,
    datasets.router,
    solves.router,
    events.router,
    metrics.router,
)
