"""Prometheus metrics, collected at scrape time from the live objects (nothing on the hot
path).  Each app has its own registry, so several apps (tests) never collide."""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

from prometheus_client import CollectorRegistry
from prometheus_client.core import CounterMetricFamily, GaugeMetricFamily
from prometheus_client.registry import Collector

from benchd.storage import Storage


class BenchCollector(Collector):
    def __init__(self, bench: Any, hub: Any, jobs: Any, storage: Storage) -> None:
        self.bench, self.hub, self.jobs, self.storage = bench, hub, jobs, storage

    def collect(self) -> Iterator[Any]:
        st = self.bench.stats()
        g = GaugeMetricFamily("benchd_device_connected", "1 when the IMU link is up")
        g.add_metric([], 1.0 if st["connected"] else 0.0)
        yield g
        c = CounterMetricFamily("benchd_samples", "samples read from the device")
        c.add_metric([], st["samples"])
        yield c
        dc = CounterMetricFamily(
            "benchd_driver_events", "driver counters (lost, gaps, crc_errors, ...)",
            labels=["counter"],
        )
        for k, v in st["counters"].items():
            dc.add_metric([k], float(v))
        yield dc
        rl = CounterMetricFamily(
            "benchd_ring_overrun_samples", "samples a ring reader lost", labels=["reader"]
        )
        for k, v in st["ring_lost"].items():
            rl.add_metric([k], float(v))
        yield rl
        g = GaugeMetricFamily("benchd_sample_rate_hz", "configured device sample rate")
        g.add_metric([], float(st["rate_hz"] or 0.0))
        yield g
        g = GaugeMetricFamily("benchd_sse_clients", "connected event-stream clients")
        g.add_metric([], float(self.hub.clients))
        yield g
        c = CounterMetricFamily("benchd_sse_events_published", "events published")
        c.add_metric([], float(self.hub.published))
        yield c
        c = CounterMetricFamily("benchd_sse_events_dropped", "events dropped for slow clients")
        c.add_metric([], float(self.hub.dropped))
        yield c
        # This bench's own (on a shared database each bench's daemon is scraped).
        g = GaugeMetricFamily("benchd_datasets", "this bench's datasets by state",
                              labels=["state"])
        counts: dict[str, int] = {}
        for d in self.storage.list_datasets(bench_id=self.storage.bench_id):
            counts[d.state] = counts.get(d.state, 0) + 1
        for k, v in sorted(counts.items()):
            g.add_metric([k], float(v))
        yield g
        g = GaugeMetricFamily("benchd_solves", "solves by status", labels=["status"])
        counts = {}
        for s in self.storage.list_solves():
            counts[s.status] = counts.get(s.status, 0) + 1
        for k, v in sorted(counts.items()):
            g.add_metric([k], float(v))
        yield g


def make_registry(bench: Any, hub: Any, jobs: Any, storage: Storage) -> CollectorRegistry:
    reg = CollectorRegistry(auto_describe=False)
    reg.register(BenchCollector(bench, hub, jobs, storage))
    return reg
