"""Zenoh session configuration shared by every process.

Sessions are peers with explicit endpoints: the SITL (or, on a real flight, the ground
station) listens, the other processes connect. Multicast scouting is off (it does not
work on loopback in many sandboxes and would make peers find strangers on a lab LAN);
a short connect retry lets a process started before its peer find it in well under a
second. Shared memory stays enabled as zenoh has it by default, which carries camera
frames between processes on one machine without copies over TCP.

Open the session once in ``main()`` with :func:`open_session` and pass it down.
"""

from __future__ import annotations

import json
import re
from collections.abc import Sequence

import zenoh

_LOCATOR_RE = re.compile(r"^(tcp|udp|tls|quic|ws|unixsock-stream|unixpipe|serial|vsock)/\S+$")


class ZenohEndpointError(ValueError):
    """A zenoh locator given on the command line is malformed (bad input, exit status 2)."""


class ZenohOpenError(RuntimeError):
    """A zenoh session could not be opened (e.g. an address this machine cannot bind)."""


def make_config(listen: Sequence[str] = (), connect: Sequence[str] = ()) -> zenoh.Config:
    """A peer configuration listening on ``listen`` and connecting to ``connect``
    (zenoh locators such as ``tcp/127.0.0.1:7447``)."""
    for ep in (*listen, *connect):
        if not isinstance(ep, str) or not _LOCATOR_RE.match(ep):
            raise ZenohEndpointError(
                f"zenoh endpoint {ep!r}: expected a locator like tcp/127.0.0.1:7447"
            )
    conf = zenoh.Config()
    conf.insert_json5("mode", '"peer"')
    conf.insert_json5("scouting/multicast/enabled", "false")
    conf.insert_json5("scouting/gossip/enabled", "true")
    conf.insert_json5("listen/endpoints", json.dumps(list(listen)))
    conf.insert_json5("connect/endpoints", json.dumps(list(connect)))
    retry = {"period_init_ms": 100, "period_max_ms": 1000, "period_increase_factor": 2}
    conf.insert_json5("connect/retry", json.dumps(retry))
    conf.insert_json5("listen/retry", json.dumps(retry))
    return conf


def open_session(listen: Sequence[str] = (), connect: Sequence[str] = ()) -> zenoh.Session:
    """Open a peer session (see :func:`make_config`). Raises :class:`ZenohEndpointError` for a malformed
    locator and :class:`ZenohOpenError` when zenoh refuses (say, a listen address that is
    not this machine's)."""
    conf = make_config(listen=listen, connect=connect)
    try:
        return zenoh.open(conf)
    except zenoh.ZError as exc:
        where = ", ".join(
            [*(f"listen {ep}" for ep in listen), *(f"connect {ep}" for ep in connect)]
        )
        reason = str(exc).split(" at /")[0]  # drop zenoh's source locations
        raise ZenohOpenError(
            f"cannot open a zenoh session ({where or 'no endpoints'}): {reason}"
        ) from None
