"""Zenoh session configuration shared by every process.

Sessions are peers with explicit endpoints: the SITL (or, on a real flight, the ground
station) listens, the other processes connect. Multicast scouting is off (it does not
work on loopback in many sandboxes and would make peers find strangers on a lab LAN);
a short connect retry lets a process started before its peer find it in well under a
second. Shared memory stays enabled as zenoh has it by default, which carries camera
frames between processes on one machine without copies over TCP.

Security: given a role's material (:class:`rhtl.security.role_material.RoleSecurity`,
by default found through ``RHTL_SECURITY``, see :mod:`rhtl.security.environment`), every
link is mutual TLS with the role's access rules, and a locator that is not ``tls/`` is
refused (never silently downgraded). Without it, zenoh is open to anyone who reaches an
endpoint, and :func:`open_session` says so in the log when an endpoint is not loopback.

Open the session once in ``main()`` with :func:`open_session` and pass it down.
"""

from __future__ import annotations

import enum
import ipaddress
import json
import logging
import os
import re
from collections.abc import Mapping, Sequence
from typing import TYPE_CHECKING, Any, Literal

import zenoh

from rhtl.errors import RhtlError

if TYPE_CHECKING:
    from rhtl.security.role_material import RoleSecurity

log = logging.getLogger(__name__)

_LOCATOR_RE = re.compile(r"^(tcp|udp|tls|quic|ws|unixsock-stream|unixpipe|serial|vsock)/\S+$")
_HOST_RE = re.compile(r"^[a-z0-9\-]+/(\[(?P<ip6>[^\]]+)\]|(?P<host>[^:/#]+))")


class ZenohEndpointError(RhtlError, ValueError):
    """A zenoh locator given on the command line is malformed (bad input, exit status 2)."""


class ZenohOpenError(RhtlError, RuntimeError):
    """A zenoh session could not be opened (e.g. an address this machine cannot bind)."""


class _Default(enum.Enum):
    FROM_ENVIRONMENT = "from the environment"


FROM_ENVIRONMENT = _Default.FROM_ENVIRONMENT


def _resolve(
    security: RoleSecurity | Literal[_Default.FROM_ENVIRONMENT] | None,
) -> RoleSecurity | None:
    if security is FROM_ENVIRONMENT:
        from rhtl.security.environment import security_from_environment

        return security_from_environment()
    return security


def loopback_locator(
    port: int,
    security: RoleSecurity | Literal[_Default.FROM_ENVIRONMENT] | None = FROM_ENVIRONMENT,
) -> str:
    """The locator of ``port`` on this machine's loopback: ``tls/127.0.0.1:PORT`` when
    security is on (``RHTL_SECURITY`` set, by default), else ``tcp/127.0.0.1:PORT``. For the
    locators a process makes up for its children, so that they follow the security setting;
    a locator a user wrote is never rewritten (see :func:`make_config`)."""
    if security is FROM_ENVIRONMENT:
        from rhtl.security.environment import SECURITY_ENV

        on = bool(os.environ.get(SECURITY_ENV, ""))
    else:
        on = security is not None
    return f"{'tls' if on else 'tcp'}/127.0.0.1:{port}"


def _check_locators(
    listen: Sequence[str], connect: Sequence[str], security: RoleSecurity | None
) -> None:
    for ep in (*listen, *connect):
        if not isinstance(ep, str) or not _LOCATOR_RE.match(ep):
            raise ZenohEndpointError(
                f"zenoh endpoint {ep!r}: expected a locator like tcp/127.0.0.1:7447"
            )
        if security is None:
            continue
        if not ep.startswith("tls/"):
            proto, _, rest = ep.partition("/")
            hint = f": write tls/{rest}" if proto == "tcp" else ""
            raise ZenohEndpointError(
                f"zenoh endpoint {ep!r}: security is on (role {security.role!r}), so every "
                f"zenoh link is TLS{hint}"
            )
        if "#" in ep:  # endpoint configuration overrides the link's TLS settings
            raise ZenohEndpointError(
                f"zenoh endpoint {ep!r}: security is on, so a locator may not carry its own "
                "configuration ('#...': it could turn off certificate checks)"
            )


def make_config(
    listen: Sequence[str] = (),
    connect: Sequence[str] = (),
    security: RoleSecurity | Literal[_Default.FROM_ENVIRONMENT] | None = FROM_ENVIRONMENT,
) -> zenoh.Config:
    """A peer configuration listening on ``listen`` and connecting to ``connect``
    (zenoh locators such as ``tcp/127.0.0.1:7447``). With ``security`` (by default the
    material ``RHTL_SECURITY`` names, if set; ``None`` for none) every locator must be
    ``tls/`` and the role's TLS and access rules are applied. Raises
    :class:`ZenohEndpointError` and :class:`rhtl.security.SecurityError` (both bad input)."""
    sec = _resolve(security)
    _check_locators(listen, connect, sec)
    conf = zenoh.Config()
    conf.insert_json5("mode", '"peer"')
    conf.insert_json5("scouting/multicast/enabled", "false")
    conf.insert_json5("scouting/gossip/enabled", "true")
    conf.insert_json5("listen/endpoints", json.dumps(list(listen)))
    conf.insert_json5("connect/endpoints", json.dumps(list(connect)))
    retry = {"period_init_ms": 100, "period_max_ms": 1000, "period_increase_factor": 2}
    conf.insert_json5("connect/retry", json.dumps(retry))
    conf.insert_json5("listen/retry", json.dumps(retry))
    if sec is not None:
        for path, value in sec.zenoh_settings().items():
            conf.insert_json5(path, json.dumps(value))
    return conf


def _is_loopback(locator: str) -> bool:
    m = _HOST_RE.match(locator)
    if m is None:
        return locator.startswith(("unixsock-stream/", "unixpipe/"))
    host = m.group("ip6") or m.group("host")
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def open_session(
    listen: Sequence[str] = (),
    connect: Sequence[str] = (),
    security: RoleSecurity | Literal[_Default.FROM_ENVIRONMENT] | None = FROM_ENVIRONMENT,
    settings: Mapping[str, Any] | None = None,
) -> zenoh.Session:
    """Open a peer session (see :func:`make_config`; ``settings`` adds further entries,
    ``{zenoh key path: JSON value}``, such as ``downsampling``). Raises
    :class:`ZenohEndpointError` for a malformed locator, :class:`rhtl.security.SecurityError`
    for bad security material and :class:`ZenohOpenError` when zenoh refuses (say, a listen
    address that is not this machine's)."""
    sec = _resolve(security)
    conf = make_config(listen=listen, connect=connect, security=sec)
    for path, value in (settings or {}).items():
        conf.insert_json5(path, json.dumps(value))
    try:
        session = zenoh.open(conf)
    except zenoh.ZError as exc:
        where = ", ".join(
            [*(f"listen {ep}" for ep in listen), *(f"connect {ep}" for ep in connect)]
        )
        reason = str(exc).split(" at /")[0]  # drop zenoh's source locations
        raise ZenohOpenError(
            f"cannot open a zenoh session ({where or 'no endpoints'}): {reason}"
        ) from None
    exposed = [ep for ep in (*listen, *connect) if not _is_loopback(ep)]
    if sec is None and exposed:
        log.warning(
            "zenoh on %s without security: anyone who reaches it can publish poses and "
            "observations (README: Security; RHTL_SECURITY turns on TLS and access rules)",
            ", ".join(exposed),
        )
    elif sec is not None:
        log.info("zenoh: mutual TLS as role %r, access rules on", sec.role)
    return session
