"""One conformance test over every flight backend (Crazyswarm2 style): the same sequence of
:class:`onboard.backend.FlightBackend` verbs, the same observable contract, whatever is
behind it — the :class:`~onboard.null_backend.NullBackend` (fast lane), pymavlink on the
PX4 and ArduPilot SITL, MAVSDK on the PX4 SITL (slow: they start the SITL).

The contract, from the interface's docstrings: after ``take_off`` the vehicle is armed near
the requested height; offboard control, entered once setpoints stream, is confirmed from
telemetry (whether a firmware refuses it earlier is the firmware's business: ArduPilot
enters GUIDED disarmed, PX4 OFFBOARD too once it has a setpoint); velocity setpoints
move the vehicle in NED; ``land`` returns with the vehicle on the ground and disarmed (or
disarmable); the telemetry's heartbeat time advances while the link is up."""

from __future__ import annotations

import contextlib
import math
import time
from collections.abc import Iterator
from typing import Any

import pytest

from onboard.backend import BackendError
from onboard.mocap_forwarder import MocapForwarder
from onboard.null_backend import NullBackend
from rhtl.clock import WallClock

ALT_M = 1.0


@contextlib.contextmanager
def null_rig() -> Iterator[tuple[Any, Any, Any]]:
    clock = WallClock()
    b = NullBackend(clock)
    yield b, clock, b.poses()


@contextlib.contextmanager
def sitl_rig(kind: str, autopilot: str) -> Iterator[tuple[Any, Any, Any]]:
    from flight_stack import sitl_stack

    with sitl_stack(autopilot) as st:
        if kind == "mavsdk":
            from onboard.mavsdk_backend import MavsdkBackend

            b: Any = MavsdkBackend(st.handle.mavlink_client_url, st.clock)
        else:
            from onboard.mavlink_backend import MavlinkBackend

            b = MavlinkBackend(st.handle.mavlink_client_url, st.clock)
        b.connect()
        forwarder = MocapForwarder(b, st.poses, st.clock).start()  # the estimator needs vision
        try:
            yield b, st.clock, st.poses
        finally:
            forwarder.stop()
            b.close()


RIGS = [
    pytest.param(null_rig, id="null"),
    pytest.param(lambda: sitl_rig("pymavlink", "px4"), id="pymavlink-px4", marks=pytest.mark.slow),
    pytest.param(
        lambda: sitl_rig("pymavlink", "ardupilot"), id="pymavlink-ardupilot", marks=pytest.mark.slow
    ),
    pytest.param(lambda: sitl_rig("mavsdk", "px4"), id="mavsdk-px4", marks=pytest.mark.slow),
]


def _stream(b: Any, clock: Any, vel_ned: tuple[float, float, float], seconds: float) -> None:
    end = clock.now_s() + seconds
    while clock.now_s() < end:
        b.set_velocity(vel_ned, 0.0)
        clock.sleep(0.02)


@pytest.mark.parametrize("make_rig", RIGS)
def test_every_backend_keeps_the_same_contract(make_rig: Any) -> None:
    with make_rig() as (b, clock, poses):
        b.connect()
        tel = b.wait_ready(timeout_s=30.0)
        assert tel.connected and not tel.armed
        b.arm()
        assert b.telemetry().armed
        b.take_off(ALT_M)
        z0 = poses.latest().pos_enu_m
        assert abs(z0[2] - ALT_M) < 0.3, z0
        _stream(b, clock, (0.0, 0.0, 0.0), 0.5)  # PX4: setpoints before OFFBOARD
        b.start_offboard()
        assert b.telemetry().offboard
        hb0 = b.telemetry().last_heartbeat_s
        _stream(b, clock, (0.3, 0.0, 0.0), 2.0)  # north at 0.3 m/s for 2 s
        p1 = poses.latest().pos_enu_m
        moved_north = p1[1] - z0[1]
        assert 0.2 < moved_north < 1.0, (z0, p1)  # ENU y is north
        assert abs(p1[0] - z0[0]) < 0.2
        hb1 = b.telemetry().last_heartbeat_s
        assert hb0 is not None and hb1 is not None and hb1 > hb0
        b.land()
        deadline = time.monotonic() + 30
        while b.telemetry().armed and time.monotonic() < deadline:
            with contextlib.suppress(BackendError):
                b.disarm()
            clock.sleep(0.2)
        tel = b.telemetry()
        assert not tel.armed
        assert poses.latest().pos_enu_m[2] < 0.15
        assert math.isfinite(tel.t_s)
