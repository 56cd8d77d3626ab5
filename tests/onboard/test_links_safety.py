"""Link URLs and the safety state machine (pure, ManualClock time)."""

from __future__ import annotations

import itertools

import pytest

from onboard.safety import (
    DEFAULT_LIMITS,
    Action,
    IllegalTransition,
    SafetyLimits,
    SafetyMonitor,
    State,
)
from onboard.vector_field import Rect
from rhtl.clock import ManualClock
from rhtl.links import LinkUrlError, parse_link_url


@pytest.mark.parametrize(
    ("url", "pymav", "mavsdk"),
    [
        ("udpin://0.0.0.0:14540", "udpin:0.0.0.0:14540", "udpin://0.0.0.0:14540"),
        ("udpout://192.168.1.5:14555", "udpout:192.168.1.5:14555", "udpout://192.168.1.5:14555"),
        ("tcp://localhost:5760", "tcp:localhost:5760", "tcpout://localhost:5760"),
        ("serial:///dev/ttyACM0:921600", "/dev/ttyACM0", "serial:///dev/ttyACM0:921600"),
        ("serial:///dev/ttyUSB1", "/dev/ttyUSB1", "serial:///dev/ttyUSB1:57600"),
    ],
)
def test_link_urls_map_to_both_backends(url: str, pymav: str, mavsdk: str) -> None:
    spec = parse_link_url(url)
    assert spec.pymavlink_device() == pymav
    assert spec.mavsdk_url() == mavsdk
    if spec.scheme == "serial":
        assert spec.baud == (921600 if "921600" in url else 57600)


@pytest.mark.parametrize(
    ("url", "fragment"),
    [
        ("udpin:0.0.0.0:14540", "with '://'"),
        ("http://host:80", "expected udpin://"),
        ("udpin://0.0.0.0", "expected udpin://"),
        ("tcp://host:70000", "out of range"),
        ("", "expected udpin://"),
    ],
)
def test_bad_link_urls_get_one_line_errors(url: str, fragment: str) -> None:
    with pytest.raises(LinkUrlError) as err:
        parse_link_url(url)
    assert fragment in str(err.value) and "\n" not in str(err.value)
    assert repr(url) in str(err.value)


GRID = Rect((0.0, 0.0), (3.0, 2.4))


def airborne(limits: SafetyLimits = DEFAULT_LIMITS) -> SafetyMonitor:
    m = SafetyMonitor(GRID, limits)
    m.transition(State.ARMING, 0.0, "test")
    m.transition(State.TAKING_OFF, 0.1, "test")
    m.transition(State.FLYING, 0.2, "test")
    return m


def test_transitions_are_logged_with_reasons_and_illegal_ones_refused() -> None:
    seen = []
    m = SafetyMonitor(GRID)
    m.add_listener(seen.append)
    with pytest.raises(IllegalTransition):
        m.transition(State.FLYING, 0.0, "skip arming")
    m.transition(State.ARMING, 0.0, "user")
    m.transition(State.TAKING_OFF, 1.0, "armed")
    assert [t.to_state for t in seen] == [State.ARMING, State.TAKING_OFF]
    assert seen[1].to_json_dict() == {
        "t_s": 1.0,
        "from": "arming",
        "to": "taking_off",
        "reason": "armed",
    }


def test_mocap_stale_zeroes_velocity_then_lands() -> None:
    clock = ManualClock()
    m = airborne()
    last_pose_s = 0.0
    actions = []
    for _ in range(40):  # 50 Hz for 0.8 s without a pose
        clock.advance(0.02)
        t = clock.now_s()
        v = m.assess(
            t,
            mocap_age_s=t - last_pose_s,
            link_age_s=0.1,
            planner_age_s=0.0,
            pos_enu_m=(1.0, 1.0, 1.0),
        )
        actions.append((round(t, 2), v.action))
    first_zero = next(t for t, a in actions if a == Action.ZERO_VELOCITY)
    first_land = next(t for t, a in actions if a == Action.LAND)
    assert first_zero == pytest.approx(0.12, abs=0.021)
    assert first_land == pytest.approx(0.52, abs=0.021)
    assert kinds_once(m)
    assert all(a == Action.FOLLOW for t, a in actions if t <= 0.1)
    kinds = [f["kind"] for f in m.failsafes]
    assert kinds[0] == "mocap_stale" and "mocap_lost" in kinds
    assert kinds.count("mocap_stale") == 1  # reported once, not at every setpoint


def kinds_once(m: SafetyMonitor) -> bool:
    kinds = [f["kind"] for f in m.failsafes]
    return all(a != b for a, b in itertools.pairwise(kinds))


def test_planner_silence_holds_and_a_new_target_resumes() -> None:
    m = airborne(SafetyLimits(planner_silent_s=2.0))
    assert m.assess(1.0, 0.01, 0.1, 1.0, (1, 1, 1)).action == Action.FOLLOW
    assert m.state == State.FLYING
    m.assess(3.5, 0.01, 0.1, 2.5, (1, 1, 1))
    assert m.state == State.HOLDING
    assert "planner silent" in m.transitions[-1].reason
    m.transition(State.FLYING, 4.0, "new target")
    assert m.state == State.FLYING


def test_link_loss_is_reported_as_emergency() -> None:
    m = airborne()
    v = m.assess(5.0, 0.01, 2.0, 0.0, (1, 1, 1))
    assert v.action == Action.REPORT and m.state == State.EMERGENCY
    assert m.failsafes[-1]["kind"] == "link_lost"


def test_geocage_replaces_leaving_setpoints_and_lands_outside() -> None:
    m = airborne(SafetyLimits(geocage_margin_m=0.3, geocage_lookahead_s=0.5))
    assert m.guard_setpoint((2.9, 1.0), (0.5, 0.0))  # 3.15 < 3.3
    assert not m.guard_setpoint((3.2, 1.0), (0.5, 0.0))  # 3.45 > 3.3
    assert m.assess(1.0, 0.01, 0.1, 0.0, (3.4, 1.0, 1.0)).action == Action.LAND
    assert m.failsafes[-1]["kind"] == "geocage"


def test_leaving_offboard_lands() -> None:
    m = airborne()
    assert m.assess(1.0, 0.01, 0.1, 0.0, (1, 1, 1), offboard=False).action == Action.LAND


def test_signing_keys_and_mode_decoding() -> None:
    import hashlib

    from onboard.ardupilot_dialect import ArduPilotDialect
    from onboard.mavlink_backend import signing_key_bytes
    from onboard.px4_dialect import Px4Dialect

    px4_mode_name, ardupilot_mode_name = Px4Dialect().mode_name, ArduPilotDialect().mode_name

    assert signing_key_bytes("ab" * 32) == bytes.fromhex("ab" * 32)
    assert signing_key_bytes("my passphrase") == hashlib.sha256(b"my passphrase").digest()
    assert signing_key_bytes(b"\x01" * 32) == b"\x01" * 32
    with pytest.raises(ValueError, match="32 bytes"):
        signing_key_bytes(b"short")
    assert px4_mode_name(6 << 16) == "OFFBOARD"
    assert px4_mode_name((4 << 16) | (3 << 24)) == "AUTO.LOITER"
    assert px4_mode_name((4 << 16) | (6 << 24)) == "AUTO.LAND"
    assert px4_mode_name(9 << 16).startswith("PX4(")
    assert ardupilot_mode_name(4) == "GUIDED" and ardupilot_mode_name(9) == "LAND"
