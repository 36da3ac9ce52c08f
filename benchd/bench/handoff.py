"""The values the bench's stages hand each other (one way; see :mod:`benchd.bench`).

Every stage imports this module and :mod:`benchd.bench.errors`; no stage imports a stage
that hands it something.  The values are small: what a stage needs of another one, never
the other stage itself.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

from benchd.protocol import Transition
from drivers.link import BusErrors, ClockWarning, CrcErrors, SampleGap

# Link events that count towards the protocol's fault rules while recording.
LinkFault = CrcErrors | ClockWarning | BusErrors | SampleGap


@dataclass(frozen=True)
class Stamped:
    """A link fault at the device time where it fell (acquisition's link log)."""

    t: float
    event: LinkFault


@dataclass(frozen=True)
class Rows:
    """acquire -> recorder: samples the recorder's ring reader got, in device-time order,
    with every link fault stamped up to their last device time."""

    rows: np.ndarray  # SAMPLE_DTYPE, not empty
    ring_lost: int  # samples the recorder lost in the ring just before these (0: none)
    faults: tuple[Stamped, ...] = ()

    @property
    def t_end(self) -> float:
        return float(self.rows["t_device"][-1])


@dataclass(frozen=True)
class Outage:
    """acquire -> recorder: the link was lost after the rows handed so far."""

    detail: str


Step = Rows | Outage


class Feed(Protocol):
    """acquire -> recorder: :class:`benchd.bench.acquire.RecorderFeed`."""

    def next(self, timeout: float) -> list[Step]:
        """The steps since the last call, in device-time order (waits up to ``timeout``)."""
        ...


@dataclass
class LinkState:
    """The device link as the acquisition last saw it (written by acquisition only)."""

    connected: bool = False
    error: str = ""


@dataclass(frozen=True)
class DatasetSnapshot:
    """recorder -> live, views: the active dataset as it is at one instant."""

    id: int
    campaign_id: int
    state: str
    terminal: bool
    n_samples: int | None  # rows in its sample file so far; None before the file exists
    protocol: dict[str, Any]  # DatasetProtocol.snapshot() without the transitions
    next_action: str
    allowed_actions: tuple[str, ...]
    still: bool
    rest_elapsed_s: float
    rest_remaining_s: float
    min_rest_s: float
    t_min: float  # simulated bench: first device time on the plate (-inf otherwise)


@dataclass(frozen=True)
class Deferred:
    """recorder -> persistence: a final state decided while it could not be stored."""

    to_state: str
    reason: str
    device_t: float | None
    checksum: str | None
    n_samples: int
    counts: dict[str, int]
    error: str
    transition_seq: int  # the protocol's count: ranks above what was stored before

    def settle_args(self) -> dict[str, Any]:
        """Keywords of ``Storage.settle_dataset``."""
        return {"to_state": self.to_state, "reason": self.reason, "device_t": self.device_t,
                "checksum": self.checksum, "n_samples": self.n_samples,
                "counts": dict(self.counts)}


class Publisher(Protocol):
    """Where the stages publish events (:class:`benchd.bench.live.HubPublisher`)."""

    def device(self, error: str | None) -> None:
        """The device link's state, with an error to show (None: none)."""

    def transition(self, dataset_id: int, tr: Transition) -> None: ...

    def dataset(self, snap: DatasetSnapshot) -> None: ...
