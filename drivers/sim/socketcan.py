"""python-can's ``SocketcanBus`` on one end of a socket pair (loopback UDP or Unix
``SOCK_SEQPACKET``): the socketcan receive path (a socket delivering one kernel
``struct can_frame`` per datagram, read by :class:`drivers.can_rx.SocketcanSource`)
without a vcan interface, which needs root and a kernel module this machine does not have.

The other end may live in another process (``bench/driver_bench.py`` runs the simulated
device there, so its CPU and its share of the GIL are not the reader's, as with a real
adapter).  Frames are written with python-can's own ``build_can_frame``; only the socket
family differs from a real ``can0``: filters and the CAN socket options do not apply.
"""

from __future__ import annotations

import socket
import threading

import can
from can.interfaces.socketcan import SocketcanBus, constants


class SocketPairCanBus(SocketcanBus):
    """A ``SocketcanBus`` on ``sock`` (one end of :func:`socket_pair`)."""

    def __init__(self, sock: socket.socket, channel: str = "pair") -> None:
        self.socket = sock
        self.channel = channel
        self.channel_info = f"socketcan on a socket pair '{channel}'"
        self._bcm_sockets: dict[str, socket.socket] = {}
        self._is_filtered = False
        self._task_id = 0
        self._task_id_guard = threading.Lock()
        self._can_protocol = can.CanProtocol.CAN_20
        # python-can's capture_message (the message path) expects SO_TIMESTAMPNS data.
        sock.setsockopt(socket.SOL_SOCKET, constants.SO_TIMESTAMPNS, 1)
        can.BusABC.__init__(self, channel=channel)

    def _apply_filters(self, filters: object) -> None:
        self._is_filtered = False  # no CAN filter option on this socket: python-can filters

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        # A unix pair has room for 10 frames; the simulated device sends without a timeout
        # (python-can then fails at once when the socket is full): wait for room instead,
        # long enough for a reader starved by a loaded host.
        super().send(msg, 60.0 if timeout is None else timeout)

    def _send_once(self, data: bytes, channel: str | None = None) -> int:
        return self.socket.send(data)


def socket_pair(family: str = "udp") -> tuple[socket.socket, socket.socket]:
    """(device end, reader end), connected to each other; datagrams keep frame boundaries.

    ``udp``: two loopback UDP sockets; frames queue up to the receive buffer's size and the
    rest are dropped, as on a CAN raw socket (the benchmark's choice).  ``unix``: a
    ``SOCK_SEQPACKET`` pair; the sender blocks when ``net.unix.max_dgram_qlen`` (10) frames
    wait, so nothing is ever lost (tests that account for every frame)."""
    if family == "unix":
        return socket.socketpair(socket.AF_UNIX, socket.SOCK_SEQPACKET)
    if family != "udp":
        raise ValueError(f"socket pair kind {family!r}; allowed: udp, unix")
    a = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    b = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    a.bind(("127.0.0.1", 0))
    b.bind(("127.0.0.1", 0))
    a.connect(b.getsockname())
    b.connect(a.getsockname())
    return a, b
