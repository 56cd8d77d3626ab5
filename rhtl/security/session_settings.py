"""A role's zenoh settings: mutual TLS and its access rules.

Every link is TLS (``transport/link/protocols = ["tls"]``: a tcp, udp or quic link is
refused outright, in both directions) with mutual authentication: a listener demands a
certificate signed by the lab's CA (``enable_mtls``; zenoh then also holds both sides to
TLS 1.3), a connector presents its own and checks the listener's name against its SAN
(``verify_name_on_connect``), and a link is closed when the peer's certificate expires.
On top, the role's deny-by-default ``access_control`` (:mod:`rhtl.security.access_rules`).

:func:`session_settings` gives ``{zenoh key path: JSON value}``, which
:func:`rhtl.zenoh_config.make_config` inserts one by one; :func:`config_document` nests the
same settings into the tree of a zenoh configuration file.
"""

from __future__ import annotations

from typing import Any

from rhtl.security.access_rules import access_control


def session_settings(role: str, ca_cert: str, cert: str, key: str) -> dict[str, Any]:
    """``role``'s settings, with the three PEM files at the paths given (as zenoh will read
    them: a relative path is relative to the process's working directory)."""
    tls = {
        "root_ca_certificate": ca_cert,
        "listen_certificate": cert,
        "listen_private_key": key,
        "connect_certificate": cert,
        "connect_private_key": key,
        "enable_mtls": True,
        "verify_name_on_connect": True,
        "close_link_on_expiration": True,
    }
    return {
        "transport/link/protocols": ["tls"],
        "transport/link/tls": tls,
        "access_control": access_control(role),
    }


def config_document(settings: dict[str, Any]) -> dict[str, Any]:
    """``settings`` as a nested configuration tree, in peer mode with multicast scouting off
    as every rhtl session has them, and empty endpoint lists to fill in (zenoh's default
    listener is tcp, which these settings refuse)."""
    doc: dict[str, Any] = {
        "mode": "peer",
        "scouting": {"multicast": {"enabled": False}},
        "listen": {"endpoints": []},
        "connect": {"endpoints": []},
    }
    for path, value in settings.items():
        node = doc
        *parents, leaf = path.split("/")
        for part in parents:
            node = node.setdefault(part, {})
        node[leaf] = value
    return doc
