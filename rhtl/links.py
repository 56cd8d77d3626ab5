"""Autopilot link URLs, parsed once into a :class:`LinkSpec` both backends understand.

Accepted forms (the MAVSDK spelling, which users already know):

* ``udpin://0.0.0.0:14540``  listen for the autopilot's UDP packets (PX4 SITL default)
* ``udpout://host:port``      send to an autopilot that listens
* ``tcp://host:port``         connect to a TCP server (ArduPilot SITL's 5760)
* ``serial:///dev/ttyACM0:921600``  a serial device and baud rate (baud defaults to 57600)

pymavlink takes ``udpin:host:port`` / ``udpout:host:port`` / ``tcp:host:port`` or a device
path with a separate baud; MAVSDK 4 takes ``udpin://``, ``udpout://``, ``tcpout://`` and
``serial://``. A bad URL raises :class:`LinkUrlError` with a one-line message naming the
URL and the expected forms.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

from rhtl.errors import RhtlError

EXPECTED = (
    "expected udpin://HOST:PORT, udpout://HOST:PORT, tcp://HOST:PORT or serial:///dev/DEVICE[:BAUD]"
)
DEFAULT_BAUD = 57600


class LinkUrlError(RhtlError, ValueError):
    """An autopilot URL that is not one of the accepted forms."""


@dataclass(frozen=True)
class LinkSpec:
    scheme: str  # "udpin" | "udpout" | "tcp" | "serial"
    host: str = ""
    port: int = 0
    device: str = ""
    baud: int = DEFAULT_BAUD

    def pymavlink_device(self) -> str:
        """The ``device`` argument of ``pymavlink.mavutil.mavlink_connection``."""
        if self.scheme == "serial":
            return self.device
        return f"{self.scheme}:{self.host}:{self.port}"

    def mavsdk_url(self) -> str:
        """The address MAVSDK 4's ``Mavsdk.add_any_connection`` / ``connect`` takes."""
        if self.scheme == "serial":
            return f"serial://{self.device}:{self.baud}"
        scheme = "tcpout" if self.scheme == "tcp" else self.scheme
        return f"{scheme}://{self.host}:{self.port}"

    def __str__(self) -> str:
        if self.scheme == "serial":
            return f"serial://{self.device}:{self.baud}"
        return f"{self.scheme}://{self.host}:{self.port}"


_NET_RE = re.compile(
    r"^(udpin|udpout|tcp)://(?P<host>\[[0-9a-fA-F:]+\]|[A-Za-z0-9_.\-]+):(?P<port>\d+)$"
)
_SERIAL_RE = re.compile(r"^serial://(?P<dev>/[^:]+)(?::(?P<baud>\d+))?$")


def parse_link_url(url: str) -> LinkSpec:
    """Parse an autopilot URL; raises :class:`LinkUrlError`."""
    text = url.strip()
    m = _NET_RE.match(text)
    if m:
        port = int(m.group("port"))
        if not 0 < port < 65536:
            raise LinkUrlError(f"autopilot URL {url!r}: port {port} out of range 1..65535")
        return LinkSpec(scheme=m.group(1), host=m.group("host").strip("[]"), port=port)
    m = _SERIAL_RE.match(text)
    if m:
        baud = int(m.group("baud")) if m.group("baud") else DEFAULT_BAUD
        if baud <= 0:
            raise LinkUrlError(f"autopilot URL {url!r}: baud rate must be positive")
        return LinkSpec(scheme="serial", device=m.group("dev"), baud=baud)
    if re.match(r"^(udpin|udpout|udp|tcp|serial):[^/]", text):
        raise LinkUrlError(f"autopilot URL {url!r}: write the scheme with '://'; {EXPECTED}")
    raise LinkUrlError(f"autopilot URL {url!r}: {EXPECTED}")
