"""The SITL over real UDP with plain pymavlink, outdoors (a GNSS fix): PX4-flavour take-off,
offboard square, landing, offboard rules (refusal without set points; loss after
COM_OF_LOSS_T → what COM_OBL_RC_ACT says: by default, without RC, Return)."""

from __future__ import annotations

import math

import pytest
from sitl_mav_client import LAND, LOITER, OFFBOARD, OUTDOOR_PX4, RTL, MavClient, SetpointStreamer

SPEED = 5.0
WALL = 1.0 / SPEED  # wall seconds per simulated second (for timeouts)


@pytest.fixture
def client(sitl):
    c = MavClient(sitl.pymavlink_url)
    c.heartbeat(10.0)
    c.wait(lambda: c.local_position() is not None, 5.0, "LOCAL_POSITION_NED")
    yield c
    c.close()


def _take_off(c: MavClient) -> None:
    assert c.command(400, 1) == 0  # ARM: ACCEPTED
    assert (
        c.command(22, 0, 0, 0, math.nan, math.nan, math.nan, math.nan) == 0
    )  # TAKEOFF to MIS_TAKEOFF_ALT
    c.wait(lambda: c.altitude_m() > 1.1, 20 * WALL + 5, "take-off to 1.2 m")
    c.wait(lambda: c.px4_mode == LOITER, 10 * WALL + 3, "AUTO.LOITER after take-off")


@pytest.mark.parametrize("sitl", [{"speed": SPEED, "extra_args": OUTDOOR_PX4}], indirect=True)
def test_heartbeat_is_px4_quadrotor_in_loiter(sitl, client):
    hb = client.latest["HEARTBEAT"]
    assert (hb.type, hb.autopilot) == (2, 12)  # MAV_TYPE_QUADROTOR, MAV_AUTOPILOT_PX4
    assert hb.custom_mode == (4 << 16) | (3 << 24)  # AUTO.LOITER
    assert hb.get_srcSystem() == 1 and hb.get_srcComponent() == 1
    assert not client.armed


@pytest.mark.parametrize("sitl", [{"speed": SPEED, "extra_args": OUTDOOR_PX4}], indirect=True)
def test_takeoff_offboard_square_and_land(sitl, client):
    _take_off(client)
    start = client.local_position()
    assert abs(start.z + 1.2) < 0.1
    sp = SetpointStreamer(client, rate_hz=20.0 * SPEED).start()
    try:
        client.wait(lambda: sp.sent >= 5, 5.0, "set points streaming")
        assert client.set_mode_px4(OFFBOARD) == 0
        client.wait(lambda: client.px4_mode == OFFBOARD, 3 * WALL + 2, "OFFBOARD in heartbeat")
        corners = []
        for vn, ve in ((1.0, 0.0), (0.0, 1.0), (-1.0, 0.0), (0.0, -1.0)):
            sp.set(vn, ve, 0.0)
            t_end = client.sim_time_s + 2.0
            client.wait_sim_time(t_end, 2.0 * WALL + 5)
            sp.set(0.0, 0.0, 0.0)
            client.wait_sim_time(client.sim_time_s + 1.0, 1.0 * WALL + 5)
            lp = client.local_position()
            corners.append((lp.x, lp.y, lp.z))
    finally:
        sp.stop()
    # each leg is ~2 m (1 m/s for 2 s); the square closes and the altitude is held
    (n1, e1, _), (n2, e2, _), (n3, _e3, _), (n4, e4, _) = corners
    assert n1 - start.x == pytest.approx(2.0, abs=0.35)
    assert e2 - e1 == pytest.approx(2.0, abs=0.35)
    assert n3 - n2 == pytest.approx(-2.0, abs=0.35)
    assert math.hypot(n4 - start.x, e4 - start.y) < 0.4
    assert all(abs(z + 1.2) < 0.15 for _, _, z in corners), corners
    assert client.command(21) == 0  # NAV_LAND
    client.wait(lambda: client.px4_mode == LAND, 3 * WALL + 2, "AUTO.LAND")
    client.wait(lambda: not client.armed, 15 * WALL + 5, "auto-disarm after landing")
    assert client.altitude_m() < 0.05
    truth = sitl.truth()
    assert truth["on_ground"] and not truth["armed"]


@pytest.mark.parametrize("sitl", [{"speed": SPEED, "extra_args": OUTDOOR_PX4}], indirect=True)
def test_offboard_refused_without_setpoints(sitl, client):
    _take_off(client)
    assert client.set_mode_px4(OFFBOARD) == 1  # MAV_RESULT_TEMPORARILY_REJECTED
    assert client.px4_mode == LOITER


@pytest.mark.parametrize(
    ("sitl", "mode", "moving"),
    [
        # the firmware's default: Position mode, which needs RC -> NAV_RCL_ACT = Return
        ({"speed": SPEED, "extra_args": OUTDOOR_PX4}, RTL, True),
        (
            {"speed": SPEED, "extra_args": [*OUTDOOR_PX4, "--param", "COM_OBL_RC_ACT=5"]},
            LOITER,
            False,
        ),
    ],
    indirect=["sitl"],
)
def test_offboard_loss_after_one_second_does_com_obl_rc_act(sitl, client, mode, moving):
    _take_off(client)
    sp = SetpointStreamer(client, rate_hz=20.0 * SPEED).start()
    client.wait(lambda: sp.sent >= 5, 5.0, "set points streaming")
    assert client.set_mode_px4(OFFBOARD) == 0
    sp.set(0.5, 0.0, 0.0)
    client.wait_sim_time(client.sim_time_s + 1.0, 1.0 * WALL + 5)
    sp.stop()
    t_last = client.sim_time_s
    n = len(client.texts)
    client.wait(
        lambda: any("failsafe" in t.lower() for _, t in client.texts[n:]),
        3 * WALL + 5,
        "failsafe text",
    )
    t_fail = next(t for t, txt in client.texts[n:] if "failsafe" in txt.lower())
    # COM_OF_LOSS_T = 1.0 s of simulated time (telemetry resolution ~33 ms at 30 Hz)
    assert 0.85 <= t_fail - t_last <= 1.25, (t_last, t_fail)
    client.wait(lambda: client.px4_mode == mode, 2 * WALL + 2, f"mode {mode} after the loss")
    client.wait_sim_time(client.sim_time_s + 2.0, 2 * WALL + 5)
    lp = client.local_position()
    if moving:  # Return climbs towards RTL_RETURN_ALT (60 m): through any lab ceiling
        assert -lp.z > 3.0, lp
    else:  # Hold: the vehicle brakes and stays put
        assert math.hypot(lp.vx, lp.vy) < 0.1 and abs(lp.z + 1.2) < 0.2
