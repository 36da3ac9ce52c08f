"""Batch decoding of the fogq CAN messages: a numpy bit layout built from cantools' signal
definitions, so a block of messages costs a few array operations instead of one cantools
``decode`` call per message (live CAN at 1 kHz is 4000 messages/s).

:class:`BatchCanAssembler` keeps :class:`drivers.can_codec.CanAssembler`'s rules and
accounting exactly (incomplete, duplicate, conflicting samples, CRC errors, unknown ids;
tests/test_can_batch.py compares the two on random fault streams): the rolling-counter state
machine still runs per message, but on plain integers (the counters of the whole block are
extracted at once), and the signals and CRC-8 of the completed samples are computed for all
of them together.

:class:`SignalLayout` turns each cantools signal into (shift, mask, sign) on the message's
64-bit little- or big-endian word, and checks itself against cantools on test frames when
built, so a DBC it cannot represent (float or multiplexed signals) is refused with a clear
error instead of being decoded wrongly.
"""

from __future__ import annotations

from collections.abc import Iterable

import numpy as np

from drivers.can_codec import _CRC8_TABLE, CanAssembler, FogqCanLayout, crc8_j1850
from drivers.codec_fogq import status_valid
from drivers.frames import SAMPLE_DTYPE

# (part index, signal) of each raw quantity, in the order of the decoded row.
FIELDS = (
    (0, "dtheta_x"), (0, "dtheta_y"), (1, "dtheta_z"),
    (1, "dv_x"), (2, "dv_y"), (2, "dv_z"),
    (3, "temp_gyro"), (3, "temp_accel"), (3, "status"), (3, "counter"), (3, "crc8"),
)
_CRC8 = np.array(_CRC8_TABLE, np.uint8)


class SignalLayout:
    """Bit positions of the fields of :data:`FIELDS` (and each part's counter) in the 64-bit
    word of an 8-byte message, from the DBC's cantools signal definitions."""

    def __init__(self, layout: FogqCanLayout) -> None:
        self.layout = layout
        self.fields = [self._bits(layout.messages[p], name) for p, name in FIELDS]
        self.counters = [self._bits(m, "counter") for m in layout.messages]
        self._self_check()

    @staticmethod
    def _bits(msg, name: str) -> tuple[int, int, bool, bool]:
        """(shift of the LSB, length, signed, big-endian word) of one signal."""
        sig = msg.get_signal_by_name(name)
        where = f"DBC {msg.name}.{name}"
        if getattr(sig, "is_float", False) or getattr(sig, "multiplexer_ids", None):
            raise ValueError(f"{where}: float or multiplexed signals are not supported")
        if sig.length > 63:
            raise ValueError(f"{where}: signals longer than 63 bits are not supported")
        if sig.byte_order == "little_endian":
            return sig.start, sig.length, bool(sig.is_signed), False
        # Motorola: start is the MSB in DBC numbering (byte start // 8, bit start % 8); in the
        # big-endian word byte k holds bits 56 - 8k .. 63 - 8k.
        msb = 56 - 8 * (sig.start // 8) + sig.start % 8
        return msb - sig.length + 1, sig.length, bool(sig.is_signed), True

    @staticmethod
    def extract(words_le: np.ndarray, words_be: np.ndarray,
                bits: tuple[int, int, bool, bool]) -> np.ndarray:
        shift, length, signed, big = bits
        w = words_be if big else words_le
        raw = ((w >> np.uint64(shift)) & np.uint64((1 << length) - 1)).astype(np.int64)
        if signed:
            raw = np.where(raw >= (1 << (length - 1)), raw - (1 << length), raw)
        return raw

    def _self_check(self) -> None:
        """Decode frames encoded by cantools with distinct values; refuse a layout whose bits
        disagree with cantools."""
        rng = np.random.default_rng(1)
        for part, msg in enumerate(self.layout.messages):
            for _ in range(4):
                values = {}
                for s in msg.signals:
                    lo = -(1 << (s.length - 1)) if s.is_signed else 0
                    hi = (1 << (s.length - 1)) - 1 if s.is_signed else (1 << s.length) - 1
                    values[s.name] = int(rng.integers(lo, hi, endpoint=True))
                data = np.frombuffer(msg.encode(values, scaling=False, strict=False),
                                     np.uint8).reshape(1, 8)
                le, be = words(data)
                checks = [(p, n) for p, n in FIELDS if p == part] + [(part, "counter")]
                for p, n in checks:
                    bits = self.counters[p] if n == "counter" else self.fields[FIELDS.index((p, n))]
                    got = int(self.extract(le, be, bits)[0])
                    if got != values[n]:
                        raise ValueError(f"DBC {msg.name}.{n}: the numpy bit layout decodes "
                                         f"{got}, cantools {values[n]}; layout not supported")


def words(data: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(n, 8) uint8 message bytes -> their little- and big-endian 64-bit words."""
    d = np.ascontiguousarray(data, np.uint8)
    return d.view("<u8").reshape(-1), d.view(">u8").reshape(-1).astype(np.uint64)


def crc8_rows(blob: np.ndarray) -> np.ndarray:
    """CRC-8/SAE-J1850 of each row of an (n, m) uint8 array (one table step per column)."""
    crc = np.full(blob.shape[0], 0xFF, np.uint8)
    for j in range(blob.shape[1]):
        crc = _CRC8[crc ^ blob[:, j]]
    return crc ^ np.uint8(0xFF)


class BatchCanAssembler(CanAssembler):
    """:class:`CanAssembler` with the decoding done per block (module docstring)."""

    # Below this many samples a block's CRCs are cheaper one by one than by column steps.
    crc_vector_min = 48

    def __init__(self, layout: FogqCanLayout | None = None) -> None:
        super().__init__(layout)
        self.bits = SignalLayout(self.layout)
        # State between blocks, as in CanAssembler but with the parts as bytes only.
        self._parts: dict[int, bytes] = {}  # type: ignore[assignment]
        self._done: tuple[int, dict[int, bytes]] | None = None  # type: ignore[assignment]
        # Counter of each part as (byte order, shift, mask): plain integer work per message.
        self._ctr = [("big" if big else "little", shift, (1 << length) - 1, signed, length)
                     for shift, length, signed, big in self.bits.counters]
        # All fields in one vectorized step: column (part), shift, mask, sign of each.
        f = self.bits.fields
        self._cols = np.array([p for p, _ in FIELDS])
        self._shift = np.array([b[0] for b in f], np.uint64)
        self._mask = np.array([(1 << b[1]) - 1 for b in f], np.uint64)
        self._half = np.array([1 << (b[1] - 1) if b[2] else 1 << 62 for b in f], np.int64)
        self._full = np.array([1 << b[1] if b[2] else 0 for b in f], np.int64)
        self._big = np.array([b[3] for b in f])
        self._any_big = bool(self._big.any())

    def _counter(self, idx: int, data: bytes) -> int:
        order, shift, mask, signed, length = self._ctr[idx]
        k = (int.from_bytes(data, order) >> shift) & mask  # type: ignore[arg-type]
        return k - (1 << length) if signed and k >> (length - 1) else k

    def feed(self, messages: Iterable[tuple[int, bytes | bytearray, float]]) -> np.ndarray:
        c, index, counter = self.counters, self.layout.index, self._counter
        done: list[tuple[dict[int, bytes], float]] = []
        cur, parts, last, poisoned = self._cur, self._parts, self._done, self._poisoned
        # The rules of CanAssembler.feed, on integers and bytes (no decoding here).
        for aid, raw, t in messages:
            idx = index.get(aid)
            if idx is None or len(raw) != 8:
                c.unknown += 1
                continue
            c.messages += 1
            data = bytes(raw)
            k = counter(idx, data)
            if k == cur:
                if idx in parts:
                    if parts[idx] == data:
                        c.dup_messages += 1
                    else:
                        c.conflicts += 1
                        poisoned, cur, parts = k, None, {}
                    continue
                parts[idx] = data
            elif last is not None and k == last[0] and idx in last[1]:
                if last[1][idx] == data:
                    c.dup_messages += 1
                    continue
                if cur is not None:
                    c.incomplete += 1
                cur, parts = None, {}
                c.conflicts += 1
                poisoned, last = k, None
                continue
            elif k == poisoned:
                continue
            else:
                if cur is not None:
                    c.incomplete += 1
                poisoned = None
                cur, parts = k, {idx: data}
            if len(parts) == 4:
                last = (k, parts)
                done.append((parts, t))
                cur, parts = None, {}
        self._cur, self._parts, self._done, self._poisoned = cur, parts, last, poisoned
        return self._decode(done)

    def _decode(self, done: list[tuple[dict[int, bytes], float]]) -> np.ndarray:
        n = len(done)
        if n == 0:
            return np.zeros(0, SAMPLE_DTYPE)
        c, L = self.counters, self.layout
        joined = b"".join(p[0] + p[1] + p[2] + p[3] for p, _ in done)
        blob = np.frombuffer(joined, np.uint8).reshape(n, 32)
        w = blob.view("<u8")[:, self._cols]  # (n, fields): each field's message word
        if self._any_big:
            w = np.where(self._big, blob.view(">u8").astype(np.uint64)[:, self._cols], w)
        raw = ((w >> self._shift) & self._mask).astype(np.int64)
        raw -= np.where(raw >= self._half, self._full, 0)
        if n >= self.crc_vector_min:
            crc = crc8_rows(blob[:, :31]).astype(np.int64)
        else:
            crc = np.array([crc8_j1850(joined[32 * i:32 * i + 31]) for i in range(n)])
        good = crc == raw[:, 10]
        ng = int(good.sum())
        c.crc_errors += n - ng
        c.samples += ng
        t = np.array([t for _, t in done])
        if ng < n:
            raw, t = raw[good], t[good]
        out = np.zeros(ng, SAMPLE_DTYPE)
        out["seq"] = raw[:, 9]
        out["t_host"] = t
        out["gyro"] = raw[:, 0:3] * L.gyro_lsb
        out["accel"] = raw[:, 3:6] * L.accel_lsb
        out["temperature"] = raw[:, 6] * L.temp_lsb
        out["temperature_accel"] = raw[:, 7] * L.temp_lsb
        out["status"] = raw[:, 8]
        out["valid"] = status_valid(raw[:, 8])
        return out
