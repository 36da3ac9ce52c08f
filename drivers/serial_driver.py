"""Serial IMU reader (pyserial): exclusive open, a receive thread reading in blocks, reconnect
with backoff, and a shutdown that never races a blocked read.

The receive thread only moves bytes: it waits for the first byte of a block, lets ``block_s``
of data accumulate, reads everything waiting and queues ``(host time, bytes)``; decoding
happens in the caller of :meth:`read` (one codec, one thread).  With the default 50 ms
block a 1 kHz KVH stream is ~20 reads and decodes a second instead of 1000 (about 2 % of one
core, bench/driver_bench.py); ``block_s`` trades that for latency.

pyserial's ``close()`` is not thread-safe against a blocked ``read()`` (issues #712/#713), so
``close()`` sets the stop flag, interrupts the read with ``cancel_read()`` (under the port
lock, so it never targets a port being closed), joins the thread, and only then closes the
port.  When the device vanishes (read error, EOF) the thread closes the port itself, queues a
:class:`~drivers.link.LinkLost` after the last block it read, retries the open with
exponential backoff, counts ``reconnects`` and queues a :class:`~drivers.link.LinkRestored`;
the codec's torn tail is flushed and the stream continues (host time resolves counter wraps
across the outage).  Both events reach the caller of :meth:`read` in the batch, in order.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from typing import Any

import serial

from drivers.base import DeviceError, Driver, Piece, decoded
from drivers.codecs import make_codec
from drivers.frames import SAMPLE_DTYPE, CodecCounters
from drivers.link import LinkLost, LinkRestored
from drivers.url import FORMATS, GYRO_OUTPUTS, Option, ParsedUrl, choice, flag, integer, number

RawSink = Callable[[float, bytes], None]


class SerialDriver(Driver):
    """IMU frames from a serial port.

    Parameters
    ----------
    port : device path (``/dev/ttyUSB0``, a pty slave or a symlink to one).
    format : codec name (``kvh1750``, ``fogq``); ``gyro`` the KVH ``=ROTFMT`` setting.
    baud : line speed; ``rate_hz`` the configured output rate (device time base).
    block_s : how long the receive thread lets data accumulate before one read.
    reconnect : reopen a vanished device (with backoff ``backoff_s`` doubling up to
        ``backoff_max_s``); if False a link failure is raised from read().
    """

    def __init__(
        self,
        port: str,
        *,
        format: str = "kvh1750",
        baud: int = 921600,
        gyro: str = "rate",
        rate_hz: float = 1000.0,
        block_s: float = 0.05,
        exclusive: bool = True,
        reconnect: bool = True,
        backoff_s: float = 0.005,
        backoff_max_s: float = 0.05,
        speed: float = 1.0,
        drift_limit_ppm: float = 500.0,
        url: str | None = None,
        clock_window_s: float = 1.0,
        clock_span_s: float = 4.0,
    ) -> None:
        opts = {"gyro": gyro} if format == "kvh1750" else {}
        self.codec = make_codec(format, **opts)
        super().__init__(
            url or f"serial://{port}?format={format}&baud={baud}",
            rate_hz=rate_hz,
            counter_bits=self.codec.counter_bits,
            speed=speed,
            drift_limit_ppm=drift_limit_ppm,
            clock_window_s=clock_window_s,
            clock_span_s=clock_span_s,
        )
        self.port = port
        self.format = format
        self.baud = int(baud)
        self.sample_kind = self.codec.sample_kind
        self.block_s = float(block_s)
        self.exclusive = exclusive
        self.reconnect = reconnect
        self.backoff_s = backoff_s
        self.backoff_max_s = backoff_max_s
        self._backoff = backoff_s
        self._retired = CodecCounters()
        self._port_lock = threading.Lock()
        self._sinks: list[RawSink] = []
        self._ser: serial.Serial | None = self._open()
        self._start_receiver(self._receive_step, "serial-rx")

    # ---- port --------------------------------------------------------------------------
    def _open(self) -> serial.Serial:
        try:
            ser = serial.Serial(
                self.port, baudrate=self.baud, timeout=0.2, exclusive=self.exclusive
            )
        except (serial.SerialException, OSError, ValueError) as err:
            raise DeviceError(f"{self.url}: cannot open {self.port}: {err}") from err
        return ser

    def _drop_port(self) -> None:
        with self._port_lock:
            ser, self._ser = self._ser, None
            if ser is not None:
                try:
                    ser.close()
                except (serial.SerialException, OSError):
                    pass  # the device is already gone; nothing left to release

    @property
    def connected(self) -> bool:
        return not self._closed and self._ser is not None

    def add_raw_sink(self, sink: RawSink) -> None:
        """``sink(t_host, bytes)`` sees every received block, in order, before decoding
        (called from read(); used by ``benchd capture``)."""
        self._sinks.append(sink)

    # ---- receive thread ----------------------------------------------------------------
    def _receive_step(self) -> None:
        ser = self._ser
        if ser is None:
            self._stop.wait(self._backoff)
            if self._stop.is_set():
                return
            try:
                new = self._open()
            except DeviceError:
                self._backoff = min(self._backoff * 2, self.backoff_max_s)
                return
            with self._port_lock:
                self._ser = new
            self._backoff = self.backoff_s
            self._reconnects += 1
            self._push(LinkRestored(reconnects=self._reconnects))
            return
        try:
            first = ser.read(1)  # blocks in select until data, timeout or cancel_read()
            if not first:
                return
            self._stop.wait(self.block_s)  # let a block accumulate: few reads, low CPU
            data = bytearray(first)
            # A tty hands out at most its 4 KiB line buffer per read; take the whole backlog
            # so that it is one block with one receive time (see Driver._wrap_times).
            while (n := ser.in_waiting) and len(data) < (1 << 22):
                data += ser.read(n)
            block = bytes(data)
        except (serial.SerialException, OSError) as err:
            self._drop_port()
            if self._stop.is_set():
                return
            if not self.reconnect:
                raise DeviceError(f"{self.url}: read from {self.port} failed: {err}") from err
            self._push(LinkLost(reason=f"read from {self.port} failed: {err}"))
            return
        self._push((time.monotonic(), block))

    def _wake_receiver(self) -> None:
        with self._port_lock:
            if self._ser is not None:
                try:
                    self._ser.cancel_read()
                except (OSError, serial.SerialException):
                    pass  # port closing under us: the thread sees the stop flag anyway

    # ---- decoding ----------------------------------------------------------------------
    def _retire_codec(self) -> None:
        """The link broke: the held-back partial frame is dead; keep the codec's counts."""
        self.codec.flush()
        c, r = self.codec.counters, self._retired
        r.frames += c.frames
        r.crc_errors += c.crc_errors
        r.bytes_skipped += c.bytes_skipped
        r.resyncs += c.resyncs
        self.codec.reset()

    def _read_internal(self, timeout: float | None) -> list[Piece] | None:
        items = self._take(timeout)
        if not items:
            return None
        out: list[Piece] = []
        for it in items:
            if isinstance(it, LinkLost):
                self._retire_codec()  # the partial frame before the outage is dead
                out.append(it)
                continue
            if isinstance(it, LinkRestored):
                out.append(it)
                continue
            t, data = it
            for sink in self._sinks:
                sink(t, data)
            crc0 = self.codec.counters.crc_errors
            rows = self.codec.feed(data)
            if rows.size:
                rows["t_host"] = t
            out += decoded(rows, crc0, self.codec.counters.crc_errors)
        return out

    def _codec_counters(self) -> CodecCounters:
        c, r = self.codec.counters, self._retired
        return CodecCounters(
            frames=r.frames + c.frames,
            crc_errors=r.crc_errors + c.crc_errors,
            bytes_skipped=r.bytes_skipped + c.bytes_skipped,
            resyncs=r.resyncs + c.resyncs,
        )

    def _close_internal(self) -> None:
        self._drop_port()
        self.codec.flush()

    def status(self) -> dict[str, Any]:
        return {**super().status(), "port": self.port, "format": self.format, "baud": self.baud}


# URL options -> constructor keywords (the defaults are the constructor's).
OPTIONS: dict[str, Option] = {
    "format": Option("format", choice("format", FORMATS)),
    "baud": Option("baud", integer("baud")),
    "gyro": Option("gyro", choice("gyro", GYRO_OUTPUTS)),
    "rate": Option("rate_hz", number("rate")),
    "block": Option("block_s", number("block")),
    "exclusive": Option("exclusive", flag("exclusive")),
    "drift_limit_ppm": Option("drift_limit_ppm", number("drift_limit_ppm")),
}


def from_url(url: str, p: ParsedUrl, **kw: Any) -> SerialDriver:
    """``serial:///dev/ttyUSB0?format=kvh1750&baud=921600&gyro=rate&rate=1000``"""
    port = (p.host + p.path) if p.host else p.path
    if not port:
        raise ValueError(f"driver URL {url!r}: serial:// needs a device path")
    return SerialDriver(port, url=url, **p.keywords, **kw)


__all__ = ["OPTIONS", "SerialDriver", "from_url", "SAMPLE_DTYPE"]
