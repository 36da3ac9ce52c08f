"""KVH 1750/1725 "Format A" frames (36 bytes, big-endian), see docs/frames.md.

    0  4  sync FE 81 FF 55
    4 12  gyro x, y, z   float32   rad/s (=ROTFMT,RATE) or rad (=ROTFMT,DELTA)
   16 12  accel x, y, z  float32   g (9.80665 m/s^2), or g*s in delta output
   28  1  status         uint8     bits 0-2 gyro x/y/z valid, 4-6 accel x/y/z valid
   29  1  sequence       uint8     increments by one per sample, wraps at 256
   30  2  temperature    int16     deg C
   32  4  CRC-32/MPEG-2 over bytes 0-31
"""

from __future__ import annotations

import numpy as np

from drivers.codecs import FrameCodec, as_rows
from drivers.frames import SAMPLE_DTYPE

G = 9.80665  # m/s^2 per g, the conventional value the KVH data sheet uses
STATUS_ALL_VALID = 0x77
GYRO_MODES = ("rate", "delta")

RAW_DTYPE = np.dtype(
    [
        ("sync", ">u4"),
        ("gyro", ">f4", (3,)),
        ("accel", ">f4", (3,)),
        ("status", "u1"),
        ("seq", "u1"),
        ("temperature", ">i2"),
        ("crc", ">u4"),
    ]
)
assert RAW_DTYPE.itemsize == 36


class KvhFormatA(FrameCodec):
    """Codec for KVH 1750/1725 Format A.  ``gyro`` says what the unit was set to output
    (``=ROTFMT,RATE`` or ``=ROTFMT,DELTA``); the numbers are decoded the same way, the
    setting only fixes their meaning (``sample_kind`` "rate" or "increment")."""

    format = "kvh1750"
    frame_size = 36
    counter_bits = 8
    sync = bytes.fromhex("FE81FF55")

    def __init__(self, gyro: str = "rate") -> None:
        if gyro not in GYRO_MODES:
            raise ValueError(f"kvh1750 gyro must be one of {GYRO_MODES}, got {gyro!r}")
        super().__init__()
        self.gyro = gyro
        self.sample_kind = "rate" if gyro == "rate" else "increment"

    def decode_frames(self, frames: np.ndarray) -> np.ndarray:
        raw = np.ascontiguousarray(frames, np.uint8).view(RAW_DTYPE).reshape(-1)
        out = np.zeros(raw.size, SAMPLE_DTYPE)
        out["seq"] = raw["seq"]
        out["gyro"] = raw["gyro"]
        out["accel"] = raw["accel"] * np.float64(G)
        out["temperature"] = raw["temperature"]
        out["temperature_accel"] = np.nan
        st = raw["status"]
        out["status"] = st
        out["valid"] = (st & STATUS_ALL_VALID) == STATUS_ALL_VALID
        return out

    def encode(
        self,
        seq: np.ndarray | int,
        gyro: np.ndarray,
        accel: np.ndarray,
        temperature: np.ndarray | float = 25.0,
        status: np.ndarray | int = STATUS_ALL_VALID,
    ) -> bytes:
        """Frames for N samples: seq (taken modulo 256), gyro (N, 3) rad/s or rad,
        accel (N, 3) m/s^2 or m/s, temperature deg C (rounded), status uint8."""
        g = as_rows("gyro", gyro, None, 3)
        n = g.shape[0]
        a = as_rows("accel", accel, n, 3)
        t = np.rint(as_rows("temperature", temperature, n, None))
        if np.any(np.abs(t) > 32767):
            raise ValueError("temperature must fit int16 deg C (-32768..32767)")
        s = np.atleast_1d(np.asarray(status, np.int64))
        if np.any((s < 0) | (s > 0xFF)):
            raise ValueError("kvh1750 status must be in 0..255")
        q = np.atleast_1d(np.asarray(seq, np.int64))
        if q.ndim != 1 or (q.size != n and q.size != 1):
            raise ValueError(f"seq must be a scalar or have {n} values, got shape {q.shape}")
        with np.errstate(over="ignore"):
            g32, a32 = g.astype(np.float32), (a / G).astype(np.float32)
        if not (np.all(np.isfinite(g32)) and np.all(np.isfinite(a32))):
            raise ValueError("gyro/accel values overflow float32")
        raw = np.zeros(n, RAW_DTYPE)
        raw["sync"] = 0xFE81FF55
        raw["gyro"] = g32
        raw["accel"] = a32
        raw["status"] = s
        raw["seq"] = q % 256
        raw["temperature"] = t
        return self._with_crc(raw.view(np.uint8).reshape(n, 36))
