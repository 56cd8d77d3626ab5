"""The SITL with MAVSDK 4.x (native ``mavsdk.asyncio``): connect, health, arm, take off, fly
a square with offboard velocity set points, land and disarm — over real UDP, outdoors (a
GNSS fix: MAVSDK's own health checks want a global position and a home)."""

from __future__ import annotations

import asyncio
import math
import time

import pytest
from mavsdk.asyncio import ComponentType, Configuration, Mavsdk  # a required dependency: no skip
from mavsdk.asyncio.plugins.action import ActionAsync
from mavsdk.asyncio.plugins.offboard import OffboardAsync, VelocityNedYaw
from mavsdk.asyncio.plugins.telemetry import TelemetryAsync
from mavsdk.plugins.telemetry import FlightMode

SPEED = 4.0


async def _until(check, timeout_s: float, what: str):
    deadline = time.monotonic() + timeout_s
    while True:
        value = await check()
        if value:
            return value
        if time.monotonic() > deadline:
            raise TimeoutError(f"timed out after {timeout_s} s waiting for {what}")
        await asyncio.sleep(0.02)


async def _fly_square(url: str) -> dict:
    cfg = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
    async with Mavsdk(cfg) as sdk:
        await sdk.add_any_connection(url)
        system = await sdk.first_autopilot(timeout_s=10.0)
        assert system is not None, "no autopilot discovered"
        action, offboard, telemetry = (
            ActionAsync(system),
            OffboardAsync(system),
            TelemetryAsync(system),
        )

        async def healthy():
            h = await telemetry.health()
            return h.is_local_position_ok and h.is_home_position_ok and h.is_armable

        await _until(healthy, 10.0, "health")
        await action.set_takeoff_altitude(1.0)
        assert await action.get_takeoff_altitude() == pytest.approx(1.0)
        await action.arm()
        await action.takeoff()

        async def at_altitude():
            return (await telemetry.position()).relative_altitude_m > 0.95

        await _until(at_altitude, 10.0, "take-off altitude")
        assert await telemetry.in_air()

        async def pv():
            return await telemetry.position_velocity_ned()

        start = (await pv()).position
        await offboard.set_velocity_ned(VelocityNedYaw(0.0, 0.0, 0.0, 90.0))
        await offboard.start()

        async def offboard_mode():
            return FlightMode(int(await telemetry.flight_mode())) is FlightMode.OFFBOARD

        await _until(offboard_mode, 5.0, "OFFBOARD in telemetry")
        corners = []
        targets = ((1.5, 0.0), (1.5, 1.5), (0.0, 1.5), (0.0, 0.0))
        for tn, te in targets:
            # a proportional velocity towards the corner, 0.8 m/s at most, until within 10 cm
            async def reached(tn=tn, te=te):
                p = (await pv()).position
                dn, de = start.north_m + tn - p.north_m, start.east_m + te - p.east_m
                d = math.hypot(dn, de)
                if d < 0.1:
                    return p
                k = min(0.8, 1.5 * d) / d
                await offboard.set_velocity_ned(VelocityNedYaw(k * dn, k * de, 0.0, 90.0))
                return None

            corners.append(await _until(reached, 30.0 / SPEED + 5.0, f"corner {tn, te}"))
        await offboard.set_velocity_ned(VelocityNedYaw(0.0, 0.0, 0.0, 90.0))
        await offboard.stop()
        await action.land()

        async def disarmed():
            return not await telemetry.armed()

        await _until(disarmed, 20.0 / SPEED + 10.0, "disarm after landing")
        end = (await pv()).position
        return {"start": start, "corners": corners, "end": end, "in_air": await telemetry.in_air()}


@pytest.mark.parametrize("sitl", [{"speed": SPEED, "extra_args": ["--gps"]}], indirect=True)
def test_mavsdk_arm_takeoff_offboard_square_land(sitl):
    result = asyncio.run(asyncio.wait_for(_fly_square(sitl.mavlink_client_url), 90.0))
    start = result["start"]
    assert abs(start.down_m + 1.0) < 0.1
    for c in result["corners"]:
        assert abs(c.down_m - start.down_m) < 0.15  # height held while flying the square
    assert not result["in_air"]
    assert abs(result["end"].down_m) < 0.05  # on the floor (EKF origin = start point)
    truth = sitl.truth()
    assert truth["on_ground"] and not truth["armed"]
    # mocap/ENU truth agrees with MAVLink NED: the square ended where it started (east, north)
    assert (
        math.hypot(
            truth["pos_enu_m"][0] - truth["start_enu_m"][0],
            truth["pos_enu_m"][1] - truth["start_enu_m"][1],
        )
        < 0.3
    )
