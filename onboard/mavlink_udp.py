"""A UDP MAVLink socket that talks to one peer only: the autopilot it locked on to.

pymavlink's ``mavudp`` in ``udpin`` mode adds every sender to a ``clients`` set in its
receive path and iterates that set in its send path, from whichever thread sends. With a
reader thread and a setpoint thread that is ``RuntimeError: Set changed size during
iteration`` whenever a new sender appears (issue 13: 10-13 times in 300 senders), and every
sender is kept for ever and receives all our traffic, setpoints included.

:class:`PeerLockedUdp` replaces the receive and send methods of one ``mavudp`` object:

* ``udpout``: the peer is the destination from the start.
* ``udpin``: no peer until :meth:`lock` (called by :class:`onboard.mavlink_port.MavlinkPort`
  with the address of the datagram that carried the first trusted autopilot heartbeat);
  until then nothing is sent. The firmware does the same from its side: PX4's
  ``MavlinkReceiver::run()`` (src/modules/mavlink/mavlink_receiver.cpp) remembers the first
  UDP sender as its partner (``set_client_source_initialized``, "partner IP") and "only
  start[s] accepting messages on UDP once we're sure who we talk to". Here the partner is
  chosen by content (a trusted autopilot heartbeat), not by arrival order.
* Datagrams from any other address are dropped before the parser sees a byte, counted per
  sender in a bounded table (the 64 most recent senders), never stored for ever and never
  sent to. One receive call drains up to :data:`MAX_FOREIGN_PER_RECV` foreign datagrams so a
  flood from strangers costs a ``recvfrom`` each, not a parse; the socket's receive buffer
  is enlarged so the autopilot's datagrams survive a burst.
* There is no shared mutable collection between the two paths: the peer is one tuple
  replaced atomically, so the send path cannot race the receive path.
"""

from __future__ import annotations

import collections
import errno
import logging
import socket
import threading
from typing import Any

log = logging.getLogger(__name__)

UDP_MAX_PACKET_LEN = 65535
MAX_FOREIGN_PER_RECV = 256
MAX_SENDERS_REMEMBERED = 64
RCVBUF_BYTES = 4 << 20

Address = tuple[str, int]


class PeerLockedUdp:
    """Installs itself on a pymavlink ``mavudp`` (``conn.recv``/``conn.write``)."""

    def __init__(self, conn: Any, peer: Address | None = None) -> None:
        self.sock: socket.socket = conn.port
        self.peer: Address | None = peer
        self.last_rx_addr: Address | None = None  # the address of the last datagram parsed
        self.foreign_datagrams = 0
        self.unsent_before_lock = 0
        self.foreign_senders: collections.OrderedDict[Address, int] = collections.OrderedDict()
        self._count_lock = threading.Lock()
        try:
            self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, RCVBUF_BYTES)
        except OSError as exc:  # a smaller buffer still works
            log.debug("SO_RCVBUF: %s", exc)
        conn.recv = self.recv
        conn.write = self.write

    def lock(self, addr: Address | None) -> None:
        """Talk to ``addr`` only from now on (no-op once a peer is set)."""
        if self.peer is None and addr is not None:
            self.peer = addr
            log.info("MAVLink UDP locked on to %s:%d", *addr)

    def _foreign(self, addr: Address) -> None:
        with self._count_lock:
            self.foreign_datagrams += 1
            n = self.foreign_senders.pop(addr, 0) + 1
            self.foreign_senders[addr] = n
            while len(self.foreign_senders) > MAX_SENDERS_REMEMBERED:
                self.foreign_senders.popitem(last=False)
            if n == 1:
                log.warning("MAVLink datagram from %s:%d ignored (not the autopilot)", *addr)

    def recv(self, n: int | None = None) -> bytes:
        for _ in range(MAX_FOREIGN_PER_RECV):
            try:
                data, addr = self.sock.recvfrom(UDP_MAX_PACKET_LEN)
            except OSError as exc:
                if exc.errno in (errno.EAGAIN, errno.EWOULDBLOCK, errno.ECONNREFUSED, None):
                    return b""
                raise
            addr = (addr[0], addr[1])
            peer = self.peer
            if peer is None or addr == peer:
                self.last_rx_addr = addr
                return data
            self._foreign(addr)
        return b""

    def write(self, buf: bytes) -> None:
        peer = self.peer
        if peer is None:
            self.unsent_before_lock += 1
            return
        try:
            self.sock.sendto(buf, peer)
        except OSError as exc:  # a full buffer or an unreachable peer: the link's health says
            log.debug("MAVLink send to %s:%d: %s", *peer, exc)

    def stats(self) -> dict[str, Any]:
        with self._count_lock:
            return {
                "peer": None if self.peer is None else f"{self.peer[0]}:{self.peer[1]}",
                "foreign_datagrams": self.foreign_datagrams,
                "foreign_senders": len(self.foreign_senders),
            }
