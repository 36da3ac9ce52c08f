"""CAN IMU reader (python-can): fogq increments (``fogq_can.dbc``) assembled by rolling counter.

A receive thread wakes every ``block_s`` and takes every frame the bus has queued at once
(:mod:`drivers.can_rx`: socketcan's raw socket, the virtual bus's queue, or python-can's
``recv``), as one block of arrays with its host receive time; the caller of :meth:`read`
assembles and decodes them, all queued blocks at a time
(:class:`drivers.can_batch.BatchCanAssembler`, the rules of
:class:`drivers.can_codec.CanAssembler`).

Link robustness, as the serial reader's: when the bus fails (python-can raises
``CanOperationError``/``CanError`` or ``OSError`` from ``recv``: interface down, adapter
removed, a driver error) or the controller goes bus-off (an error frame of class bus-off, or
``bus.state`` ERROR), the thread shuts the bus down itself, queues a
:class:`~drivers.link.LinkLost` naming the condition after the last block it received, and
re-opens the bus with exponential backoff; a :class:`~drivers.link.LinkRestored` follows the
first message the re-opened bus delivers (an interface that can be opened but stays down is
not "back").  ``close()`` sets the stop flag and joins the thread (it sleeps between
blocks and never blocks in a receive) before it shuts the bus down: it never races one.  With
``reconnect=False`` a failure is stored and re-raised from read() (python-can's own Notifier
has swallowed such errors, issues #1039/#1865).

Error frames are not data: they are counted by class (:data:`drivers.link.BUS_ERROR_CLASSES`,
from the Linux socketcan error classes that python-can delivers in ``arbitration_id`` and
``data``) and reported as :class:`~drivers.link.BusErrors` events in the stream.
"""

from __future__ import annotations

import errno
import time
from collections.abc import Callable
from typing import Any

import can

from drivers.base import DeviceError, Driver, Piece, decoded
from drivers.can_batch import BatchCanAssembler, feed_frames
from drivers.can_codec import COUNTER_BITS, CanAssembler, CanCounters, FogqCanLayout
from drivers.can_errors import ErrorTally
from drivers.can_rx import FrameSource, RawFrames, frame_source
from drivers.frames import CodecCounters
from drivers.link import BusErrors, LinkLost, LinkRestored
from drivers.url import Option, ParsedUrl, integer, number, text

MessageSink = Callable[[float, list[can.Message]], None]
BusFactory = Callable[[], can.BusABC]

def feed_messages(asm: CanAssembler, batch: list[can.Message], t: float | None) -> list[Piece]:
    """Data frames of ``batch`` into the assembler; error frames are counted by class and
    remote frames as unknown.  ``t``: host time of the block, or None to use each message's
    own timestamp.  Returns the block's rows, then its CRC errors and bus errors as events."""
    triples = []
    c = asm.counters
    errors = ErrorTally(c)
    for m in batch:
        if m.is_error_frame:
            errors.add(m)
            continue
        if m.is_remote_frame:
            c.unknown += 1
            continue
        triples.append((m.arbitration_id, m.data, m.timestamp if t is None else t))
    crc0 = c.crc_errors
    rows = asm.feed(triples)
    return decoded(rows, crc0, c.crc_errors) + errors.event()


def link_condition(err: BaseException) -> str:
    """The CAN condition behind a receive error, in words (from its errno)."""
    code = getattr(err, "error_code", None) or getattr(err, "errno", None)
    if code == errno.ENETDOWN:
        return "interface down"
    if code in (errno.ENODEV, errno.ENXIO):
        return "adapter removed"
    return "bus error"


class CanDriver(Driver):
    """fogq samples from a python-can bus.

    Parameters
    ----------
    interface, channel : python-can bus (``socketcan``/``can0``, ``virtual``/NAME).
    bus : an open bus to read instead (shut down on close); without ``bus_factory`` it
        cannot be re-opened, so its failures are raised from read().
    bus_factory : opens a new bus (default: ``can.Bus(interface, channel, bitrate)``); used
        for the first open when ``bus`` is None and for every re-open.
    dbc : DBC file (default: the shipped ``drivers/fogq_can.dbc``).
    rate_hz : configured sample rate (device time base).
    block_s : how long the receive thread lets messages accumulate before it takes them all
        and queues them as one block (as the serial reader, 50 ms): the cost of a block is
        mostly fixed, so fewer blocks, less CPU; latency is up to ``block_s``.
    reconnect : re-open a failed or bus-off bus with backoff ``backoff_s`` doubling up to
        ``backoff_max_s``; if False a link failure is raised from read().
    state_poll_s : how often ``bus.state`` is read (interfaces that report it: error-passive
        and bus-off without error frames).
    """

    sample_kind = "increment"

    def __init__(
        self,
        interface: str = "virtual",
        channel: str = "benchd",
        *,
        dbc: str | None = None,
        rate_hz: float = 1000.0,
        bitrate: int | None = None,
        bus: can.BusABC | None = None,
        bus_factory: BusFactory | None = None,
        block_s: float = 0.05,
        reconnect: bool = True,
        backoff_s: float = 0.005,
        backoff_max_s: float = 0.5,
        state_poll_s: float = 0.5,
        speed: float = 1.0,
        drift_limit_ppm: float = 500.0,
        url: str | None = None,
        clock_window_s: float = 1.0,
        clock_span_s: float = 4.0,
    ) -> None:
        self.assembler: CanAssembler = BatchCanAssembler(FogqCanLayout(dbc))
        super().__init__(
            url or f"can://{interface}/{channel}",
            rate_hz=rate_hz,
            counter_bits=COUNTER_BITS,
            speed=speed,
            drift_limit_ppm=drift_limit_ppm,
            clock_window_s=clock_window_s,
            clock_span_s=clock_span_s,
        )
        self.interface, self.channel = interface, channel
        self.block_s = block_s
        if bus_factory is None and bus is None:
            kw: dict[str, Any] = {} if bitrate is None else {"bitrate": bitrate}

            def bus_factory() -> can.BusABC:
                return can.Bus(interface=interface, channel=channel, **kw)

        self._factory = bus_factory
        self.reconnect = reconnect and bus_factory is not None
        self.backoff_s, self.backoff_max_s = backoff_s, backoff_max_s
        self._backoff = backoff_s
        self.state_poll_s = state_poll_s
        self._next_poll = 0.0
        self._state = can.BusState.ACTIVE
        self._probing = False  # re-opened, no message yet: not "restored" until one comes
        self.bus: can.BusABC | None = bus if bus is not None else self._open_bus()
        self._sinks: list[MessageSink] = []
        self._source: FrameSource | None = None  # of self.bus (drivers/can_rx.py)
        self._start_receiver(self._receive_step, "can-rx")

    def _open_bus(self) -> can.BusABC:
        assert self._factory is not None
        try:
            return self._factory()
        except (can.CanError, OSError, ValueError, ImportError) as err:
            raise DeviceError(f"{self.url}: cannot open CAN bus: {err}") from err

    @property
    def connected(self) -> bool:
        return not self._closed and self.bus is not None and not self._probing

    @property
    def can_counters(self) -> CanCounters:
        return self.assembler.counters

    def add_message_sink(self, sink: MessageSink) -> None:
        """``sink(t_host, messages)`` sees every block received after it was added, before
        decoding (from read()); on socketcan the receive thread then reads through
        python-can's ``recv`` (the raw-socket path builds no messages)."""
        self._sinks.append(sink)

    # ---- receive thread ----------------------------------------------------------------
    def _receive_step(self) -> None:
        bus = self.bus
        if bus is None:
            self._reopen()
            return
        src = self._source
        if src is None or src.bus is not bus:
            src = self._source = frame_source(bus, lambda: bool(self._sinks))
        try:
            # One wakeup a block: sleep, then take whatever came (on an idle bus this polls
            # every block_s, as a receive timeout would).  Waiting for the first frame
            # first would wake the thread twice a block.
            if self._stop.wait(self.block_s):
                return
            if not src.wait(0.0):
                self._poll_state(bus)
                return
            frames = src.drain(65536)
        except (can.CanError, OSError) as err:
            if self._stop.is_set():
                return
            if not self.reconnect:
                raise DeviceError(f"{self.url}: CAN receive failed: {err}") from err
            self._lose(f"CAN {link_condition(err)} on {self.channel}: {err}")
            return
        if not len(frames):  # readable, but nothing that is a frame
            self._poll_state(bus)
            return
        frames.t = time.monotonic()
        if self._probing:  # the re-opened bus delivers: the link is back
            self._probing = False
            self._backoff = self.backoff_s
            self._reconnects += 1
            self._push(LinkRestored(reconnects=self._reconnects))
        off = frames.bus_off_index()
        if off is None:
            self._push(frames)
            self._poll_state(bus)
            return
        # Bus-off: nothing after the error frame belongs to this bus (a real controller
        # sends and receives nothing more); the rest of the block goes with it.
        self._push(frames.head(off + 1))
        reason = f"CAN bus-off on {self.channel} (error frame 0x{int(frames.ids[off]):x})"
        if not self.reconnect:
            raise DeviceError(f"{self.url}: {reason}")
        self._lose(reason)

    def _poll_state(self, bus: can.BusABC) -> None:
        """Controller state changes of interfaces that report ``bus.state``."""
        now = time.monotonic()
        if now < self._next_poll:
            return
        self._next_poll = now + self.state_poll_s
        try:
            state = bus.state
        except (NotImplementedError, can.CanError, OSError):
            return
        if state == self._state:
            return
        self._state = state
        if state == can.BusState.PASSIVE:
            self._push(BusErrors(counts={"error_passive": 1}))
        elif state == can.BusState.ERROR:
            self._push(BusErrors(counts={"bus_off": 1}))
            if not self.reconnect:
                raise DeviceError(f"{self.url}: CAN bus-off on {self.channel} (bus state)")
            self._lose(f"CAN bus-off on {self.channel} (bus state ERROR)")

    def _lose(self, reason: str) -> None:
        """Shut the failed bus down; say so once per outage (not again while probing)."""
        bus, self.bus = self.bus, None
        if bus is not None:
            try:
                bus.shutdown()
            except (can.CanError, OSError):
                pass  # already gone
        if not self._probing:
            self._push(LinkLost(reason=reason))
        self._state = can.BusState.ACTIVE

    def _reopen(self) -> None:
        self._stop.wait(self._backoff)
        if self._stop.is_set():
            return
        try:
            bus = self._open_bus()
        except DeviceError:
            self._backoff = min(self._backoff * 2, self.backoff_max_s)
            return
        self._backoff = min(self._backoff * 2, self.backoff_max_s)  # until data comes
        self._probing = True
        self.bus = bus

    # ---- decoding ----------------------------------------------------------------------
    def _read_internal(self, timeout: float | None) -> list[Piece] | None:
        items = self._take(timeout)
        if not items:
            return None
        out: list[Piece] = []
        blocks: list[RawFrames] = []
        for it in items:
            if not isinstance(it, RawFrames):
                if blocks:  # the blocks before the event first, in one decoder call
                    out += feed_frames(self.assembler, blocks)
                    blocks = []
                if isinstance(it, LinkLost):
                    self.assembler.break_link()
                elif isinstance(it, BusErrors):  # a controller state change
                    self.assembler.counters.add_bus_errors(it.counts)
                out.append(it)
                continue
            if self._sinks and it.messages is not None:
                for sink in self._sinks:
                    sink(it.t, it.messages)
            blocks.append(it)
        if blocks:
            # All queued blocks in one assembler call: the batch decoder's cost is per call.
            out += feed_frames(self.assembler, blocks)
        return out

    def _codec_counters(self) -> CodecCounters:
        return self.assembler.codec_counters()

    def _close_internal(self) -> None:
        self.assembler.flush()
        bus, self.bus = self.bus, None
        if bus is not None:
            try:
                bus.shutdown()
            except can.CanError:
                pass  # already gone; close() must not raise for it

    def message_counters(self) -> dict[str, int]:
        return self.assembler.counters.as_dict()

    def status(self) -> dict[str, Any]:
        return {**super().status(), "can": self.message_counters()}


# URL options -> constructor keywords (the defaults are the constructor's).
OPTIONS: dict[str, Option] = {
    "rate": Option("rate_hz", number("rate")),
    "dbc": Option("dbc", text),
    "bitrate": Option("bitrate", integer("bitrate")),
    "drift_limit_ppm": Option("drift_limit_ppm", number("drift_limit_ppm")),
}


def from_url(url: str, p: ParsedUrl, **kw: Any) -> CanDriver:
    """``can://socketcan/can0?dbc=PATH&rate=1000&bitrate=1000000``, ``can://virtual/NAME``"""
    channel = p.path.lstrip("/")
    if not p.host or not channel:
        raise ValueError(f"driver URL {url!r}: use can://INTERFACE/CHANNEL, e.g. can://socketcan/can0")
    return CanDriver(p.host, channel, url=url, **p.keywords, **kw)
