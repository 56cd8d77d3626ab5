"""One MAVLink 2 endpoint on UDP, with pymavlink's codec, signing and fault injection.

URL forms (as pymavlink/PX4 write them): ``udpout:HOST:PORT`` sends to HOST:PORT from an
ephemeral port and answers whoever replies (PX4 SITL's default towards MAVSDK on 14540);
``udpin:HOST:PORT`` binds HOST:PORT and answers the last peer that sent to it. A ``//``
after the colon is accepted too (``udpin://0.0.0.0:14540``).

The socket is non-blocking and polled by the simulation loop; packets are delayed/dropped
per direction by the :class:`sitl.faults.FaultInjector` on the simulated clock.

Signing (MAVLink 2): :meth:`MavlinkLink.configure_signing` installs (or clears) the
vehicle's key; with a key every outgoing packet is signed and an incoming packet without a
valid signature is rejected unless the flavour's policy accepts it unsigned (which differs:
PX4 takes unsigned HEARTBEAT and RADIO_STATUS, ArduPilot everything on its first channel).
Signatures are checked hash first, as the firmware's C library does
(:mod:`rhtl.mavlink_signing`).
"""

from __future__ import annotations

import hashlib
import heapq
import itertools
import logging
import re
import select
import socket
import time
from collections.abc import Callable
from dataclasses import dataclass
from types import ModuleType
from typing import Any

from rhtl.mavlink_signing import use_reference_signature_check
from sitl.errors import SitlError
from sitl.faults import FaultInjector

log = logging.getLogger(__name__)

_URL_RE = re.compile(r"^(udpin|udpout):(?://)?([^:]+):(\d+)$")
_SIGNING_EPOCH_S = 1420070400  # 2015-01-01 UTC


class LinkUrlError(SitlError, ValueError):
    pass


@dataclass(frozen=True)
class UdpUrl:
    mode: str  # "udpin" | "udpout"
    host: str
    port: int

    @classmethod
    def parse(cls, url: str, what: str = "--mavlink") -> UdpUrl:
        m = _URL_RE.match(url.strip())
        if not m or not 0 < int(m.group(3)) < 65536:
            raise LinkUrlError(f"{what} {url!r}: expected udpout:HOST:PORT or udpin:HOST:PORT")
        return cls(m.group(1), m.group(2), int(m.group(3)))

    def __str__(self) -> str:
        return f"{self.mode}:{self.host}:{self.port}"


def signing_key_bytes(key: str) -> bytes:
    """A 32-byte key: 64 hex digits as given, anything else hashed with SHA-256 (as
    MAVProxy's ``signing setup PASSPHRASE`` does)."""
    k = key.strip()
    if re.fullmatch(r"[0-9a-fA-F]{64}", k):
        return bytes.fromhex(k)
    return hashlib.sha256(k.encode("utf-8")).digest()


class MavlinkLink:
    def __init__(
        self,
        url: UdpUrl,
        name: str,
        mavlink_module: ModuleType,
        faults: FaultInjector,
        link_id: int = 0,
    ) -> None:
        self.url = url
        self.name = name
        self.faults = faults
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
        if url.mode == "udpin":
            self._sock.bind((url.host, url.port))
            self._peer: tuple[str, int] | None = None
        else:
            self._sock.bind(
                ("0.0.0.0" if url.host not in ("127.0.0.1", "localhost") else "127.0.0.1", 0)
            )
            self._peer = (socket.gethostbyname(url.host), url.port)
        self._sock.setblocking(False)
        self._poller = select.poll()  # poll(0) is much cheaper than select() or a failing recv
        self._poller.register(self._sock, select.POLLIN)
        self.mav = mavlink_module.MAVLink(self, srcSystem=1, srcComponent=1)
        self.mav.robust_parsing = True
        use_reference_signature_check(self.mav)
        self.link_id = link_id
        self.signing = False
        self._now_s = 0.0
        self._seq = itertools.count()
        self._out: list[tuple[float, int, bytes]] = []
        self._in: list[tuple[float, int, bytes]] = []
        self.rejected_unsigned = 0
        self.packets_in = 0
        self.packets_out = 0

    def configure_signing(
        self, key: bytes | None, accept_unsigned: Callable[[int], bool] | None = None
    ) -> None:
        """Install ``key`` (None: signing off). ``accept_unsigned(msg_id)`` says which
        unsigned messages are still accepted."""
        sig = self.mav.signing
        self.signing = key is not None
        sig.secret_key = key
        sig.sign_outgoing = key is not None
        sig.link_id = self.link_id
        now = int((time.time() - _SIGNING_EPOCH_S) * 1e5)
        sig.timestamp = max(int(sig.timestamp or 0), now)
        sig.allow_unsigned_callback = (
            None if accept_unsigned is None else (lambda _mav, msg_id: accept_unsigned(msg_id))
        )

    def fileno(self) -> int:
        return self._sock.fileno()

    @property
    def local_port(self) -> int:
        return int(self._sock.getsockname()[1])

    @property
    def peer(self) -> tuple[str, int] | None:
        return self._peer

    # pymavlink calls write() for every packed message
    def write(self, buf: bytes) -> None:
        if self.faults.drop_mavlink("out"):
            return
        delay = self.faults.mavlink_latency_s("out")
        if delay > 0.0:
            heapq.heappush(self._out, (self._now_s + delay, next(self._seq), bytes(buf)))
        else:
            self._sendto(bytes(buf))

    def _sendto(self, data: bytes) -> None:
        if self._peer is None:
            return
        try:
            self._sock.sendto(data, self._peer)
            self.packets_out += 1
        except OSError as exc:  # e.g. no route, buffer full: UDP may lose packets
            log.debug("%s: send failed: %s", self.name, exc)

    def send(self, msg: Any) -> None:
        self.mav.send(msg)

    def poll(self, now_s: float) -> list[Any]:
        """Flush due outgoing packets, read everything pending, return the decoded messages
        that are due (after the injected latency)."""
        self._now_s = now_s
        while self._out and self._out[0][0] <= now_s:
            self._sendto(heapq.heappop(self._out)[2])
        delay = self.faults.mavlink_latency_s("in")
        ready: list[bytes] = []
        while self._poller.poll(0):
            try:
                data, addr = self._sock.recvfrom(65536)
            except (BlockingIOError, InterruptedError):
                break
            except OSError as exc:
                log.debug("%s: receive failed: %s", self.name, exc)
                break
            if self.url.mode == "udpin":
                self._peer = addr
            if self.faults.drop_mavlink("in"):
                continue
            if delay > 0.0:
                heapq.heappush(self._in, (now_s + delay, next(self._seq), data))
            else:
                ready.append(data)
        while self._in and self._in[0][0] <= now_s:
            ready.append(heapq.heappop(self._in)[2])
        msgs: list[Any] = []
        for data in ready:
            self.packets_in += 1
            for m in self.mav.parse_buffer(data) or ():
                if m.get_type() == "BAD_DATA":
                    if "signature" in str(getattr(m, "reason", "")):
                        self.rejected_unsigned += 1
                        log.info("%s: rejected a packet without a valid signature", self.name)
                    continue
                msgs.append(m)
        return msgs

    def close(self) -> None:
        self._sock.close()
