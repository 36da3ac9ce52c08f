"""``replay://``: a recorded stream played through the same decoders as the live drivers.

Raw serial captures (``benchd capture`` of a serial/sim device) are fed to the frame codec in
blocks; python-can logs (.asc, .blf, read with ``can.LogReader``) go through the same CAN
assembler.  ``speed=None`` ("max") plays as fast as possible, a number plays in real time
scaled by it (raw: by byte count at the configured rate; CAN: by the logged timestamps).

Host time: a raw capture has none, so wraps of a short counter are resolved from the counter
alone (an outage longer than one wrap in a KVH capture cannot be recovered) and there is no
clock check.  A CAN log carries its receive timestamps: they become ``t_host`` and resolve
wraps exactly as live.
"""

from __future__ import annotations

import os
import time
from pathlib import Path
from typing import Any

import can

from drivers.base import DeviceError, Driver, Piece, decoded
from drivers.can_codec import COUNTER_BITS, CanAssembler, FogqCanLayout
from drivers.can_driver import feed_messages
from drivers.codecs import make_codec
from drivers.frames import CodecCounters
from drivers.url import (
    FORMATS,
    GYRO_OUTPUTS,
    Option,
    ParsedUrl,
    choice,
    number,
    speed_or_max,
    text,
)

CAN_LOG_SUFFIXES = (".asc", ".blf")


class ReplayDriver(Driver):
    """Samples from a capture file; ``exhausted`` once the file is consumed."""

    def __init__(
        self,
        path: str | os.PathLike[str],
        *,
        format: str | None = None,
        speed: float | None = None,
        rate_hz: float = 1000.0,
        gyro: str = "rate",
        dbc: str | None = None,
        block_s: float = 0.01,
        drift_limit_ppm: float = 500.0,
        url: str | None = None,
    ) -> None:
        self.path = Path(path)
        suffix = self.path.suffix.lower()
        if format is None:
            format = "can" if suffix in CAN_LOG_SUFFIXES else "kvh1750"
        if format == "can" and suffix not in CAN_LOG_SUFFIXES:
            raise ValueError(f"{self.path}: a CAN replay needs a {'/'.join(CAN_LOG_SUFFIXES)} log")
        if not self.path.is_file():
            raise ValueError(f"{self.path}: replay file does not exist")
        if speed is not None and not speed > 0:
            raise ValueError(f"replay speed must be 'max' or > 0, got {speed!r}")
        self.format = format
        self.play_speed = speed
        self.block_s = block_s
        self._eof = False
        self._t0: float | None = None
        if format == "can":
            self.assembler: CanAssembler | None = CanAssembler(FogqCanLayout(dbc))
            bits, use_host = COUNTER_BITS, True
            self.sample_kind = "increment"
        else:
            self.assembler = None
            self.codec = make_codec(format, **({"gyro": gyro} if format == "kvh1750" else {}))
            bits, use_host = self.codec.counter_bits, False
            self.sample_kind = self.codec.sample_kind
        super().__init__(
            url or f"replay://{self.path}?format={format}",
            rate_hz=rate_hz,
            counter_bits=bits,
            use_host_time=use_host,
            drift_limit_ppm=drift_limit_ppm,
        )
        try:
            if format == "can":
                self._reader: Any = can.LogReader(str(self.path))
                self._messages = iter(self._reader)
                self._t_log0: float | None = None
            else:
                self._file = open(self.path, "rb")  # noqa: SIM115 - closed in _close_internal
        except (OSError, ValueError, can.CanError) as err:
            raise DeviceError(f"{self.url}: cannot open {self.path}: {err}") from err

    @property
    def exhausted(self) -> bool:
        return self._eof

    def _pace(self, position_s: float) -> None:
        """Real-time play: wait until ``position_s`` of recorded time has passed / speed."""
        if self.play_speed is None:
            return
        now = time.monotonic()
        if self._t0 is None:
            self._t0 = now - position_s / self.play_speed
        d = self._t0 + position_s / self.play_speed - now
        if d > 0:
            self._stop.wait(d)

    def _read_internal(self, timeout: float | None) -> list[Piece] | None:
        if self._eof or self._closed:
            return None
        if self.assembler is not None:
            return self._read_can()
        return self._read_raw()

    def _read_raw(self) -> list[Piece] | None:
        F = self.codec.frame_size
        block = 65536 if self.play_speed is None else max(F, int(self.rate_hz * F * self.block_s))
        pos = self._file.tell()
        data = self._file.read(block)
        if not data:
            self._eof = True
            self.codec.flush()
            return None
        self._pace(pos / (F * self.rate_hz))
        crc0 = self.codec.counters.crc_errors
        rows = self.codec.feed(data)
        rows["t_host"] = time.monotonic()
        return decoded(rows, crc0, self.codec.counters.crc_errors)

    def _read_can(self) -> list[Piece] | None:
        assert self.assembler is not None
        batch: list[can.Message] = []
        limit = 4096 if self.play_speed is None else None
        t_end = None
        for m in self._messages:
            if self._t_log0 is None:
                self._t_log0 = m.timestamp
            batch.append(m)
            if limit is not None and len(batch) >= limit:
                break
            if limit is None:
                if t_end is None:
                    t_end = m.timestamp + self.block_s
                elif m.timestamp >= t_end:
                    break
        if not batch:
            self._eof = True
            self.assembler.flush()
            return None
        self._pace(batch[-1].timestamp - (self._t_log0 or 0.0))
        return feed_messages(self.assembler, batch, None)  # logged times are t_host

    def _codec_counters(self) -> CodecCounters:
        if self.assembler is not None:
            return self.assembler.codec_counters()
        return CodecCounters(**self.codec.counters.as_dict())

    def _close_internal(self) -> None:
        if self.assembler is not None:
            stop = getattr(self._reader, "stop", None)
            if stop is not None:
                stop()
        else:
            self._file.close()


# URL options -> constructor keywords (the defaults are the constructor's).
OPTIONS: dict[str, Option] = {
    "format": Option("format", choice("format", (*FORMATS, "can"))),
    "speed": Option("speed", speed_or_max),
    "rate": Option("rate_hz", number("rate")),
    "gyro": Option("gyro", choice("gyro", GYRO_OUTPUTS)),
    "dbc": Option("dbc", text),
    "block": Option("block_s", number("block")),
    "drift_limit_ppm": Option("drift_limit_ppm", number("drift_limit_ppm")),
}


def from_url(url: str, p: ParsedUrl, **kw: Any) -> ReplayDriver:
    """``replay://PATH?format=kvh1750|fogq|can&speed=max|1``; PATH may be relative
    (``replay://captures/x.bin``) or absolute (``replay:///data/x.bin``)."""
    path = p.host + p.path
    if not path:
        raise ValueError(f"driver URL {url!r}: replay:// needs a file path")
    return ReplayDriver(path, url=url, **p.keywords, **kw)
