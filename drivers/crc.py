"""CRC-32/MPEG-2 (poly 0x04C11DB7, init 0xFFFFFFFF, no reflection, xorout 0), vectorized.

``crc32_mpeg2_rows`` computes the CRC of many equal-length messages at once: the rows of an
(N, L) uint8 array.  It walks the L bytes two words at a time with two 65536-entry tables
(a "slicing by 2x16 bits" variant of the table-driven CRC), so the Python-level loop runs
L/4 times whatever N is; each step is a handful of numpy operations over N values.
"""

from __future__ import annotations

import zlib

import numpy as np

POLY = 0x04C11DB7
INIT = 0xFFFFFFFF


def _shift(v: np.ndarray, nbits: int = 32) -> np.ndarray:
    """Clock ``nbits`` zero bits through the register: v * x^nbits mod P, for every v."""
    v = v.astype(np.uint64)
    for _ in range(nbits):
        top = (v >> np.uint64(31)) & np.uint64(1)
        v = ((v << np.uint64(1)) & np.uint64(0xFFFFFFFF)) ^ (top * np.uint64(POLY))
    return v.astype(np.uint32)


# After xoring a 32-bit big-endian word into the register, the new register is
# F(x) = x * x^32 mod P, which is linear: F(x) = F(x & 0xFFFF0000) ^ F(x & 0xFFFF).
_IDX = np.arange(1 << 16, dtype=np.uint64)
_T_HI = _shift(_IDX << np.uint64(16))
_T_LO = _shift(_IDX)
del _IDX

# Byte-wise table for the scalar reference and for message tails that are not whole words.
_T8 = _shift(np.arange(256, dtype=np.uint64) << np.uint64(24), 8)


def crc32_mpeg2(data: bytes | bytearray | memoryview) -> int:
    """CRC of one message (scalar reference, byte-at-a-time)."""
    crc = INIT
    t8 = _T8.tolist()
    for b in bytes(data):
        crc = ((crc << 8) & 0xFFFFFFFF) ^ t8[((crc >> 24) ^ b) & 0xFF]
    return crc


# Bit-reversal of every byte value.  CRC-32/MPEG-2 is the bit-mirror image of the reflected
# CRC-32 that zlib implements in C (same polynomial and init; zlib adds a final xor), so
# mirroring the input bytes and the result turns zlib.crc32 into a fast scalar MPEG-2 CRC.
_REV8 = bytes(int(f"{i:08b}"[::-1], 2) for i in range(256))


def crc32_mpeg2_fast(data: bytes) -> int:
    """CRC of one message via zlib (about 1 us for a frame); equal to :func:`crc32_mpeg2`."""
    r = zlib.crc32(data.translate(_REV8)) ^ 0xFFFFFFFF
    return int.from_bytes(r.to_bytes(4, "little").translate(_REV8), "big")


def crc32_mpeg2_rows(rows: np.ndarray) -> np.ndarray:
    """CRC of every row of an (N, L) uint8 array; returns (N,) uint32."""
    rows = np.asarray(rows)
    if rows.ndim != 2 or rows.dtype != np.uint8:
        raise ValueError(f"rows must be a 2-D uint8 array, got {rows.dtype} {rows.shape}")
    n, length = rows.shape
    crc = np.full(n, INIT, np.uint32)
    if n == 0:
        return crc
    nwords = length // 4
    if nwords:
        words = np.ascontiguousarray(rows[:, : 4 * nwords]).view(">u4").astype(np.uint32)
        mask = np.uint32(0xFFFF)
        s16 = np.uint32(16)
        for j in range(nwords):
            x = crc ^ words[:, j]
            crc = _T_HI[x >> s16] ^ _T_LO[x & mask]
    for j in range(4 * nwords, length):
        idx = (crc >> np.uint32(24)) ^ rows[:, j].astype(np.uint32)
        crc = (crc << np.uint32(8)) ^ _T8[idx]
    return crc
