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

from collections.abc import Iterable, Sequence
from typing import Any

import numpy as np

from drivers.base import Piece, decoded
from drivers.can_codec import (
    _CRC8_TABLE,
    CanAssembler,
    FogqCanLayout,
    crc8_j1850,
    rows_from_signals,
)
from drivers.can_errors import ErrorTally
from drivers.can_rx import ERROR, RawFrames
from drivers.frames import SAMPLE_DTYPE

# (part index, signal) of each raw quantity, in the order of the decoded row.
FIELDS = (
    (0, "dtheta_x"), (0, "dtheta_y"), (1, "dtheta_z"),
    (1, "dv_x"), (2, "dv_y"), (2, "dv_z"),
    (3, "temp_gyro"), (3, "temp_accel"), (3, "status"), (3, "counter"), (3, "crc8"),
)
_CRC8 = np.array(_CRC8_TABLE, np.uint8)
_ORDER = np.arange(4)  # parts A, B, C, S: the order the device sends them in


def _segment(samples: list[tuple[bytes, float]]) -> tuple[np.ndarray, np.ndarray]:
    blob = np.frombuffer(b"".join(b for b, _ in samples), np.uint8).reshape(-1, 32)
    return blob, np.array([t for _, t in samples], np.float64)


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


def _crc8_position_tables(length: int) -> tuple[int, np.ndarray]:
    """A CRC of a fixed length is affine in the message bits: crc(x) = c0 ^ XOR_j T[j, x_j],
    with c0 the CRC of ``length`` zero bytes and T[j, b] the change byte value b at
    position j makes.  (31, 256) table lookups replace 31 sequential table steps."""
    zero = bytes(length)
    c0 = crc8_j1850(zero)
    table = np.zeros((length, 256), np.uint8)
    for j in range(length):
        for b in range(256):
            table[j, b] = crc8_j1850(zero[:j] + bytes([b]) + zero[j + 1:]) ^ c0
    return c0, table


_CRC_C0, _CRC_T = _crc8_position_tables(31)


def crc8_rows(blob: np.ndarray) -> np.ndarray:
    """CRC-8/SAE-J1850 of each row of an (n, 31) uint8 array."""
    if blob.shape[1] != _CRC_T.shape[0]:
        crc = np.full(blob.shape[0], 0xFF, np.uint8)
        for j in range(blob.shape[1]):
            crc = _CRC8[crc ^ blob[:, j]]
        return crc ^ np.uint8(0xFF)
    terms = _CRC_T[np.arange(blob.shape[1]), blob]
    return np.bitwise_xor.reduce(terms, axis=1) ^ np.uint8(_CRC_C0)


class BatchCanAssembler(CanAssembler):
    """:class:`CanAssembler` with the decoding done per block (module docstring)."""

    def __init__(self, layout: FogqCanLayout | None = None) -> None:
        super().__init__(layout)
        self.bits = SignalLayout(self.layout)
        # State between blocks, as in CanAssembler but with the parts as bytes only.
        self._parts: dict[int, bytes] = {}  # type: ignore[assignment]
        self._done: tuple[int, dict[int, bytes]] | None = None  # type: ignore[assignment]
        # All fields in one vectorized step: column (part), shift, mask, sign of each.
        f = self.bits.fields
        self._cols = np.array([p for p, _ in FIELDS])
        self._shift = np.array([b[0] for b in f], np.uint64)
        self._mask = np.array([(1 << b[1]) - 1 for b in f], np.uint64)
        self._half = np.array([1 << (b[1] - 1) if b[2] else 1 << 62 for b in f], np.int64)
        self._full = np.array([1 << b[1] if b[2] else 0 for b in f], np.int64)
        self._big = np.array([b[3] for b in f])
        self._any_big = bool(self._big.any())
        ids = sorted(self.layout.index)
        self._ids_sorted = np.array(ids, np.int64)
        self._parts_sorted = np.array([self.layout.index[i] for i in ids], np.int64)

    def _counters_of(self, data: np.ndarray, idx: np.ndarray) -> np.ndarray:
        cb = self.bits.counters
        le = data.view("<u8").reshape(-1)
        if all(b == cb[0] for b in cb) and not cb[0][3]:  # one place in every part (fogq)
            return self.bits.extract(le, le, cb[0])
        be = data.view(">u8").reshape(-1).astype(np.uint64)
        out = np.zeros(len(idx), np.int64)
        for p, bits in enumerate(cb):
            sel = idx == p
            if sel.any():
                out[sel] = self.bits.extract(le[sel], be[sel], bits)
        return out

    def _clean_groups(self, idx: np.ndarray, ks: np.ndarray, i: int, n: int) -> int:
        """How many whole samples start at message ``i`` in the plain form (parts A, B, C, S
        in order with one counter, each counter new), with no open sample before them: the
        rules then complete each of them, so they need no per-message work."""
        g = (n - i) // 4
        if g == 0:
            return 0
        parts = idx[i:i + 4 * g].reshape(g, 4)
        k = ks[i:i + 4 * g].reshape(g, 4)
        ok = (parts == _ORDER).all(axis=1) & (k == k[:, :1]).all(axis=1)
        ok[1:] &= k[1:, 0] != k[:-1, 0]
        k0 = int(k[0, 0])
        if k0 == self._poisoned or (self._done is not None and k0 == self._done[0]):
            ok[0] = False
        return g if ok.all() else int(np.argmin(ok))

    def feed(self, messages: Iterable[tuple[int, bytes | bytearray, float]]) -> np.ndarray:
        c, index = self.counters, self.layout.index
        ids: list[int] = []
        datas: list[bytes] = []
        times: list[float] = []
        for aid, raw, t in messages:
            idx = index.get(aid)
            if idx is None or len(raw) != 8:
                c.unknown += 1
                continue
            ids.append(idx)
            datas.append(bytes(raw))
            times.append(t)
        arr = np.frombuffer(b"".join(datas), np.uint8).reshape(len(ids), 8)
        return self._feed_known(np.array(ids, np.int64), arr, np.array(times, np.float64))

    def part_index(self, aid: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(part index, known mask) of arbitration ids: the DBC's four ids, vectorized."""
        pos = np.minimum(np.searchsorted(self._ids_sorted, aid), self._ids_sorted.size - 1)
        return self._parts_sorted[pos], self._ids_sorted[pos] == aid

    def _feed_known(self, idx_a: np.ndarray, arr: np.ndarray, t_a: np.ndarray) -> np.ndarray:
        """Messages of the four ids (part index, (n, 8) data bytes, host time) -> rows."""
        n = int(idx_a.size)
        if n == 0:
            return np.zeros(0, SAMPLE_DTYPE)
        self.counters.messages += n
        arr = np.ascontiguousarray(arr, np.uint8)
        ks_a = self._counters_of(arr, idx_a)
        if self._cur is None and n % 4 == 0 and self._clean_groups(idx_a, ks_a, 0, n) == n // 4:
            # The whole block is plain samples (the usual case): no per-message work at all.
            self._done = (int(ks_a[-1]), {p: arr[n - 4 + p].tobytes() for p in range(4)})
            self._poisoned = None
            return self._decode(arr.reshape(n // 4, 32), t_a[3::4])
        ids, ks, times = idx_a.tolist(), ks_a.tolist(), t_a.tolist()
        segments: list[tuple[np.ndarray, np.ndarray]] = []  # (blob (m, 32), t (m,)) in order
        single: list[tuple[bytes, float]] = []  # samples completed by the per-message rules
        i, next_try = 0, 0
        while i < n:
            if self._cur is None and i >= next_try:
                g = self._clean_groups(idx_a, ks_a, i, n)
                if g:
                    if single:
                        segments.append(_segment(single))
                        single = []
                    j = i + 4 * g
                    segments.append((arr[i:j].reshape(g, 32), t_a[i + 3:j:4]))
                    self._done = (ks[j - 1], {p: arr[j - 4 + p].tobytes() for p in range(4)})
                    self._poisoned = None
                    i = j
                    continue
                next_try = i + 8  # not plain here: a few messages by the rules first
            done = self._rule(ids[i], arr[i].tobytes(), ks[i])
            if done is not None:
                single.append((done, times[i]))
            i += 1
        if single:
            segments.append(_segment(single))
        if not segments:
            return np.zeros(0, SAMPLE_DTYPE)
        if len(segments) == 1:
            return self._decode(*segments[0])
        return self._decode(np.concatenate([b for b, _ in segments]),
                            np.concatenate([t for _, t in segments]))

    def _rule(self, idx: int, data: bytes, k: int) -> bytes | None:
        """CanAssembler.feed's rules for one message; the 32 bytes of a completed sample."""
        c = self.counters
        if k == self._cur:
            if idx in self._parts:
                if self._parts[idx] == data:
                    c.dup_messages += 1
                else:
                    c.conflicts += 1
                    self._poisoned, self._cur, self._parts = k, None, {}
                return None
            self._parts[idx] = data
        elif self._done is not None and k == self._done[0] and idx in self._done[1]:
            if self._done[1][idx] == data:
                c.dup_messages += 1
                return None
            self._close_open()
            c.conflicts += 1
            self._poisoned, self._done = k, None
            return None
        elif k == self._poisoned:
            return None
        else:
            self._close_open()
            self._poisoned = None
            self._cur, self._parts = k, {idx: data}
        if len(self._parts) == 4:
            parts = self._parts
            self._done = (k, parts)
            self._cur, self._parts = None, {}
            return parts[0] + parts[1] + parts[2] + parts[3]
        return None

    def _decode(self, blob: np.ndarray, t: np.ndarray) -> np.ndarray:
        """Rows of the completed samples ``blob`` (n, 32): CRC-8 checked, signals scaled."""
        n = blob.shape[0]
        c, L = self.counters, self.layout
        blob = np.ascontiguousarray(blob)
        w = blob.view("<u8")[:, self._cols]  # (n, fields): each field's message word
        if self._any_big:
            w = np.where(self._big, blob.view(">u8").astype(np.uint64)[:, self._cols], w)
        raw = ((w >> self._shift) & self._mask).astype(np.int64)
        raw -= np.where(raw >= self._half, self._full, 0)
        crc = crc8_rows(blob[:, :31]).astype(np.int64)
        good = crc == raw[:, 10]
        ng = int(good.sum())
        c.crc_errors += n - ng
        c.samples += ng
        if ng < n:
            raw, t = raw[good], t[good]
        return rows_from_signals(raw, t, L)


def feed_blocks(asm: CanAssembler, blocks: Sequence[tuple[float, Sequence[Any]]]) -> list[Piece]:
    """Several received blocks ``(host time, [can.Message])`` in one assembler call (what
    :func:`drivers.can_driver.feed_messages` does for one block): :func:`feed_frames` of
    their :class:`~drivers.can_rx.RawFrames`."""
    return feed_frames(asm, [RawFrames.from_messages(list(b), t) for t, b in blocks])


def feed_frames(asm: CanAssembler, blocks: Sequence[RawFrames]) -> list[Piece]:
    """Received blocks in one assembler call: data frames get their block's host time,
    error frames are counted by class (:mod:`drivers.can_errors`), remote frames, frames of
    other ids and frames not 8 bytes long as unknown.  Returns the rows, then the CRC errors
    and the bus errors found in them as one event each (if any).  With a
    :class:`BatchCanAssembler` nothing here loops over messages in Python (error frames
    aside)."""
    crc0 = asm.counters.crc_errors
    c = asm.counters
    errors = ErrorTally(c)
    for b in blocks:
        for e in b.error_frames():
            errors.add(e)
    if not isinstance(asm, BatchCanAssembler):  # the per-message reference assembler
        triples = []
        for b in blocks:
            ok, other = _data_frames(b)
            c.unknown += other
            triples += [(int(b.ids[i]), b.data[i].tobytes(), b.t) for i in np.flatnonzero(ok)]
        return decoded(asm.feed(triples), crc0, c.crc_errors) + errors.event()
    ids, datas, times = [], [], []
    for b in blocks:
        n = len(b)
        if not n:
            continue
        idx, known = asm.part_index(b.ids)
        if b.flags is not None or b.length is not None:
            ok, other = _data_frames(b)
            c.unknown += other
            known &= ok
            c.unknown += int(np.count_nonzero(ok)) - int(np.count_nonzero(known))
        else:
            c.unknown += n - int(np.count_nonzero(known))
        if not known.all():
            idx, data = idx[known], b.data[known]
        else:
            data = b.data
        ids.append(idx)
        datas.append(data)
        times.append(np.full(idx.size, b.t))
    if not ids:
        return errors.event()
    if len(ids) == 1:
        rows = asm._feed_known(ids[0], datas[0], times[0])
    else:
        rows = asm._feed_known(np.concatenate(ids), np.concatenate(datas), np.concatenate(times))
    return decoded(rows, crc0, c.crc_errors) + errors.event()


def _data_frames(b: RawFrames) -> tuple[np.ndarray, int]:
    """(mask of the 8-byte data frames, how many frames are neither those nor error
    frames: remote frames and frames of another length, counted as unknown)."""
    ok = np.ones(len(b), bool)
    err = np.zeros(len(b), bool)
    if b.flags is not None:
        err = (b.flags & ERROR) != 0
        ok &= b.flags == 0
    if b.length is not None:
        ok &= b.length == 8
    return ok, int(np.count_nonzero(~ok & ~err))
