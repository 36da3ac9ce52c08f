"""CAN IMU reader (python-can): fogq increments (``fogq_can.dbc``) assembled by rolling counter.

A receive thread calls ``bus.recv`` and queues message blocks with their host receive time;
the caller of :meth:`read` assembles and decodes them, a block at a time
(:class:`drivers.can_batch.BatchCanAssembler`, the rules of
:class:`drivers.can_codec.CanAssembler`).
A bus error in the thread is stored and re-raised from read() (python-can's own Notifier has
swallowed such errors, issues #1039/#1865); error frames are counted, not decoded.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

import can

from drivers.base import DeviceError, Driver, Piece, decoded
from drivers.can_batch import BatchCanAssembler, feed_blocks
from drivers.can_codec import COUNTER_BITS, CanAssembler, CanCounters, FogqCanLayout
from drivers.frames import CodecCounters
from drivers.url import Option, ParsedUrl, integer, number, text

MessageSink = Callable[[float, list[can.Message]], None]


def feed_messages(asm: CanAssembler, batch: list[can.Message], t: float | None) -> list[Piece]:
    """Data frames of ``batch`` into the assembler; error/remote frames are counted.
    ``t``: host time of the block, or None to use each message's own timestamp.  Returns
    the block's rows, then its CRC errors as an event (if any)."""
    triples = []
    for m in batch:
        if m.is_error_frame or m.is_remote_frame:
            asm.counters.unknown += 1
            continue
        triples.append((m.arbitration_id, m.data, m.timestamp if t is None else t))
    crc0 = asm.counters.crc_errors
    rows = asm.feed(triples)
    return decoded(rows, crc0, asm.counters.crc_errors)


class CanDriver(Driver):
    """fogq samples from a python-can bus.

    Parameters
    ----------
    interface, channel : python-can bus (``socketcan``/``can0``, ``virtual``/NAME); or pass
        an open ``bus`` (it is shut down on close).
    dbc : DBC file (default: the shipped ``drivers/fogq_can.dbc``).
    rate_hz : configured sample rate (device time base).
    block_s : how long the receive thread collects messages before queueing a block.
    """

    kind = "increment"

    def __init__(
        self,
        interface: str = "virtual",
        channel: str = "benchd",
        *,
        dbc: str | None = None,
        rate_hz: float = 1000.0,
        bitrate: int | None = None,
        bus: Any = None,
        block_s: float = 0.005,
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
        if bus is None:
            kw: dict[str, Any] = {} if bitrate is None else {"bitrate": bitrate}
            try:
                bus = can.Bus(interface=interface, channel=channel, **kw)
            except (can.CanError, OSError, ValueError, ImportError) as err:
                raise DeviceError(f"{self.url}: cannot open CAN bus: {err}") from err
        self.bus = bus
        self._sinks: list[MessageSink] = []
        self._start_receiver(self._receive_step, "can-rx")

    @property
    def can_counters(self) -> CanCounters:
        return self.assembler.counters

    def add_message_sink(self, sink: MessageSink) -> None:
        """``sink(t_host, messages)`` sees every received block before decoding (from read())."""
        self._sinks.append(sink)

    def _receive_step(self) -> None:
        try:
            msg = self.bus.recv(timeout=0.05)
            if msg is None:
                return
            self._stop.wait(self.block_s)
            batch = [msg]
            while len(batch) < 65536:
                m = self.bus.recv(timeout=0.0)
                if m is None:
                    break
                batch.append(m)
        except can.CanError as err:
            if self._stop.is_set():
                return
            raise DeviceError(f"{self.url}: CAN receive failed: {err}") from err
        self._push((time.monotonic(), batch))

    def _read_internal(self, timeout: float | None) -> list[Piece] | None:
        items = self._take(timeout)
        if not items:
            return None
        for t, batch in items:
            for sink in self._sinks:
                sink(t, batch)
        # All queued blocks in one assembler call: the batch decoder's cost is per call.
        return feed_blocks(self.assembler, items)

    def _codec_counters(self) -> CodecCounters:
        return self.assembler.codec_counters()

    def _close_internal(self) -> None:
        self.assembler.flush()
        try:
            self.bus.shutdown()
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
