"""``fogq``: the bench's own increment frame for the FOG/Q-Flex IMU (48 bytes, big-endian).

Full specification with a worked example in docs/frames.md.  Summary:

    0  4  sync            A5 5A 46 51
    4  4  counter         uint32, +1 per sample, wraps at 2**32
    8 18  delta-theta xyz int48 x3, LSB 2**-40 rad   (9.09e-13 rad; +-128 rad per sample)
   26 12  delta-v xyz     int32 x3, LSB 2**-28 m/s   (3.73e-9 m/s; +-8 m/s per sample)
   38  2  gyro temp       int16, LSB 2**-8 deg C
   40  2  accel temp      int16, LSB 2**-8 deg C
   42  2  status          uint16 (bits below)
   44  4  CRC-32/MPEG-2 over bytes 0-43

At 2 kHz one LSB per sample is 1.8e-9 rad/s = 3.7e-4 deg/h and 7.5e-6 m/s^2 = 0.76 ug.
"""

from __future__ import annotations

import numpy as np

from drivers.codecs import FrameCodec, as_rows
from drivers.frames import SAMPLE_DTYPE

SYNC = bytes.fromhex("A55A4651")
DTHETA_LSB = 2.0**-40  # rad
DV_LSB = 2.0**-28  # m/s
TEMP_LSB = 2.0**-8  # deg C
INT48_MAX = (1 << 47) - 1
INT32_MAX = (1 << 31) - 1

# Status word bits.
GYRO_VALID = 0x0007  # bits 0-2: gyro x, y, z valid
ACCEL_VALID = 0x0070  # bits 4-6: accel x, y, z valid
GYRO_OVERRANGE = 0x0700  # bits 8-10: gyro x, y, z saturated during the interval
ACCEL_OVERRANGE = 0x7000  # bits 12-14: accel x, y, z saturated during the interval
BIT_FAIL = 0x8000  # bit 15: built-in test failure
STATUS_OK = GYRO_VALID | ACCEL_VALID  # 0x0077
_FAULTS = GYRO_OVERRANGE | ACCEL_OVERRANGE | BIT_FAIL

RAW_DTYPE = np.dtype(
    [
        ("sync", ">u4"),
        ("counter", ">u4"),
        ("dtheta", "u1", (18,)),
        ("dv", ">i4", (3,)),
        ("temp_gyro", ">i2"),
        ("temp_accel", ">i2"),
        ("status", ">u2"),
        ("crc", ">u4"),
    ]
)
assert RAW_DTYPE.itemsize == 48


def status_valid(status: np.ndarray) -> np.ndarray:
    """All six valid bits set and no overrange or BIT-failure bit (reserved bits ignored)."""
    st = np.asarray(status, np.uint16)
    return (st & (STATUS_OK | _FAULTS)) == STATUS_OK


class FogqCodec(FrameCodec):
    """Codec for the ``fogq`` increment frame; decodes to delta-angle [rad] and
    delta-velocity [m/s] over each sample interval."""

    format = "fogq"
    frame_size = 48
    counter_bits = 32
    sync = SYNC
    sample_kind = "increment"

    def decode_frames(self, frames: np.ndarray) -> np.ndarray:
        raw = np.ascontiguousarray(frames, np.uint8).view(RAW_DTYPE).reshape(-1)
        n = raw.size
        # int48 -> int64: put the 6 bytes in the high end of a big-endian int64 and shift
        # right arithmetically, which sign-extends.
        wide = np.zeros((n, 3, 8), np.uint8)
        wide[:, :, :6] = raw["dtheta"].reshape(n, 3, 6)
        dth = wide.view(">i8").reshape(n, 3).astype(np.int64) >> 16
        out = np.zeros(n, SAMPLE_DTYPE)
        out["seq"] = raw["counter"]
        out["gyro"] = dth * DTHETA_LSB
        out["accel"] = raw["dv"] * DV_LSB
        out["temperature"] = raw["temp_gyro"] * TEMP_LSB
        out["temperature_accel"] = raw["temp_accel"] * TEMP_LSB
        out["status"] = raw["status"]
        out["valid"] = status_valid(raw["status"])
        return out

    def encode(
        self,
        seq: np.ndarray | int,
        gyro: np.ndarray,
        accel: np.ndarray,
        temperature: np.ndarray | float = 25.0,
        status: np.ndarray | int = STATUS_OK,
        temperature_accel: np.ndarray | float | None = None,
        saturate: bool = False,
    ) -> bytes:
        """Frames for N samples: seq (modulo 2**32), gyro (N, 3) delta-angle rad, accel
        (N, 3) delta-velocity m/s, temperatures deg C, status uint16.  Values are rounded to
        the LSB.  Out-of-range increments raise ValueError, or with ``saturate`` are clipped
        to full scale with the axis's over-range status bit set, as the firmware does."""
        g = as_rows("gyro", gyro, None, 3)
        n = g.shape[0]
        a = as_rows("accel", accel, n, 3)
        tg = as_rows("temperature", temperature, n, None)
        ta = tg if temperature_accel is None else as_rows(
            "temperature_accel", temperature_accel, n, None
        )
        qg = np.rint(g / DTHETA_LSB)
        qa = np.rint(a / DV_LSB)
        s = np.atleast_1d(np.asarray(status, np.int64))
        if np.any((s < 0) | (s > 0xFFFF)):
            raise ValueError("fogq status must be in 0..65535")
        if saturate:
            over_g, over_a = np.abs(qg) > INT48_MAX, np.abs(qa) > INT32_MAX
            axis = np.arange(3)  # over-range bits: gyro 8 + axis, accel 12 + axis
            s = s | (over_g.astype(np.int64) << (8 + axis)).sum(1)
            s = s | (over_a.astype(np.int64) << (12 + axis)).sum(1)
            qg = np.clip(qg, -INT48_MAX, INT48_MAX)
            qa = np.clip(qa, -INT32_MAX, INT32_MAX)
        if np.any(np.abs(qg) > INT48_MAX):
            raise ValueError(f"fogq delta-theta exceeds +-{INT48_MAX * DTHETA_LSB:.3f} rad")
        if np.any(np.abs(qa) > INT32_MAX):
            raise ValueError(f"fogq delta-v exceeds +-{INT32_MAX * DV_LSB:.3f} m/s")
        qt = np.rint(np.stack([tg, ta], axis=1) / TEMP_LSB)
        if np.any(np.abs(qt) > 32767):
            raise ValueError("fogq temperatures must be within +-127.99 deg C")
        q = np.atleast_1d(np.asarray(seq, np.int64))
        if q.ndim != 1 or (q.size != n and q.size != 1):
            raise ValueError(f"seq must be a scalar or have {n} values, got shape {q.shape}")
        raw = np.zeros(n, RAW_DTYPE)
        raw["sync"] = int.from_bytes(SYNC, "big")
        raw["counter"] = q % (1 << 32)
        be = (qg.astype(np.int64) << 16).astype(">i8").view(np.uint8).reshape(n, 3, 8)
        raw["dtheta"] = be[:, :, :6].reshape(n, 18)
        raw["dv"] = qa.astype(np.int64)
        raw["temp_gyro"] = qt[:, 0].astype(np.int64)
        raw["temp_accel"] = qt[:, 1].astype(np.int64)
        raw["status"] = s
        return self._with_crc(raw.view(np.uint8).reshape(n, 48))
