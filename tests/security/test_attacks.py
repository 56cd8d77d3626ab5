"""Attacks on secured zenoh sessions, each against real sessions on loopback.

The attacker has what anyone on the machine or network has: the README, ``rhtl/keys.py``,
the lab's public CA certificate, a zenoh library with no access rules of its own, and in
some tests a certificate: none, one from its own CA (made with ``rhtl security init`` too,
so its common names are the lab's), or the lab's own *camera* certificate, taken from the
machine that runs the camera.

"It never arrives" is decided without sleeping: the forged sample is followed **on the
same link** by a sample the receiver does accept (zenoh keeps the order of one session's
samples of one priority on one link, and :class:`~security_peers.Inbox` keeps it on
arrival), so once the follower has arrived the forged one would have too. Where the attacker has no link at all, a legitimate peer of the same
receiver connects after it and is served first.

Each attack is also run with the protection removed (``*_without_protection``) and must
then succeed, so no test passes for want of a working attack.
"""

from __future__ import annotations

from collections.abc import Callable
from contextlib import ExitStack
from pathlib import Path
from typing import Any

import pytest
import zenoh
from security_peers import (
    Inbox,
    announce_everything,
    attacker_session,
    lab_session,
    linked,
    no_rules,
    tls_locator,
    wait_linked,
    wait_matched,
    weakened_session,
)

from rhtl import keys
from rhtl.messages import MocapPose
from rhtl.security.layout import RoleFiles

POSE = keys.mocap_pose()
OBSERVATION = keys.vision_observation()
FRAME = keys.camera_frame()
CONTROL = keys.sim_control()


def _pose(x_m: float) -> bytes:
    return MocapPose(t_s=1.0, pos_enu_m=(x_m, 0.0, 1.2), quat_enu_flu_wxyz=(1, 0, 0, 0)).to_bytes()


LEGIT_POSE, FORGED_POSE = _pose(0.0), _pose(0.6)
FORGED_OBSERVATION = b'{"t_s": 1.0, "window": "all free"}'


# ----------------------------------------------------------------------------- no certificate


def test_no_certificate_client_cannot_connect(lab: Path, sessions: ExitStack) -> None:
    here = tls_locator()
    sessions.enter_context(lab_session(lab, "ground", listen=[here]))
    ca = RoleFiles.under(lab, "ground").ca_cert
    with pytest.raises(zenoh.ZError):
        attacker_session(connect=[here], trust=ca, mode="client")
    # the same client with a lab certificate gets in: the certificate is all it lacked
    sessions.enter_context(
        attacker_session(connect=[here], files=RoleFiles.under(lab, "mocap"), mode="client")
    )


def _attack_without_certificate(
    ground: zenoh.Session, here: str, scheme: str, lab: Path, sessions: ExitStack
) -> tuple[zenoh.Session, Inbox, Inbox]:
    """An attacker peer without a certificate connects to ``ground``, listens to everything
    and puts a forged pose."""
    inbox = Inbox(ground, POSE)
    ca = RoleFiles.under(lab, "ground").ca_cert
    attacker = sessions.enter_context(
        attacker_session(connect=[here.replace("tls/", f"{scheme}/")], trust=ca)
    )
    overheard = Inbox(attacker, "rhtl/**")  # an attacker's own rules would let it
    attacker.put(POSE, FORGED_POSE)
    return attacker, inbox, overheard


@pytest.mark.parametrize("scheme", ["tls", "tcp"])
def test_no_certificate_peer_cannot_publish_or_receive(
    lab: Path, sessions: ExitStack, scheme: str
) -> None:
    """Without a certificate (TLS trusting the lab's CA, or plain tcp to the TLS port) an
    attacker never gets a link: its poses do not arrive, it hears nothing."""
    here = tls_locator()
    ground = sessions.enter_context(lab_session(lab, "ground", listen=[here]))
    attacker, inbox, overheard = _attack_without_certificate(ground, here, scheme, lab, sessions)
    mocap = sessions.enter_context(lab_session(lab, "mocap", connect=[here]))
    wait_linked(ground, mocap)
    pub = mocap.declare_publisher(POSE)
    wait_matched(pub)
    pub.put(LEGIT_POSE)
    ground.put(keys.planner_decision(), b"decision")
    inbox.wait_for(POSE, LEGIT_POSE)
    attacker.put(POSE, FORGED_POSE)
    assert ground.info.peers_zid() == [mocap.info.zid()]
    assert not linked(ground, attacker)
    assert inbox.payloads(POSE) == [LEGIT_POSE]
    assert [p for p in overheard.everything() if p != FORGED_POSE] == []  # only its own


def test_no_certificate_without_protection(lab: Path, sessions: ExitStack) -> None:
    """Control: a listener that does not demand client certificates lets the same attacker
    in, and its pose arrives."""
    here = tls_locator()
    ground = sessions.enter_context(
        weakened_session(lab, "ground", listen=[here], mtls=False, rules=no_rules)
    )
    attacker, inbox, _ = _attack_without_certificate(ground, here, "tls", lab, sessions)
    wait_linked(ground, attacker)
    pub = attacker.declare_publisher(POSE)
    wait_matched(pub)
    pub.put(FORGED_POSE)
    inbox.wait_for(POSE, FORGED_POSE)


# ----------------------------------------------------------------------------- another CA


def test_certificate_from_another_ca_cannot_connect(
    lab: Path, rogue_lab: Path, sessions: ExitStack
) -> None:
    """A mocap certificate from the attacker's own CA (same CN ``rhtl-mocap``), trusting the
    lab's CA, connecting to the ground station: no link, no pose."""
    here = tls_locator()
    ground = sessions.enter_context(lab_session(lab, "ground", listen=[here]))
    inbox = Inbox(ground, POSE)
    rogue = RoleFiles.under(rogue_lab, "mocap")
    attacker = sessions.enter_context(
        attacker_session(connect=[here], files=rogue, trust=RoleFiles.under(lab, "mocap").ca_cert)
    )
    attacker.put(POSE, FORGED_POSE)
    mocap = sessions.enter_context(lab_session(lab, "mocap", connect=[here]))
    wait_linked(ground, mocap)
    pub = mocap.declare_publisher(POSE)
    wait_matched(pub)
    pub.put(LEGIT_POSE)
    inbox.wait_for(POSE, LEGIT_POSE)
    assert not linked(ground, attacker)
    assert inbox.payloads(POSE) == [LEGIT_POSE]


def test_listener_from_another_ca_is_not_trusted(
    lab: Path, rogue_lab: Path, sessions: ExitStack
) -> None:
    """The attacker listens where the ground station expects the SITL, with the rogue CA's
    SITL certificate: the ground station does not link to it. It links to the real SITL it
    also connects to, whose pose arrives first."""
    fake, real = tls_locator(), tls_locator()
    attacker = sessions.enter_context(
        attacker_session(
            listen=[fake],
            files=RoleFiles.under(rogue_lab, "sitl"),
            trust=RoleFiles.under(lab, "sitl").ca_cert,
        )
    )
    sitl = sessions.enter_context(lab_session(lab, "sitl", listen=[real]))
    ground = sessions.enter_context(lab_session(lab, "ground", connect=[fake, real]))
    inbox = Inbox(ground, POSE)
    wait_linked(ground, sitl)
    pub = sitl.declare_publisher(POSE)
    wait_matched(pub)
    attacker.put(POSE, FORGED_POSE)
    pub.put(LEGIT_POSE)
    inbox.wait_for(POSE, LEGIT_POSE)
    assert not linked(ground, attacker)
    assert inbox.payloads(POSE) == [LEGIT_POSE]


# ----------------------------------------------------------------------------- camera certificate


def _camera_forges(
    receiver: zenoh.Session,
    here: str,
    lab: Path,
    sessions: ExitStack,
    forged: dict[str, bytes],
    announced: bool,
) -> Inbox:
    """With the lab's camera certificate (and no access rules of its own), the attacker puts
    each forged sample, then a frame — which a camera may publish — on the same link, and
    waits until that frame has arrived. When the receiver ``announced`` its subscriptions to
    the camera, the attacker first waits until it knows of each, so the forgeries are sent."""
    inbox = Inbox(receiver, *forged, FRAME)
    attacker = sessions.enter_context(
        attacker_session(connect=[here], files=RoleFiles.under(lab, "camera"))
    )
    wait_linked(receiver, attacker)
    publishers = {key: attacker.declare_publisher(key) for key in (*forged, FRAME)}
    for key, pub in publishers.items():
        if announced or key == FRAME:
            wait_matched(pub)
    for key, payload in forged.items():
        publishers[key].put(payload)
    publishers[FRAME].put(b"frame after the forgeries")
    inbox.wait_for(FRAME, b"frame after the forgeries")
    return inbox


CAMERA_CASES = {
    "ground": {POSE: FORGED_POSE, OBSERVATION: FORGED_OBSERVATION},
    "vision": {POSE: FORGED_POSE},
}


@pytest.mark.parametrize("rules", [None, announce_everything], ids=["as-made", "ingress-only"])
@pytest.mark.parametrize("receiver_role", sorted(CAMERA_CASES))
def test_camera_certificate_cannot_publish_poses_or_observations(
    lab: Path,
    sessions: ExitStack,
    receiver_role: str,
    rules: Callable[[dict[str, Any]], dict[str, Any]] | None,
) -> None:
    """The ground station (poses, observations) and the vision process (poses) drop what the
    camera's certificate publishes on keys that are not the camera's. ``ingress-only``: the
    receiver even tells the camera it subscribes, so the forged samples are sent for sure
    and only its ingress filter stops them."""
    here = tls_locator()
    receiver = sessions.enter_context(
        weakened_session(lab, receiver_role, listen=[here], rules=rules)
        if rules
        else lab_session(lab, receiver_role, listen=[here])
    )
    inbox = _camera_forges(
        receiver, here, lab, sessions, CAMERA_CASES[receiver_role], announced=rules is not None
    )
    for key in CAMERA_CASES[receiver_role]:
        assert inbox.payloads(key) == [], key


@pytest.mark.parametrize("receiver_role", sorted(CAMERA_CASES))
def test_camera_certificate_without_protection(
    lab: Path, sessions: ExitStack, receiver_role: str
) -> None:
    """Control: the same receiver with TLS but no access rules takes the forgeries."""
    here = tls_locator()
    receiver = sessions.enter_context(
        weakened_session(lab, receiver_role, listen=[here], rules=no_rules)
    )
    inbox = _camera_forges(
        receiver, here, lab, sessions, CAMERA_CASES[receiver_role], announced=True
    )
    for key, payload in CAMERA_CASES[receiver_role].items():
        assert inbox.payloads(key) == [payload], key


# ----------------------------------------------------------------------------- legitimate poses


@pytest.mark.parametrize("publisher_role", ["mocap", "sitl"])
def test_pose_publishers_reach_every_pose_subscriber(
    lab: Path, sessions: ExitStack, publisher_role: str
) -> None:
    """The mocap bridge and the SITL, each with its own certificate and rules, reach the
    ground station, the vision process and the flight interface."""
    receivers = {}
    for role in ("ground", "vision", "onboard"):
        here = tls_locator()
        receivers[role] = (sessions.enter_context(lab_session(lab, role, listen=[here])), here)
    inboxes = {role: Inbox(s, POSE) for role, (s, _) in receivers.items()}
    publisher = sessions.enter_context(
        lab_session(lab, publisher_role, connect=[here for _, here in receivers.values()])
    )
    for s, _ in receivers.values():
        wait_linked(s, publisher)
    pub = publisher.declare_publisher(POSE)
    wait_matched(pub)
    # every receiver's subscription reaches the publisher in its own time: keep publishing
    # (at the mocap rate) until each has a pose, as a mocap stream would
    import time

    deadline = time.monotonic() + 10.0
    while not all(i.payloads(POSE) for i in inboxes.values()):
        assert time.monotonic() < deadline, {r: len(i.payloads(POSE)) for r, i in inboxes.items()}
        pub.put(LEGIT_POSE)
        time.sleep(1 / 120)
    for role, inbox in inboxes.items():
        assert set(inbox.payloads(POSE)) == {LEGIT_POSE}, role


# ----------------------------------------------------------------------------- control queryable


def _serve_control(sitl: zenoh.Session) -> Any:
    def on_query(query: zenoh.Query) -> None:
        query.reply(CONTROL, b'{"faults": "injected"}')

    return sitl.declare_queryable(CONTROL, on_query)


def _replies(session: zenoh.Session, timeout_s: float = 2.0) -> list[bytes]:
    return [
        r.ok.payload.to_bytes()
        for r in session.get(CONTROL, payload=b'{"op": "faults"}', timeout=timeout_s)
        if r.ok is not None
    ]


def _query_until_answered(session: zenoh.Session, timeout_s: float = 10.0) -> list[bytes]:
    """Queries until the first answer (the queryable's declaration may still be on its way)."""
    import time

    deadline = time.monotonic() + timeout_s
    while not (answers := _replies(session, timeout_s=1.0)):
        assert time.monotonic() < deadline, "no answer from the control queryable"
    return answers


@pytest.mark.parametrize("rules", [None, announce_everything], ids=["as-made", "ingress-only"])
@pytest.mark.parametrize("querier_role", ["ground", "vision", "camera", "onboard"])
def test_control_queryable_answers_only_the_test_role(
    lab: Path,
    sessions: ExitStack,
    querier_role: str,
    rules: Callable[[dict[str, Any]], dict[str, Any]] | None,
) -> None:
    """The SITL's control queryable answers the ``test`` role and nobody else, even a peer
    with a lab certificate and no rules of its own. The test role is answered first, so the
    queryable is up and reachable when the other role asks."""
    here = tls_locator()
    sitl = sessions.enter_context(
        weakened_session(lab, "sitl", listen=[here], rules=rules)
        if rules
        else lab_session(lab, "sitl", listen=[here])
    )
    queryable = _serve_control(sitl)
    tester = sessions.enter_context(lab_session(lab, "test", connect=[here]))
    other = sessions.enter_context(
        attacker_session(connect=[here], files=RoleFiles.under(lab, querier_role))
    )
    wait_linked(sitl, other)
    assert _query_until_answered(tester) == [b'{"faults": "injected"}']
    if rules is not None:  # the other side was told of the queryable: its query is sent
        querier = other.declare_querier(CONTROL)
        wait_matched(querier)
    assert _replies(other) == []
    queryable.undeclare()


def test_control_queryable_without_protection(lab: Path, sessions: ExitStack) -> None:
    """Control: without the SITL's access rules, the ground station's certificate gets an
    answer."""
    here = tls_locator()
    sitl = sessions.enter_context(weakened_session(lab, "sitl", listen=[here], rules=no_rules))
    queryable = _serve_control(sitl)
    other = sessions.enter_context(
        attacker_session(connect=[here], files=RoleFiles.under(lab, "ground"))
    )
    wait_linked(sitl, other)
    assert _query_until_answered(other) == [b'{"faults": "injected"}']
    queryable.undeclare()
