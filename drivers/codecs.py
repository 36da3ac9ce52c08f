"""Frame codecs: the shared sync/CRC framer and the registry by format name.

A codec is a pure object: bytes in (split anywhere), decoded rows out.  Every concrete
format here is fixed length, starts with a 4-byte sync word and ends with a big-endian
CRC-32/MPEG-2 over all bytes before it, so one framer serves them all:

* sync candidates are found with numpy over the whole buffer, their CRCs computed at once
  (:func:`drivers.crc.crc32_mpeg2_rows`), and the valid ones accepted left to right, skipping
  any that overlap an accepted frame.  That is exactly what a byte-at-a-time decoder does
  (at a sync word with a good CRC take the frame, otherwise skip one byte), so the output
  does not depend on how the input was split.
* the last ``frame_size - 1`` bytes, which may start a frame, are kept for the next feed.
"""

from __future__ import annotations

import importlib

import numpy as np
from numpy.lib.stride_tricks import sliding_window_view

from drivers.crc import crc32_mpeg2_fast, crc32_mpeg2_rows
from drivers.frames import SAMPLE_DTYPE, CodecCounters

# format name -> "module:Class"; imported lazily.
FORMATS: dict[str, str] = {
    "kvh1750": "drivers.codec_kvh:KvhFormatA",
    "fogq": "drivers.codec_fogq:FogqCodec",
}


def make_codec(format: str, **opts: object) -> FrameCodec:
    """A fresh codec for ``format`` (see :data:`FORMATS`); ``opts`` go to its constructor,
    e.g. ``make_codec("kvh1750", gyro="delta")``."""
    if format not in FORMATS:
        allowed = ", ".join(sorted(FORMATS))
        raise ValueError(f"unknown frame format {format!r}; allowed formats: {allowed}")
    modname, clsname = FORMATS[format].split(":")
    cls = getattr(importlib.import_module(modname), clsname)
    return cls(**opts)


class FrameCodec:
    """Base of fixed-length, sync-word, trailing-CRC-32 frame codecs.

    Subclasses set ``format``, ``frame_size``, ``counter_bits``, ``sync`` and implement
    ``decode_frames`` (rows of raw frames -> SAMPLE_DTYPE) and ``encode``.
    """

    format: str = ""
    frame_size: int = 0
    counter_bits: int = 0
    sync: bytes = b""
    sample_kind: str = "rate"  # solver sample kind of the decoded gyro/accel: "rate" or "increment"
    # Buffers up to this size are scanned with bytes.find and a zlib-based CRC: a live
    # reader feeds a few frames at a time, where numpy's per-call overhead would dominate.
    # Both paths give identical results (tests run each against a reference decoder).
    small_feed_bytes: int = 2048

    def __init__(self) -> None:
        if len(self.sync) != 4 or self.frame_size <= 8:
            raise TypeError(f"{type(self).__name__} does not define a valid frame layout")
        self.counters = CodecCounters()
        self._tail = b""
        self._skip_pending = False  # bytes were skipped since the last accepted frame
        self._sync_arr = np.frombuffer(self.sync, np.uint8)

    # -- framing ---------------------------------------------------------------------------
    @property
    def pending(self) -> int:
        """Bytes held back for the next feed (a possible partial frame)."""
        return len(self._tail)

    def feed_frames(self, data: bytes | bytearray | memoryview) -> np.ndarray:
        """Accept bytes; return the raw frames (N, frame_size) uint8 that are complete and
        pass the CRC, in stream order, and update the counters."""
        F = self.frame_size
        raw = self._tail + bytes(data)
        L = len(raw)
        if L < F:
            self._tail = raw
            return np.zeros((0, F), np.uint8)
        if L <= self.small_feed_bytes:
            return self._feed_small(raw)
        buf = np.frombuffer(raw, np.uint8)
        nstart = L - F + 1  # positions that hold a complete candidate
        s = self._sync_arr
        cand = np.flatnonzero(buf[:nstart] == s[0])
        for k in range(1, 4):
            cand = cand[buf[cand + k] == s[k]]
        rows = sliding_window_view(buf, F)[cand]
        stored = np.ascontiguousarray(rows[:, F - 4 :]).view(">u4").ravel()
        ok = crc32_mpeg2_rows(rows[:, : F - 4]) == stored
        good = cand[ok]
        if good.size > 1 and np.any(np.diff(good) < F):
            sel = self._non_overlapping(good)
        else:
            sel = np.ones(good.size, bool)
        acc = good[sel]
        if acc.size == cand.size:  # the common case: every candidate is a frame, no copy
            frames = rows
        else:
            frames = rows[np.flatnonzero(ok)[sel]]

        failed = cand[~ok]
        if failed.size:
            # A failed candidate inside an accepted frame was never a candidate at all.
            j = np.searchsorted(acc, failed, side="right") - 1
            inside = (j >= 0) & (failed < acc[np.maximum(j, 0)] + F) if acc.size else None
            n_err = failed.size - (int(np.count_nonzero(inside)) if inside is not None else 0)
            self.counters.crc_errors += n_err

        end_last = int(acc[-1]) + F if acc.size else 0
        keep_from = max(end_last, nstart)
        c = self.counters
        c.frames += acc.size
        c.bytes_skipped += keep_from - F * acc.size
        if acc.size:
            prev_end = np.empty_like(acc)
            prev_end[0] = 0
            prev_end[1:] = acc[:-1] + F
            after_skip = acc > prev_end
            after_skip[0] |= self._skip_pending
            c.resyncs += int(np.count_nonzero(after_skip))
            self._skip_pending = keep_from > end_last
        else:
            self._skip_pending = self._skip_pending or keep_from > 0
        self._tail = buf[keep_from:].tobytes()
        return frames

    def _feed_small(self, raw: bytes) -> np.ndarray:
        """The byte-at-a-time definition, jumping between sync words with bytes.find."""
        F, L, sync = self.frame_size, len(raw), self.sync
        c = self.counters
        frames: list[bytes] = []
        p = 0  # start of the bytes not yet in a frame or skipped
        skipping = self._skip_pending
        last = L - F  # last position that holds a complete candidate
        q = raw.find(sync, 0, last + 4)
        while q != -1:
            fr = raw[q : q + F]
            if crc32_mpeg2_fast(fr[:-4]) == int.from_bytes(fr[-4:], "big"):
                if q > p:
                    c.bytes_skipped += q - p
                    skipping = True
                c.resyncs += skipping
                skipping = False
                frames.append(fr)
                p = q + F
                q = raw.find(sync, p, last + 4) if p <= last else -1
            else:
                c.crc_errors += 1
                q = raw.find(sync, q + 1, last + 4)
        keep_from = max(p, last + 1)
        if keep_from > p:
            c.bytes_skipped += keep_from - p
            skipping = True
        c.frames += len(frames)
        self._skip_pending = skipping
        self._tail = raw[keep_from:]
        if not frames:
            return np.zeros((0, F), np.uint8)
        return np.frombuffer(bytearray(b"".join(frames)), np.uint8).reshape(-1, F)

    def _non_overlapping(self, starts: np.ndarray) -> np.ndarray:
        # Rare (a sync word and a valid CRC inside a valid frame): resolve left to right.
        sel = np.zeros(starts.size, bool)
        end = -1
        for i, p in enumerate(starts.tolist()):
            if p >= end:
                sel[i] = True
                end = p + self.frame_size
        return sel

    def feed(self, data: bytes | bytearray | memoryview) -> np.ndarray:
        """Accept bytes; return SAMPLE_DTYPE rows (seq = raw counter, times 0) for every
        complete frame with a valid CRC."""
        return self.decode_frames(self.feed_frames(data))

    def flush(self) -> np.ndarray:
        """End of stream: the held-back tail cannot complete a frame; count it as skipped.
        Returns the (always empty, for fixed-length formats) rows it completes."""
        if self._tail:
            self.counters.bytes_skipped += len(self._tail)
            self._skip_pending = True
            self._tail = b""
        return np.zeros(0, SAMPLE_DTYPE)

    def reset(self) -> None:
        """Drop the tail and zero the counters (e.g. a new stream)."""
        self.counters.reset()
        self._tail = b""
        self._skip_pending = False

    # -- format specific -------------------------------------------------------------------
    def decode_frames(self, frames: np.ndarray) -> np.ndarray:  # pragma: no cover
        raise NotImplementedError

    def encode(self, seq, gyro, accel, temperature, status) -> bytes:  # pragma: no cover
        raise NotImplementedError

    def _with_crc(self, raw: np.ndarray) -> bytes:
        """Fill the trailing CRC of packed frames (N, frame_size) uint8 and return bytes."""
        F = self.frame_size
        crc = crc32_mpeg2_rows(raw[:, : F - 4])
        raw[:, F - 4 :] = crc.astype(">u4").view(np.uint8).reshape(-1, 4)
        return raw.tobytes()


def as_rows(name: str, value: object, n: int | None, width: int | None) -> np.ndarray:
    """Validate and broadcast an encode() argument to (n,) or (n, width) float64."""
    a = np.asarray(value, dtype=np.float64)
    if width is None:
        a = np.atleast_1d(a)
        if a.ndim != 1:
            raise ValueError(f"{name} must be a scalar or 1-D array, got shape {a.shape}")
    else:
        a = np.atleast_2d(a)
        if a.ndim != 2 or a.shape[1] != width:
            raise ValueError(f"{name} must have shape (N, {width}), got {a.shape}")
    if n is not None and a.shape[0] != n:
        if a.shape[0] == 1:
            a = np.repeat(a, n, axis=0)
        else:
            raise ValueError(f"{name} has {a.shape[0]} rows, expected {n}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name} contains NaN or infinite values")
    return a
