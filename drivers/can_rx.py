"""CAN frames received in blocks as raw arrays (:class:`RawFrames`), not one python-can
``recv`` per message.

Live CAN at 1 kHz is 4000 messages/s.  python-can's ``BusABC.recv`` costs a few
microseconds per message (the filter loop, logging, the interface's own receive and a
``can.Message`` built per frame); the receive thread pays it once per message, the decoder
once more to read each message's fields.  A :class:`FrameSource` waits for the first frame
of a block and then takes everything already queued at once:

- python-can's ``virtual`` interface (no filters): its receive queue is emptied under its
  lock in one step (:func:`drain_virtual`) instead of one ``recv`` per message;
- ``socketcan`` (classic CAN, no filters set in python-can, no message sink): the raw
  socket is read directly, all queued 16-byte ``struct can_frame`` datagrams in one
  ``recvmmsg(2)`` call (ctypes; one ``recv_into`` each where libc lacks it) into a
  preallocated buffer parsed by numpy (:class:`SocketcanSource`); no ``can.Message``
  exists.  With a message sink (``benchd capture``) it falls back to python-can's ``recv``,
  since the sink wants messages (a sink added while the driver runs sees the blocks
  received after it was added);
- any other bus: ``recv(timeout=0)`` until it returns None (python-can's own way).

Either way the block becomes arrays: arbitration ids, (n, 8) data bytes, lengths, flags
(error, remote frame); the decoder (:func:`drivers.can_batch.feed_frames`) then works on
the arrays with no per-message Python.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import errno
import os
import queue
import select
import socket
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, NamedTuple

import can
import numpy as np
from can.interfaces.virtual import VirtualBus

# linux/can.h: flags in can_id; error frames carry the error class in the id bits.
CAN_EFF_FLAG = 0x80000000
CAN_RTR_FLAG = 0x40000000
CAN_ERR_FLAG = 0x20000000
CAN_EFF_MASK = 0x1FFFFFFF
CAN_SFF_MASK = 0x000007FF
CAN_MTU = 16  # sizeof(struct can_frame)
ERROR, REMOTE = 1, 2  # RawFrames.flags bits
RCVBUF = 1 << 20  # receive buffer asked for a socketcan socket (bytes)
# struct can_frame in host byte order: can_id, len, __pad, __res0, len8_dlc, data[8].
FRAME_DTYPE = np.dtype([("can_id", "=u4"), ("len", "u1"), ("pad", "u1"), ("res0", "u1"),
                        ("len8_dlc", "u1"), ("data", "u1", (8,))])
assert FRAME_DTYPE.itemsize == CAN_MTU


class ErrorFrame(NamedTuple):
    """An error frame as :mod:`drivers.can_errors` reads it (class bits, data bytes)."""

    arbitration_id: int
    data: bytes
    is_error_frame: bool = True


@dataclass(slots=True)
class RawFrames:
    """One received block.  ``t``: host receive time (``time.monotonic``) of the block;
    ``ids``: arbitration ids (int64); ``data``: (n, 8) uint8, zero-padded; ``length``: data
    bytes per frame (None: all 8); ``flags``: :data:`ERROR`/:data:`REMOTE` bits (None: all
    data frames); ``messages``: the python-can messages if the source had them (sinks)."""

    t: float
    ids: np.ndarray
    data: np.ndarray
    length: np.ndarray | None = None
    flags: np.ndarray | None = None
    messages: list[can.Message] | None = None

    def __len__(self) -> int:
        return int(self.ids.size)

    @classmethod
    def from_messages(cls, ms: list[can.Message], t: float = 0.0) -> RawFrames:
        """python-can messages -> arrays: a few list comprehensions, no per-message loop."""
        n = len(ms)
        ids = np.array([m.arbitration_id for m in ms], np.int64)
        datas = [m.data for m in ms]
        lens = list(map(len, datas))
        odd = [m.is_error_frame or m.is_remote_frame for m in ms]
        flags = None
        if True in odd:
            flags = np.array([(ERROR if m.is_error_frame else 0)
                              | (REMOTE if m.is_remote_frame else 0) for m in ms], np.uint8)
        if n and min(lens) == 8 == max(lens):
            data = np.frombuffer(b"".join(datas), np.uint8).reshape(n, 8)
            length = None
        else:
            data = np.zeros((n, 8), np.uint8)
            for i, d in enumerate(datas):
                k = min(8, len(d))
                data[i, :k] = np.frombuffer(bytes(d[:k]), np.uint8)
            length = np.array(lens, np.int64)
        return cls(t, ids, data, length, flags, ms)

    @classmethod
    def from_can_frames(cls, frames: np.ndarray, t: float = 0.0) -> RawFrames:
        """A :data:`FRAME_DTYPE` array (kernel ``struct can_frame``) -> arrays, with the ids
        and flags python-can would have given (``capture_message``)."""
        cid = frames["can_id"].astype(np.int64)
        ids = cid & np.where(cid & CAN_EFF_FLAG, CAN_EFF_MASK, CAN_SFF_MASK)
        flags = None
        if (cid & (CAN_ERR_FLAG | CAN_RTR_FLAG)).any():  # rare: only then the flag array
            flags = (np.where(cid & CAN_ERR_FLAG, ERROR, 0)
                     | np.where(cid & CAN_RTR_FLAG, REMOTE, 0)).astype(np.uint8)
        length = frames["len"]
        return cls(t, ids, frames["data"].copy(),
                   None if (length == 8).all() else length.astype(np.int64), flags)

    def error_frames(self) -> list[ErrorFrame]:
        """The block's error frames, in order."""
        if self.flags is None:
            return []
        where = np.flatnonzero(self.flags & ERROR)
        return [ErrorFrame(int(self.ids[i]), self.data[i].tobytes()) for i in where]

    def bus_off_index(self) -> int | None:
        """Index of the first bus-off error frame (class bit 0x40), None without one."""
        if self.flags is None:
            return None
        off = np.flatnonzero((self.flags & ERROR).astype(bool) & ((self.ids & 0x40) != 0))
        return int(off[0]) if off.size else None

    def head(self, k: int) -> RawFrames:
        """The first ``k`` frames."""
        return RawFrames(self.t, self.ids[:k], self.data[:k],
                         None if self.length is None else self.length[:k],
                         None if self.flags is None else self.flags[:k],
                         None if self.messages is None else self.messages[:k])


def drain_virtual(bus: Any, limit: int) -> list[can.Message]:
    """Up to ``limit`` messages already queued on a python-can ``VirtualBus``, taken under
    the queue's lock in one step (what ``recv(timeout=0)`` per message would return, in
    the same order; it also raises when the bus is shut down)."""
    if not getattr(bus, "_open", True):
        raise can.CanOperationError("Cannot operate on a closed bus")
    q: queue.Queue = bus.queue
    with q.mutex:
        dq = q.queue
        if len(dq) <= limit:
            out = list(dq)
            dq.clear()
        else:
            out = [dq.popleft() for _ in range(limit)]
        if out:
            q.not_full.notify_all()  # a bounded queue's senders may wait for room
    return out


class FrameSource:
    """python-can's way: ``recv`` for the first message, then ``recv(timeout=0)`` (or the
    virtual bus's queue at once) for the rest."""

    def __init__(self, bus: can.BusABC) -> None:
        self.bus = bus
        self._first: can.Message | None = None
        self._virtual = (isinstance(bus, VirtualBus)
                         and bus.filters is None and isinstance(getattr(bus, "queue", None),
                                                               queue.Queue))

    def wait(self, timeout: float) -> bool:
        """Block up to ``timeout`` s for the first frame; True when one came."""
        if self._first is None:
            self._first = self.bus.recv(timeout=timeout)
        return self._first is not None

    def drain(self, limit: int) -> RawFrames:
        """Everything received so far (at most ``limit`` frames, at least the first)."""
        batch = [] if self._first is None else [self._first]
        self._first = None
        if self._virtual:
            batch += drain_virtual(self.bus, limit - len(batch))
        else:
            while len(batch) < limit:
                m = self.bus.recv(timeout=0.0)
                if m is None:
                    break
                batch.append(m)
        return RawFrames.from_messages(batch)


class SocketcanSource(FrameSource):
    """A python-can ``SocketcanBus`` read on its raw socket (module docstring).  ``messages``
    says whether python-can messages are wanted (a sink): then :class:`FrameSource`'s way."""

    def __init__(self, bus: can.BusABC, messages: Callable[[], bool],
                 capacity: int = 4096, rcvbuf: int = RCVBUF) -> None:
        super().__init__(bus)
        self.sock: socket.socket = bus.socket  # type: ignore[attr-defined]
        self._messages = messages
        # The kernel queues frames up to the socket's receive buffer and drops the rest
        # silently.  Each frame is charged its whole socket buffer (hundreds of bytes, not
        # 16), so the default (net.core.rmem_default, 208 KiB) holds a few hundred frames:
        # not much more than a 50 ms block at 4000 frames/s on a loaded host.  Ask for more;
        # Linux caps the request at net.core.rmem_max and doubles it (so at least twice the
        # default).
        try:
            if sock_rcvbuf(self.sock) < rcvbuf:
                self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, rcvbuf)
        except OSError:
            pass  # keep the default: python-can's path has the same limit
        self._buf = bytearray(CAN_MTU * capacity)
        self._view = memoryview(self._buf)
        self._raw_ready = False
        self._mmsg = RecvMmsg.create(self._buf, CAN_MTU)  # None: one recv_into a frame

    def wait(self, timeout: float) -> bool:
        if self._messages():
            return super().wait(timeout)
        if not self._raw_ready:
            try:
                ready, _, _ = select.select([self.sock], [], [], timeout)
            except OSError as err:  # the interface went down (python-can raises the same)
                raise can.CanOperationError(f"Failed to receive: {err.strerror}",
                                            err.errno) from err
            self._raw_ready = bool(ready)
        return self._raw_ready

    def drain(self, limit: int) -> RawFrames:
        if self._first is not None or self._messages():
            self._raw_ready = False
            return super().drain(limit)
        self._raw_ready = False
        return RawFrames.from_can_frames(self.read_frames(min(limit, len(self._buf) // CAN_MTU)))

    def read_frames(self, limit: int) -> np.ndarray:
        """The frames queued on the socket (at most ``limit``), without blocking, into the
        preallocated buffer: one ``recvmmsg(2)`` call for all of them (or, without it, one
        ``recv_into`` each); one numpy view of them all."""
        if self._mmsg is not None:
            k = self._mmsg.recv(self.sock.fileno(), limit)
            return np.frombuffer(self._buf, FRAME_DTYPE, count=k)
        sock, view, k = self.sock, self._view, 0
        recv_into, flags = sock.recv_into, socket.MSG_DONTWAIT
        while k < limit:
            try:
                got = recv_into(view[CAN_MTU * k:CAN_MTU * (k + 1)], CAN_MTU, flags)
            except (BlockingIOError, InterruptedError):
                break
            except OSError as err:
                raise can.CanOperationError(f"Error receiving: {err.strerror}",
                                            err.errno) from err
            if got == CAN_MTU:
                k += 1
            elif got == 0:  # the socket was shut down
                break
            # anything else is not a classic frame (CAN FD is not enabled): skipped
        return np.frombuffer(self._buf, FRAME_DTYPE, count=k)


class RecvMmsg:
    """``recvmmsg(2)`` through ctypes: up to ``capacity`` datagrams of ``size`` bytes into
    consecutive slots of one buffer in one system call (Python's socket module reads one
    datagram a call).  Frames of another length (truncated or short) are left out."""

    def __init__(self, libc: ctypes.CDLL, buf: bytearray, size: int) -> None:
        class Iovec(ctypes.Structure):
            _fields_ = [("base", ctypes.c_void_p), ("len", ctypes.c_size_t)]

        class Msghdr(ctypes.Structure):
            _fields_ = [("name", ctypes.c_void_p), ("namelen", ctypes.c_uint32),
                        ("iov", ctypes.POINTER(Iovec)), ("iovlen", ctypes.c_size_t),
                        ("control", ctypes.c_void_p), ("controllen", ctypes.c_size_t),
                        ("flags", ctypes.c_int)]

        class Mmsghdr(ctypes.Structure):
            _fields_ = [("hdr", Msghdr), ("len", ctypes.c_uint)]

        n = len(buf) // size
        self.size, self.capacity = size, n
        self._c = (ctypes.c_char * len(buf)).from_buffer(buf)  # keeps buf's memory pinned
        base = ctypes.addressof(self._c)
        self._iov = (Iovec * n)(*[Iovec(base + size * i, size) for i in range(n)])
        self._msgs = (Mmsghdr * n)()
        for i in range(n):
            self._msgs[i].hdr.iov = ctypes.pointer(self._iov[i])
            self._msgs[i].hdr.iovlen = 1
        self._buf = buf
        # the received lengths (mmsghdr.msg_len) of all slots as one numpy view
        self._lens = np.frombuffer(memoryview(self._msgs).cast("B"), np.dtype({
            "names": ["len"], "formats": ["u4"], "offsets": [Mmsghdr.len.offset],
            "itemsize": ctypes.sizeof(Mmsghdr)}))["len"]
        self._call = libc.recvmmsg
        self._call.argtypes = [ctypes.c_int, ctypes.POINTER(Mmsghdr), ctypes.c_uint,
                               ctypes.c_int, ctypes.c_void_p]
        self._call.restype = ctypes.c_int

    @classmethod
    def create(cls, buf: bytearray, size: int) -> RecvMmsg | None:
        """None where libc has no recvmmsg (not Linux)."""
        try:
            libc = ctypes.CDLL(ctypes.util.find_library("c") or None, use_errno=True)
            libc.recvmmsg  # noqa: B018 - AttributeError when absent
        except (OSError, AttributeError):
            return None
        return cls(libc, buf, size)

    def recv(self, fd: int, limit: int) -> int:
        """Datagrams now queued on ``fd`` (at most ``limit``) into the first slots; returns
        how many slots hold a whole ``size``-byte datagram."""
        n = self._call(fd, self._msgs, min(limit, self.capacity), socket.MSG_DONTWAIT, None)
        if n < 0:
            err = ctypes.get_errno()
            if err in (errno.EAGAIN, errno.EWOULDBLOCK, errno.EINTR):
                return 0
            raise can.CanOperationError(f"Error receiving: {os.strerror(err)}", err)
        whole = self._lens[:n] == self.size
        if whole.all():
            return n
        keep = np.flatnonzero(whole)  # compact the slots
        a = np.frombuffer(self._buf, np.uint8).reshape(-1, self.size)
        a[:keep.size] = a[keep]
        return int(keep.size)


def sock_rcvbuf(sock: socket.socket) -> int:
    """The socket's receive buffer in bytes (Linux reports twice the value set)."""
    return sock.getsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF)


def _socketcan_class() -> type | None:
    try:
        from can.interfaces.socketcan import SocketcanBus
    except ImportError:  # pragma: no cover - not on Linux
        return None
    return SocketcanBus


def frame_source(bus: can.BusABC, messages: Callable[[], bool]) -> FrameSource:
    """The fastest source python-can's bus allows (module docstring)."""
    socketcan = _socketcan_class()
    if (socketcan is not None and isinstance(bus, socketcan)
            and bus.protocol != can.CanProtocol.CAN_FD and bus.filters is None
            and isinstance(getattr(bus, "socket", None), socket.socket)):
        return SocketcanSource(bus, messages)
    return FrameSource(bus)
