"""A simulated FOG/Q-Flex IMU on a python-can bus (the virtual bus by default), read by the
real CAN driver: the four ``fogq`` CAN messages per sample, and error frames on request.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from drivers.sim.device import _PacedDevice
from drivers.sim.faults import CORRUPT, INCOMPLETE, LOST, SENT


class SimCanDevice(_PacedDevice):
    """A FOG/Q-Flex IMU sending the four fogq CAN messages per sample on a python-can bus
    (by default the in-process ``virtual`` interface on ``channel``)."""

    status_ok = 0x0077

    def __init__(self, channel: str = "benchd-sim", *, bus: Any = None, dbc: str | None = None,
                 **kw: Any) -> None:
        import can

        from drivers.can_codec import CanEncoder, FogqCanLayout

        super().__init__(sample_kind=kw.pop("sample_kind", "increment"), **kw)
        self.channel = channel
        self._own_bus = bus is None
        self.bus = bus if bus is not None else can.Bus(interface="virtual", channel=channel)
        self.encoder = CanEncoder(FogqCanLayout(dbc))
        self._Message = can.Message

    def _emit_samples(self, k0: int, gyro: np.ndarray, accel: np.ndarray) -> None:
        n = gyro.shape[0]
        fate, dup, invalid = self._fates(k0, n)
        f, rng = self._f, self._rng
        drop = (fate == SENT) & (rng.random(n) < f.drop_message)
        fate[drop] = INCOMPLETE
        if self._is_end(k0 + n - 1) and drop[-1]:
            drop[-1], fate[-1] = False, SENT
        dupm = (fate == SENT) & (rng.random(n) < f.dup_message)
        part = rng.integers(0, 4, (n,))
        byte = rng.integers(1, 8, (n,))
        bit = rng.integers(0, 8, (n,))
        status = np.where(invalid, self.status_ok & ~1, self.status_ok)
        seq = np.arange(k0, k0 + n, dtype=np.int64)
        temp = float(np.mean(self._temperatures(k0, n)))  # the CAN encoder takes one per call
        msgs = self.encoder.encode(seq, gyro, accel, temp, temp, status)
        self.record.add(fate, dup, invalid, np.zeros(n, np.int64))
        self._wait_until(float(self._emit_time(np.array([k0 + n - 1]))[0]))
        ext = self.encoder.layout.extended
        errors: dict[int, list[tuple[int, int]]] = {}
        for k, bits, ctrl in f.bus_errors:
            if k0 <= k < k0 + n:
                errors.setdefault(k - k0, []).append((bits, ctrl))
        for i in range(n):
            for bits, ctrl in errors.get(i - 1, ()):  # right after sample i - 1
                self._send_error_frame(bits, ctrl)
            if fate[i] == LOST:
                continue
            parts = list(msgs[i])
            if fate[i] == CORRUPT:
                aid, d = parts[part[i]]
                b = bytearray(d)
                b[byte[i]] ^= 1 << int(bit[i])
                parts[part[i]] = (aid, bytes(b))
            elif fate[i] == INCOMPLETE:
                del parts[part[i]]
            elif dupm[i]:
                parts.insert(part[i] + 1, parts[part[i]])
                self.record.dup_messages += 1
            if dup[i]:
                self.record.dup_messages += len(parts)
                parts = parts + parts
            for j, (aid, d) in enumerate(parts):
                self.bus.send(self._Message(arbitration_id=aid, data=d,
                                            is_extended_id=ext[j % 4]))
        for bits, ctrl in errors.get(n - 1, ()):
            self._send_error_frame(bits, ctrl)

    def _send_error_frame(self, bits: int, ctrl: int) -> None:
        self.bus.send(self._Message(is_error_frame=True, arbitration_id=bits,
                                    data=bytes([0, ctrl, 0, 0, 0, 0, 0, 0])))
        self.record.error_frames += 1

    def _close_link(self) -> None:
        if self._own_bus and self.bus is not None:
            self.bus.shutdown()
            self.bus = None
