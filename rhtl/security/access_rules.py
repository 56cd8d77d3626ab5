"""Zenoh ``access_control`` for one role, generated from :func:`rhtl.keys.role_traffic`.

Zenoh peers in rhtl link directly (no router), and an access rule only protects the node
it is configured on: each process filters what it receives and what it sends. So every
role gets its own deny-by-default rules, written from both ends of each stream:

* a **publisher** may ``put`` a key to the roles that subscribe to it (egress) and accepts
  their ``declare_subscriber`` (ingress) — without the latter it never learns anyone
  listens;
* a **subscriber** accepts ``put`` on the key only from the roles that publish it (ingress:
  this is what drops a forged pose) and sends its ``declare_subscriber`` to them (egress:
  with default deny, a subscription that is not let out receives nothing at all);
* a **queryable** declares itself to, accepts queries from and replies to the roles that
  may query it; a **querier** the converse.

Subjects are certificate common names (``rhtl-<role>``) on TLS links. A subject matches
the *directly connected* peer, which in rhtl's peer-to-peer topology is the publisher
itself; behind a zenoh router it would be the router, and these rules would have to be
enforced there instead. Vehicle names are wildcards (``rhtl/*/mocap/pose``): with one
certificate per role, per-vehicle rules would add nothing. ``delete`` and liveliness are
never allowed: rhtl uses neither.
"""

from __future__ import annotations

from collections import defaultdict
from typing import Any

from rhtl import keys
from rhtl.security.layout import ROLES, common_name

# (message, flow) pairs for each side of a stream
_PUBLISHER = (("put", "egress"), ("declare_subscriber", "ingress"))
_SUBSCRIBER = (("put", "ingress"), ("declare_subscriber", "egress"))
_QUERYABLE = (("declare_queryable", "egress"), ("query", "ingress"), ("reply", "egress"))
_QUERIER = (("declare_queryable", "ingress"), ("query", "egress"), ("reply", "ingress"))


def _grants(
    role: str, table: dict[str, keys.RoleTraffic]
) -> dict[tuple[str, str, tuple[str, ...]], list[str]]:
    """(message, flow, peer roles) -> the key expressions ``role`` may use them on."""

    def peers(key: str, side: str) -> tuple[str, ...]:
        return tuple(r for r, t in table.items() if key in getattr(t, side))

    own = table[role]
    sides = (
        (own.publishes, "subscribes", _PUBLISHER),
        (own.subscribes, "publishes", _SUBSCRIBER),
        (own.serves, "queries", _QUERYABLE),
        (own.queries, "serves", _QUERIER),
    )
    grants: dict[tuple[str, str, tuple[str, ...]], list[str]] = defaultdict(list)
    for own_keys, other_side, actions in sides:
        for key in own_keys:
            others = peers(key, other_side)
            if not others:
                continue
            expr = keys.for_every_vehicle(key)
            for message, flow in actions:
                grants[(message, flow, others)].append(expr)
    return grants


def access_control(role: str, vehicle: str = keys.DEFAULT_VEHICLE) -> dict[str, Any]:
    """The ``access_control`` section of ``role``'s zenoh configuration (a JSON-able dict).
    ``vehicle`` only names the keys :func:`rhtl.keys.role_traffic` builds; the rules match
    every vehicle."""
    if role not in ROLES:
        raise ValueError(f"unknown role {role!r}: expected one of {', '.join(ROLES)}")
    grants = _grants(role, keys.role_traffic(vehicle))
    rules: list[dict[str, Any]] = []
    policies: list[dict[str, Any]] = []
    for n, ((message, flow, others), exprs) in enumerate(sorted(grants.items())):
        rule_id = f"{n:02d}-{message}-{flow}-{'-'.join(others)}"
        rules.append(
            {
                "id": rule_id,
                "messages": [message],
                "flows": [flow],
                "permission": "allow",
                "key_exprs": sorted(set(exprs)),
            }
        )
        policies.append({"id": rule_id, "rules": [rule_id], "subjects": list(others)})
    used = sorted({s for p in policies for s in p["subjects"]})
    subjects = [
        {"id": r, "cert_common_names": [common_name(r)], "link_protocols": ["tls"]} for r in used
    ]
    return {
        "enabled": True,
        "default_permission": "deny",
        "rules": rules,
        "subjects": subjects,
        "policies": policies,
    }
