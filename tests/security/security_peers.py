"""Zenoh sessions for the security tests: the lab's own (through ``rhtl.zenoh_config`` with a
role's material) and an attacker's (raw zenoh configuration, no access rules of its own,
whatever certificate it has managed to get).

Waiting is on events with deadlines: a link shows in ``session.info.peers_zid()``, a
sample in an :class:`Inbox`. A negative ("this never arrives") is decided by a positive
that must come after it: see ``test_attacks``.
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import zenoh

from rhtl.processes import free_tcp_port
from rhtl.security.layout import RoleFiles
from rhtl.security.role_material import load_role_security
from rhtl.zenoh_config import make_config, open_session

WAIT_S = 10.0  # generous: the machine is shared


def tls_locator() -> str:
    return f"tls/127.0.0.1:{free_tcp_port()}"


def lab_session(
    lab: Path, role: str, listen: Sequence[str] = (), connect: Sequence[str] = ()
) -> zenoh.Session:
    """A session of the lab's ``role`` (mutual TLS and the role's access rules)."""
    return open_session(listen=listen, connect=connect, security=load_role_security(lab, role))


def attacker_session(
    *,
    listen: Sequence[str] = (),
    connect: Sequence[str] = (),
    files: RoleFiles | None = None,
    trust: Path | None = None,
    mode: str = "peer",
    access_control: dict[str, Any] | None = None,
) -> zenoh.Session:
    """A session someone else opens: TLS (or plain locators, as given) with the certificate
    and key in ``files`` (none: no client certificate), trusting ``trust`` (the lab's CA
    certificate is public, so a capable attacker has it). No access rules unless given."""
    c = zenoh.Config()
    c.insert_json5("mode", json.dumps(mode))
    c.insert_json5("scouting/multicast/enabled", "false")
    c.insert_json5("listen/endpoints", json.dumps(list(listen)))
    c.insert_json5("connect/endpoints", json.dumps(list(connect)))
    retry = {"period_init_ms": 100, "period_max_ms": 500, "period_increase_factor": 2}
    c.insert_json5("connect/retry", json.dumps(retry))
    tls: dict[str, Any] = {"verify_name_on_connect": True}
    if trust is not None:
        tls["root_ca_certificate"] = str(trust)
    if files is not None:
        tls |= {
            "root_ca_certificate": str(trust or files.ca_cert),
            "listen_certificate": str(files.cert),
            "listen_private_key": str(files.key),
            "connect_certificate": str(files.cert),
            "connect_private_key": str(files.key),
            "enable_mtls": True,
        }
    c.insert_json5("transport/link/tls", json.dumps(tls))
    if access_control is not None:
        c.insert_json5("access_control", json.dumps(access_control))
    return zenoh.open(c)


def wait_until(predicate: Callable[[], bool], what: str, timeout_s: float = WAIT_S) -> None:
    deadline = time.monotonic() + timeout_s
    while not predicate():
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out after {timeout_s:.0f} s waiting for {what}")
        time.sleep(0.01)


def linked(a: zenoh.Session, b: zenoh.Session) -> bool:
    """Whether ``a`` and ``b`` have a transport to each other."""
    return b.info.zid() in a.info.peers_zid() and a.info.zid() in b.info.peers_zid()


def wait_linked(a: zenoh.Session, b: zenoh.Session) -> None:
    wait_until(lambda: linked(a, b), "the two sessions to link")


def wait_matched(publisher: Any) -> None:
    """Until ``publisher`` knows of a matching subscriber."""
    wait_until(lambda: publisher.matching_status.matching, "a matching subscriber")


class Inbox:
    """Every sample received on the keys it subscribes to. Samples go into each
    subscriber's zenoh channel (FIFO) on zenoh's receive task, in arrival order; Python
    callbacks would run on a thread per subscriber and lose that order. :meth:`wait_for`
    therefore reads the awaited key first and the others after it: whatever arrived before
    the awaited sample is then in hand."""

    def __init__(self, session: zenoh.Session, *key_exprs: str) -> None:
        self._subs = {k: session.declare_subscriber(k) for k in key_exprs}
        self._got: dict[str, list[bytes]] = {k: [] for k in key_exprs}

    def _drain(self, key: str) -> None:
        while (sample := self._subs[key].try_recv()) is not None:
            self._got[key].append(sample.payload.to_bytes())

    def payloads(self, key: str) -> list[bytes]:
        self._drain(key)
        return list(self._got[key])

    def everything(self) -> list[bytes]:
        return [p for k in self._subs for p in self.payloads(k)]

    def wait_for(self, key: str, payload: bytes, timeout_s: float = WAIT_S) -> None:
        wait_until(lambda: payload in self.payloads(key), f"{payload!r} on {key}", timeout_s)
        for other in self._subs:
            self._drain(other)


def weakened_session(
    lab: Path,
    role: str,
    *,
    listen: Sequence[str] = (),
    connect: Sequence[str] = (),
    mtls: bool = True,
    rules: Callable[[dict[str, Any]], dict[str, Any]] | None = None,
) -> zenoh.Session:
    """A session of the lab's ``role`` with part of its protection changed: ``mtls=False``
    stops demanding client certificates, ``rules`` rewrites its access rules (return
    ``{"enabled": False}`` to drop them)."""
    settings = load_role_security(lab, role).zenoh_settings()
    settings["transport/link/tls"]["enable_mtls"] = mtls
    if rules is not None:
        settings["access_control"] = rules(settings["access_control"])
    conf = make_config(listen=listen, connect=connect, security=None)
    for path, value in settings.items():
        conf.insert_json5(path, json.dumps(value))
    return zenoh.open(conf)


def no_rules(_rules: dict[str, Any]) -> dict[str, Any]:
    return {"enabled": False}


def announce_everything(rules: dict[str, Any]) -> dict[str, Any]:
    """The role tells every peer what it subscribes to and serves, so the protection left
    is its ingress filter alone: what holds against a client that sends unasked (a client
    library other than zenoh-python's can)."""
    rules["subjects"].append({"id": "anyone"})
    for message in ("declare_subscriber", "declare_queryable"):
        rule_id = f"announce-{message}"
        rules["rules"].append(
            {
                "id": rule_id,
                "messages": [message],
                "flows": ["egress"],
                "permission": "allow",
                "key_exprs": ["**"],
            }
        )
        rules["policies"].append({"id": rule_id, "rules": [rule_id], "subjects": ["anyone"]})
    return rules
