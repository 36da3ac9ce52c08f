"""A simulated serial IMU behind a pty pair, read by the real serial driver.

The device keeps a stable path (a symlink to the current pty slave) so a driver can reopen
it after a simulated disconnect, which closes the pty and removes the link.  It writes
whole frames only and blocks (flow control) when nobody reads, so no byte is silently lost;
before a disconnect it waits until the reader has drained what was written.
"""

from __future__ import annotations

import fcntl
import os
import select
import sys
import tempfile
import termios
import time
import tty
from typing import Any

import numpy as np

from drivers.codecs import make_codec
from drivers.sim.device import _PacedDevice
from drivers.sim.faults import CORRUPT, LOST, SENT


class SimSerialDevice(_PacedDevice):
    """A serial IMU behind a pty; open :attr:`path` with the serial driver.

    ``format`` is a codec name (``kvh1750``, ``fogq``); ``gyro`` the KVH output setting.
    The configured ``baud`` must carry the frames: rate * frame bits <= baud (8N1: 10 bits a
    byte), as on the real wire.  Frames are sent only while a reader has the port open, from
    ``settle_s`` after it opened it (pyserial's open ends by flushing the input, which would
    discard frames written earlier); before that they are recorded DOWN.
    """

    def __init__(
        self,
        format: str = "kvh1750",
        *,
        baud: int = 921600,
        gyro: str = "rate",
        path: str | None = None,
        settle_s: float = 0.2,
        **kw: Any,
    ) -> None:
        opts = {"gyro": gyro} if format == "kvh1750" else {}
        self.codec = make_codec(format, **opts)
        super().__init__(sample_kind=kw.pop("sample_kind", self.codec.sample_kind), **kw)
        self.format = format
        self.baud = int(baud)
        bits = self.true_rate_hz * self.codec.frame_size * 10
        if bits > self.baud:
            raise ValueError(
                f"{format} at {self.true_rate_hz:g} Hz needs {bits:.0f} baud; "
                f"baud={self.baud} cannot carry it"
            )
        self.status_ok = 0x77
        self._sync0 = self.codec.sync[0]
        self._dir = None
        if path is None:
            self._dir = tempfile.mkdtemp(prefix="benchd-sim-")
            path = os.path.join(self._dir, "ttySIM0")
        self.path = path
        self.settle_s = settle_s
        self._master = -1
        self._slave = -1
        self._open_pty()

    # ---- pty -----------------------------------------------------------------------------
    def _open_pty(self) -> None:
        m, s = os.openpty()
        tty.setraw(s)  # no echo, no CR/LF mapping before the driver sets its own mode
        # Mark the line B50: a reader's open sets its own speed, which tells us it is there.
        attrs = termios.tcgetattr(s)
        attrs[4] = attrs[5] = termios.B50
        termios.tcsetattr(s, termios.TCSANOW, attrs)
        self._attached_at: float | None = None
        os.set_blocking(m, False)
        tmp = f"{self.path}.{os.getpid()}.tmp"
        if os.path.lexists(tmp):
            os.unlink(tmp)
        os.symlink(os.ttyname(s), tmp)
        os.replace(tmp, self.path)  # atomic: the path always names a live pty or nothing
        self._master, self._slave = m, s

    def _link_ready(self) -> bool:
        """A reader has opened the slave, and long enough ago that pyserial's
        reset_input_buffer() at the end of its open() can no longer discard our frames."""
        if self._slave < 0:
            return False
        if self._attached_at is None:
            if termios.tcgetattr(self._slave)[5] == termios.B50:
                return False
            self._attached_at = time.monotonic()
        return time.monotonic() - self._attached_at >= self.settle_s

    def _queued(self) -> int:
        """Bytes written and not yet read.  A poll of the slave first: when the line
        discipline holds nothing, n_tty_poll waits for the pty's flip buffer to be pushed to
        it (tty_buffer_flush_work), so FIONREAD also counts bytes a kernel worker had not
        delivered yet (on a loaded host they waited there past any fixed settle time)."""
        select.select([self._slave], [], [], 0)
        buf = fcntl.ioctl(self._slave, termios.FIONREAD, b"\0\0\0\0")
        return int.from_bytes(buf, sys.byteorder)

    def _disconnect(self) -> None:
        # Wait until the reader took everything (_queued counts the flip buffer too; the
        # queue must still stay empty for a moment, for a reader between two reads).  A
        # starved reader may need seconds on a loaded host: bytes left unread are counted.
        deadline = time.monotonic() + 10.0
        empty_since: float | None = None
        while time.monotonic() < deadline and not self._stop.is_set():
            now = time.monotonic()
            if self._queued():
                empty_since = None
            elif empty_since is None:
                empty_since = now
            elif now - empty_since >= self.settle_s / 2:
                break
            time.sleep(0.001)
        self.record.undrained_bytes += self._queued()
        self._close_link()

    def _reconnect(self) -> None:
        if not self._stop.is_set():
            self._open_pty()

    def _close_link(self) -> None:
        if os.path.lexists(self.path) and self._master >= 0:
            os.unlink(self.path)
        for fd in (self._master, self._slave):
            if fd >= 0:
                os.close(fd)
        self._master = self._slave = -1

    def close(self) -> None:
        super().close()
        if self._dir is not None and os.path.isdir(self._dir):
            os.rmdir(self._dir)
            self._dir = None

    def _write(self, data: bytes) -> None:
        view = memoryview(data)
        while view and not self._stop.is_set():
            _, w, _ = select.select([], [self._master], [], 0.05)
            if not w:
                continue
            try:
                k = os.write(self._master, view)
            except BlockingIOError:
                continue
            view = view[k:]

    # ---- frames --------------------------------------------------------------------------
    def _emit_samples(self, k0: int, gyro: np.ndarray, accel: np.ndarray) -> None:
        n = gyro.shape[0]
        F = self.codec.frame_size
        fate, dup, invalid = self._fates(k0, n)
        status = np.where(invalid, self.status_ok & ~1, self.status_ok)
        seq = np.arange(k0, k0 + n, dtype=np.int64)
        raw = self.codec.encode(seq, gyro, accel, self._temperatures(k0, n), status)
        frames = np.frombuffer(raw, np.uint8).reshape(n, F)
        f = self._f
        rng = self._rng
        garbage = np.where(rng.random(n) < f.garbage, rng.integers(1, f.garbage_max + 1, n), 0)
        flip = rng.random((n,)) * (f.flip + f.drop_byte) < f.flip  # flip vs drop among corrupt
        pos = rng.integers(4, F, (n,))
        # A byte dropped from the CRC itself can leave the payload intact and, 1 time in
        # 256, the next frame's sync byte completes a valid CRC: the codec then rightly
        # takes the frame.  Drop only payload bytes so the injected fault is always one.
        pos = np.where(flip, pos, rng.integers(4, F - 4, n))
        pieces: list[bytes] = []
        if not (np.any(fate != SENT) or np.any(dup) or np.any(garbage)):
            pieces.append(raw)
        else:
            for i in range(n):
                if garbage[i]:
                    g = rng.integers(0, 255, int(garbage[i]), dtype=np.uint8)
                    g[g >= self._sync0] += 1  # never the sync's first byte
                    pieces.append(g.tobytes())
                    self.record.junk_bytes += g.size
                fr = frames[i]
                if fate[i] == LOST:
                    continue
                if fate[i] == CORRUPT:
                    b = bytearray(fr.tobytes())
                    if flip[i]:
                        b[pos[i]] ^= int(rng.integers(1, 256))
                    else:
                        # Dropping byte q leaves b[q+1:] + the next frame's first byte (the
                        # sync's): if every byte from q on equals it, that is the original
                        # frame again, which decodes fine.  Drop a byte that differs.
                        q = int(pos[i])
                        tail = fr[q:] == self._sync0
                        if tail.all():
                            diff = np.flatnonzero(fr[4:q] != self._sync0)
                            q = 4 + int(diff[-1]) if diff.size else 4
                        del b[q]
                    pieces.append(bytes(b))
                    self.record.junk_bytes += len(b)
                    continue
                pieces.append(fr.tobytes())
                if dup[i]:
                    pieces.append(fr.tobytes())
        self.record.add(fate, dup, invalid, garbage)
        self._wait_until(float(self._emit_time(np.array([k0 + n - 1]))[0]))
        self._write(b"".join(pieces))
        self.record.written.append((time.monotonic(), k0 + n))
