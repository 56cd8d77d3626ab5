"""The generated access rules, judged against the issue's words and against the code.

* An evaluator of zenoh's ACL semantics (a rule matches a message type, a flow, a key
  included in one of its key expressions and a subject; explicit deny beats allow beats the
  default) runs every role's rules against a table written from issue 14's text, not from
  ``rhtl.keys.role_traffic``: who alone may publish what.
* The call sites: every key expression a part's code passes to a publisher, subscriber,
  queryable or query must be in that role's traffic, or a secured run would drop it
  silently (zenoh logs a denial only at TRACE).
"""

from __future__ import annotations

import ast
import itertools
from pathlib import Path
from typing import Any

import pytest
import zenoh

from rhtl import keys
from rhtl.security.access_rules import access_control
from rhtl.security.layout import ROLES, common_name

ROOT = Path(__file__).resolve().parents[2]

POSE, OBSERVATION, FRAME = keys.mocap_pose(), keys.vision_observation(), keys.camera_frame()
DECISION, SETPOINT, STATUS = keys.planner_decision(), keys.flight_setpoint(), keys.flight_status()
CLOCK, FLOOR, CONTROL = keys.sim_clock(), keys.sim_floor(), keys.sim_control()

# issue 14: "only the mocap bridge or SITL may publish poses, only vision may publish
# observations, only the planner decisions, [only the onboard process its state and
# setpoints], only the SITL the clock and floor, the control queryable only for the test
# role"; frames come from a camera, the real one or the SITL's
ONLY_PUBLISHERS = {
    POSE: {"mocap", "sitl"},
    OBSERVATION: {"vision"},
    DECISION: {"ground"},
    SETPOINT: {"onboard"},
    STATUS: {"onboard"},
    CLOCK: {"sitl"},
    FLOOR: {"sitl"},
    FRAME: {"camera", "sitl"},
}
# what each part must receive to work (from the lead's brief and the processes' inputs)
MUST_RECEIVE = {
    "ground": {POSE, OBSERVATION, SETPOINT, STATUS, CLOCK, FLOOR},
    "vision": {POSE, FRAME},
    "onboard": {POSE, CLOCK},
    "test": set(ONLY_PUBLISHERS),
}
MESSAGES = (
    "put",
    "delete",
    "declare_subscriber",
    "query",
    "declare_queryable",
    "reply",
    "liveliness_token",
    "declare_liveliness_subscriber",
    "liveliness_query",
)


def allowed(acl: dict[str, Any], message: str, flow: str, key: str, peer: str) -> bool:
    """Whether ``acl`` lets ``message`` on ``key`` pass in ``flow`` to/from a TLS peer
    whose certificate is ``peer``'s."""
    if not acl.get("enabled", False):
        return True
    subjects = {
        s["id"]
        for s in acl["subjects"]
        if common_name(peer) in s.get("cert_common_names", [common_name(peer)])
        and "tls" in s.get("link_protocols", ["tls"])
    }
    rules = {r["id"]: r for r in acl["rules"]}
    verdicts = set()
    for policy in acl["policies"]:
        if not subjects & set(policy["subjects"]):
            continue
        for rule in (rules[i] for i in policy["rules"]):
            if (
                message in rule["messages"]
                and flow in rule.get("flows", ["ingress", "egress"])
                and any(zenoh.KeyExpr(e).includes(zenoh.KeyExpr(key)) for e in rule["key_exprs"])
            ):
                verdicts.add(rule["permission"])
    if "deny" in verdicts:
        return False
    return "allow" in verdicts or acl["default_permission"] == "allow"


ACLS = {role: access_control(role) for role in ROLES}


def test_deny_by_default_everywhere() -> None:
    for acl in ACLS.values():
        assert acl["enabled"] is True and acl["default_permission"] == "deny"
        for subject in acl["subjects"]:
            assert subject["cert_common_names"] and subject["link_protocols"] == ["tls"]


@pytest.mark.parametrize("receiver", ROLES)
def test_a_role_accepts_each_stream_only_from_its_publishers(receiver: str) -> None:
    for key, peer in itertools.product(ONLY_PUBLISHERS, ROLES):
        if allowed(ACLS[receiver], "put", "ingress", key, peer):
            assert peer in ONLY_PUBLISHERS[key], (receiver, key, peer)


@pytest.mark.parametrize("sender", ROLES)
def test_a_role_sends_only_its_own_streams(sender: str) -> None:
    for key, peer in itertools.product(ONLY_PUBLISHERS, ROLES):
        if allowed(ACLS[sender], "put", "egress", key, peer):
            assert sender in ONLY_PUBLISHERS[key], (sender, key, peer)


@pytest.mark.parametrize("receiver", sorted(MUST_RECEIVE))
def test_each_part_gets_what_it_needs_from_every_legitimate_publisher(receiver: str) -> None:
    for key in MUST_RECEIVE[receiver]:
        for publisher in ONLY_PUBLISHERS[key]:
            # the receiver lets the data in and its subscription out ...
            assert allowed(ACLS[receiver], "put", "ingress", key, publisher), (receiver, key)
            assert allowed(ACLS[receiver], "declare_subscriber", "egress", key, publisher)
            # ... and the publisher lets the subscription in and the data out
            assert allowed(ACLS[publisher], "declare_subscriber", "ingress", key, receiver)
            assert allowed(ACLS[publisher], "put", "egress", key, receiver), (publisher, key)


def test_every_vehicle_is_covered() -> None:
    other = keys.mocap_pose("quad2")
    assert allowed(ACLS["ground"], "put", "ingress", other, "mocap")
    assert not allowed(ACLS["ground"], "put", "ingress", other, "camera")


def test_the_control_queryable_is_for_the_test_role_only() -> None:
    for role, peer in itertools.product(ROLES, ROLES):
        acl = ACLS[role]
        sitl_serves_test = role == "sitl" and peer == "test"
        test_asks_sitl = role == "test" and peer == "sitl"
        assert allowed(acl, "query", "ingress", CONTROL, peer) == sitl_serves_test, (role, peer)
        assert allowed(acl, "reply", "egress", CONTROL, peer) == sitl_serves_test
        assert allowed(acl, "declare_queryable", "egress", CONTROL, peer) == sitl_serves_test
        assert allowed(acl, "query", "egress", CONTROL, peer) == test_asks_sitl
        assert allowed(acl, "reply", "ingress", CONTROL, peer) == test_asks_sitl


def test_nothing_else_is_allowed() -> None:
    """No deletes, no liveliness, no queries but the control one, and nothing at all on a
    key outside the stack's."""
    for role, peer, flow in itertools.product(ROLES, ROLES, ("ingress", "egress")):
        acl = ACLS[role]
        for key in (*ONLY_PUBLISHERS, CONTROL, "rhtl/quad/other", "other/key"):
            for message in MESSAGES:
                if allowed(acl, message, flow, key, peer):
                    assert key in ONLY_PUBLISHERS or key == CONTROL, (role, message, key)
                    assert message in ("put", "declare_subscriber") or key == CONTROL
                    assert message in (
                        "put",
                        "declare_subscriber",
                        "query",
                        "reply",
                        "declare_queryable",
                    )


# ----------------------------------------------------------------------------- the code

# which role each part's code runs as; rhtl/clock_source.py is called by two of them
ROLE_OF_FILE = {
    "ground_station": ("ground",),
    "onboard": ("onboard",),
    "vision": ("vision",),
    "vision/camera_publisher.py": ("camera",),
    "mocap": ("mocap",),
    "sitl": ("sitl",),
    "sitl/testing.py": ("test",),
    "rhtl/clock_source.py": ("ground", "onboard"),
}
DIRECTION = {
    "declare_publisher": "publishes",
    "put": "publishes",
    "declare_subscriber": "subscribes",
    "declare_queryable": "serves",
    "reply": "serves",
    "get": "queries",
    "declare_querier": "queries",
}
# uses a secured run refuses on purpose
REFUSED = {
    # rhtl run's end-of-run query of the SITL's counters (run_stack.sitl_stats): the control
    # queryable answers the test role only, so a secured summary has no SITL stats
    ("ground", "queries", CONTROL),
}


def _key_uses(path: Path) -> list[tuple[str, str, int]]:
    """(direction or "uses", key expression, line) for each ``keys.<fn>(...)`` in ``path``."""
    tree = ast.parse(path.read_text(encoding="utf-8"))
    direct: dict[int, str] = {}
    for node in ast.walk(tree):
        if (
            isinstance(node, ast.Call)
            and isinstance(node.func, ast.Attribute)
            and node.args
            and node.func.attr in DIRECTION
        ):
            direct[id(node.args[0])] = DIRECTION[node.func.attr]
    uses = []
    for node in ast.walk(tree):
        if (
            isinstance(node, ast.Call)
            and isinstance(node.func, ast.Attribute)
            and isinstance(node.func.value, ast.Name)
            and node.func.value.id == "keys"
        ):
            key = getattr(keys, node.func.attr)()  # the default vehicle
            uses.append((direct.get(id(node), "uses"), key, node.lineno))
    return uses


def _roles_of(rel: str) -> tuple[str, ...]:
    for prefix in sorted(ROLE_OF_FILE, key=len, reverse=True):
        if rel == prefix or rel.startswith(prefix + "/"):
            return ROLE_OF_FILE[prefix]
    return ()


def test_every_key_the_code_uses_is_in_its_role_traffic() -> None:
    table = keys.role_traffic()
    checked = 0
    for path in sorted(ROOT.glob("*/**/*.py")):
        rel = path.relative_to(ROOT).as_posix()
        for role in _roles_of(rel):
            traffic = table[role]
            for direction, key, line in _key_uses(path):
                checked += 1
                if (role, direction, key) in REFUSED:
                    continue
                where = f"{rel}:{line} ({role})"
                if direction == "uses":
                    every = (
                        *traffic.publishes,
                        *traffic.subscribes,
                        *traffic.serves,
                        *traffic.queries,
                    )
                    assert key in every, f"{where} uses {key}, not in keys.role_traffic()"
                else:
                    assert key in getattr(traffic, direction), f"{where}: {direction} {key}?"
    assert checked > 30  # the walk found the call sites
