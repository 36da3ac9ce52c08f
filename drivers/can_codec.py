"""FOG/Q-Flex increments on classic CAN: the shipped DBC (``fogq_can.dbc``), an encoder for the
simulated device and the sample assembler of the readers.

One sample is four 8-byte messages, FOGQ_A (dtheta x, y), FOGQ_B (dtheta z, dv x), FOGQ_C
(dv y, z), FOGQ_S (status, temperatures, CRC-8), each carrying the 8-bit rolling counter.
All bit packing is cantools' (``Message.encode/decode`` with ``scaling=False``); scaling to SI
uses the DBC's own scale factors, vectorized.

Assembly by rolling counter (:class:`CanAssembler`): parts of one counter are collected until
all four are present and the CRC matches.  A message of another counter closes an open
sample as ``incomplete`` (dropped); a repeated part with identical bytes is counted in
``dup_messages`` and ignored (also right after the sample completed, so a re-sent sample is
never delivered twice); a repeated part with different bytes drops the sample as a
``conflict``, and the rest of that counter's parts are ignored.  Parts are never merged
across counters.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

import cantools
import numpy as np

from drivers.codec_fogq import STATUS_OK, status_valid
from drivers.frames import SAMPLE_DTYPE, CodecCounters, _Counters

DBC_PATH = Path(__file__).with_name("fogq_can.dbc")
PARTS = ("FOGQ_A", "FOGQ_B", "FOGQ_C", "FOGQ_S")
# (message, signal) of each SI quantity, in SAMPLE_DTYPE order.
GYRO_SIGNALS = (("FOGQ_A", "dtheta_x"), ("FOGQ_A", "dtheta_y"), ("FOGQ_B", "dtheta_z"))
ACCEL_SIGNALS = (("FOGQ_B", "dv_x"), ("FOGQ_C", "dv_y"), ("FOGQ_C", "dv_z"))
COUNTER_BITS = 8


def crc8_j1850(data: bytes) -> int:
    """CRC-8/SAE-J1850: poly 0x1D, init 0xFF, no reflection, xorout 0xFF."""
    crc = 0xFF
    for b in data:
        crc = _CRC8_TABLE[crc ^ b]
    return crc ^ 0xFF


def _crc8_table() -> list[int]:
    table = []
    for i in range(256):
        c = i
        for _ in range(8):
            c = ((c << 1) ^ 0x1D) & 0xFF if c & 0x80 else (c << 1) & 0xFF
        table.append(c)
    return table


_CRC8_TABLE = _crc8_table()


class FogqCanLayout:
    """The DBC, checked to hold the four messages and signals the assembler relies on."""

    def __init__(self, dbc: str | Path | None = None) -> None:
        path = Path(dbc) if dbc is not None else DBC_PATH
        try:
            self.db = cantools.database.load_file(str(path))
        except FileNotFoundError:
            raise ValueError(f"DBC file {path} does not exist") from None
        except Exception as err:
            raise ValueError(f"DBC file {path} could not be parsed: {err}") from err
        self.path = path
        names = {m.name for m in self.db.messages}
        missing = [p for p in PARTS if p not in names]
        if missing:
            raise ValueError(f"DBC file {path}: missing messages {missing}; needs {list(PARTS)}")
        self.messages = [self.db.get_message_by_name(p) for p in PARTS]
        for m in self.messages:
            sig = {s.name for s in m.signals}
            if "counter" not in sig or m.length != 8:
                raise ValueError(
                    f"DBC file {path}: message {m.name} needs 8 bytes and a 'counter' signal"
                )
        self.ids = [m.frame_id for m in self.messages]
        self.index = {fid: i for i, fid in enumerate(self.ids)}
        self.extended = [m.is_extended_frame for m in self.messages]

        def scale(msg: str, sig: str) -> float:
            return float(self.db.get_message_by_name(msg).get_signal_by_name(sig).scale)

        self.gyro_lsb = np.array([scale(m, s) for m, s in GYRO_SIGNALS])
        self.accel_lsb = np.array([scale(m, s) for m, s in ACCEL_SIGNALS])
        self.temp_lsb = scale("FOGQ_S", "temp_gyro")
        # LSB of the eight physical signals in row order (gyro x y z, accel x y z, temps)
        self.lsb8 = np.concatenate([self.gyro_lsb, self.accel_lsb, [self.temp_lsb] * 2])


@dataclass
class CanCounters(_Counters):
    """Message-level accounting of the assembler.

    messages      messages seen with one of the four ids
    samples       complete samples with a good CRC
    incomplete    samples closed with parts missing (dropped)
    dup_messages  repeated parts with identical bytes (ignored)
    conflicts     samples dropped because a part repeated with different bytes
    crc_errors    complete samples whose CRC-8 failed (dropped)
    unknown       data or remote frames with other ids or a wrong length (ignored)
    error_frames  bus error frames received; each also counts in every class it carries:
    bus_off, error_passive, error_warning, arbitration_lost, other_errors
                  controller bus-off, error-passive / error-warning states (error frames
                  or controller state changes), lost arbitration, any other error class
    """

    messages: int = 0
    samples: int = 0
    incomplete: int = 0
    dup_messages: int = 0
    conflicts: int = 0
    crc_errors: int = 0
    unknown: int = 0
    error_frames: int = 0
    bus_off: int = 0
    error_passive: int = 0
    error_warning: int = 0
    arbitration_lost: int = 0
    other_errors: int = 0

    def add_bus_errors(self, counts: dict[str, int]) -> None:
        for name, n in counts.items():
            setattr(self, name, getattr(self, name) + n)


class CanEncoder:
    """Samples -> the four messages each, with quantization residue carried across samples
    (exactly: the running sums are rounded, the messages carry their differences)."""

    def __init__(self, layout: FogqCanLayout | None = None) -> None:
        self.layout = layout or FogqCanLayout()
        self._sum_g = np.zeros(3)  # running sums in LSB of what was asked for
        self._sent_g = np.zeros(3, np.int64)  # running sums of what was sent
        self._sum_a = np.zeros(3)
        self._sent_a = np.zeros(3, np.int64)

    def _carry(self, x: np.ndarray, lsb: np.ndarray, which: str) -> np.ndarray:
        s0 = self._sum_g if which == "g" else self._sum_a
        q0 = self._sent_g if which == "g" else self._sent_a
        cum = s0 + np.cumsum(x / lsb, axis=0)
        q = np.rint(cum).astype(np.int64)
        raw = np.diff(np.vstack([q0, q]), axis=0)
        if which == "g":
            self._sum_g, self._sent_g = cum[-1], q[-1]
        else:
            self._sum_a, self._sent_a = cum[-1], q[-1]
        return raw

    def encode(
        self,
        seq: np.ndarray,
        dtheta: np.ndarray,
        dv: np.ndarray,
        temperature: float = 25.0,
        temperature_accel: float = 25.0,
        status: np.ndarray | int = STATUS_OK,
    ) -> list[list[tuple[int, bytes]]]:
        """For each sample the list [(arbitration id, 8 data bytes)] of its four messages."""
        L = self.layout
        n = len(seq)
        if n == 0:
            return []
        g = self._carry(np.asarray(dtheta, float).reshape(n, 3), L.gyro_lsb, "g")
        a = self._carry(np.asarray(dv, float).reshape(n, 3), L.accel_lsb, "a")
        lim = 1 << 27
        if np.any(np.abs(g) >= lim) or np.any(np.abs(a) >= lim):
            raise ValueError("increment exceeds the 28-bit range of the fogq CAN layout")
        st = np.broadcast_to(np.asarray(status, np.int64), (n,))
        tg = int(round(temperature / L.temp_lsb))
        ta = int(round(temperature_accel / L.temp_lsb))
        mA, mB, mC, mS = L.messages
        out = []
        for i in range(n):
            c = int(seq[i]) & 0xFF
            pa = mA.encode(
                {"counter": c, "dtheta_x": int(g[i, 0]), "dtheta_y": int(g[i, 1])}, scaling=False
            )
            pb = mB.encode(
                {"counter": c, "dtheta_z": int(g[i, 2]), "dv_x": int(a[i, 0])}, scaling=False
            )
            pc = mC.encode(
                {"counter": c, "dv_y": int(a[i, 1]), "dv_z": int(a[i, 2])}, scaling=False
            )
            s = {"counter": c, "status": int(st[i]), "temp_gyro": tg, "temp_accel": ta, "crc8": 0}
            ps = mS.encode(s, scaling=False)
            s["crc8"] = crc8_j1850(pa + pb + pc + ps[:7])
            ps = mS.encode(s, scaling=False)
            out.append(list(zip(L.ids, (pa, pb, pc, ps), strict=True)))
        return out


def rows_from_signals(raw: np.ndarray, t_host: np.ndarray, L: FogqCanLayout) -> np.ndarray:
    """Sample rows from raw signal integers, one row per sample, columns dtheta x/y/z,
    dv x/y/z, temp gyro, temp accel, status, counter (the per-message and batch decoders)."""
    out = np.zeros(raw.shape[0], SAMPLE_DTYPE)
    out["seq"] = raw[:, 9]
    out["t_host"] = t_host
    # gyro, accel, temperature, temperature_accel: eight adjacent float64s, one step
    out.view(_PHYSICAL)["v"] = raw[:, 0:8] * L.lsb8
    out["status"] = raw[:, 8]
    out["valid"] = status_valid(raw[:, 8])
    return out


# The eight float64 quantities of SAMPLE_DTYPE, gyro .. temperature_accel, as one field.
_PHYSICAL = np.dtype({"names": ["v"], "formats": [(np.float64, (8,))],
                      "offsets": [SAMPLE_DTYPE.fields["gyro"][1]],
                      "itemsize": SAMPLE_DTYPE.itemsize})
assert [n for n in SAMPLE_DTYPE.names if SAMPLE_DTYPE.fields[n][0].base == np.float64][2:] == [
    "gyro", "accel", "temperature", "temperature_accel"]
assert (SAMPLE_DTYPE.fields["temperature_accel"][1] - SAMPLE_DTYPE.fields["gyro"][1]) == 56


class CanAssembler:
    """CAN messages -> SAMPLE_DTYPE rows (raw 8-bit counter in ``seq``, t_host = time of the
    sample's last message).  See the module docstring for the rules."""

    counter_bits = COUNTER_BITS
    sample_kind = "increment"

    def __init__(self, layout: FogqCanLayout | None = None) -> None:
        self.layout = layout or FogqCanLayout()
        self.counters = CanCounters()
        self._cur: int | None = None
        self._parts: dict[int, tuple[bytes, dict]] = {}
        self._done: tuple[int, dict[int, tuple[bytes, dict]]] | None = None
        self._poisoned: int | None = None

    def codec_counters(self) -> CodecCounters:
        """The driver-level view: frames = samples, crc_errors, resyncs = incomplete samples."""
        c = self.counters
        return CodecCounters(frames=c.samples, crc_errors=c.crc_errors, resyncs=c.incomplete)

    def feed(self, messages: Iterable[tuple[int, bytes | bytearray, float]]) -> np.ndarray:
        """(arbitration id, data, host time) triples -> decoded rows."""
        L, c = self.layout, self.counters
        done: list[tuple[dict[int, tuple[bytes, dict]], float]] = []
        for aid, data, t in messages:
            idx = L.index.get(aid)
            data = bytes(data)
            if idx is None or len(data) != 8:
                c.unknown += 1
                continue
            c.messages += 1
            dec = L.messages[idx].decode(data, scaling=False)
            k = int(dec["counter"])
            if k == self._cur:
                if idx in self._parts:
                    if self._parts[idx][0] == data:
                        c.dup_messages += 1
                    else:
                        c.conflicts += 1
                        self._poisoned, self._cur, self._parts = k, None, {}
                    continue
                self._parts[idx] = (data, dec)
            elif self._done is not None and k == self._done[0] and idx in self._done[1]:
                if self._done[1][idx][0] == data:
                    c.dup_messages += 1
                    continue
                self._close_open()
                c.conflicts += 1
                self._poisoned, self._done = k, None
                continue
            elif k == self._poisoned:
                continue
            else:
                self._close_open()
                self._poisoned = None
                self._cur, self._parts = k, {idx: (data, dec)}
            if len(self._parts) == 4:
                parts = self._parts
                self._done = (k, parts)
                self._cur, self._parts = None, {}
                blob = b"".join(parts[i][0] for i in range(4))
                if crc8_j1850(blob[:31]) != parts[3][1]["crc8"]:
                    c.crc_errors += 1
                    continue
                c.samples += 1
                done.append((parts, float(t)))
        return self._rows(done)

    def _close_open(self) -> None:
        if self._cur is not None:
            self.counters.incomplete += 1
        self._cur, self._parts = None, {}

    def flush(self) -> np.ndarray:
        """End of stream: an open sample is incomplete."""
        self._close_open()
        return np.zeros(0, SAMPLE_DTYPE)

    def break_link(self) -> None:
        """The link broke: an open sample is incomplete, and no part received before the
        outage can be repeated after it (its counter may come round again)."""
        self._close_open()
        self._done = None
        self._poisoned = None

    def _rows(self, done: list[tuple[dict[int, tuple[bytes, dict]], float]]) -> np.ndarray:
        n = len(done)
        out = np.zeros(n, SAMPLE_DTYPE)
        if n == 0:
            return out
        L = self.layout
        raw = np.array(
            [
                [p[i][1][s] for i, s in ((0, "dtheta_x"), (0, "dtheta_y"), (1, "dtheta_z"),
                                          (1, "dv_x"), (2, "dv_y"), (2, "dv_z"),
                                          (3, "temp_gyro"), (3, "temp_accel"), (3, "status"),
                                          (3, "counter"))]
                for p, _ in done
            ],
            np.int64,
        )
        return rows_from_signals(raw, np.array([t for _, t in done], float), L)
