"""MAVLink protocol details over real UDP, outdoors (a GNSS fix): ACK for every command
(UNSUPPORTED too), REQUEST_MESSAGE, SET_MESSAGE_INTERVAL, TIMESYNC, PARAM, geodetic
telemetry, signing, and the ArduPilot flavour (GUIDED + GUID_TIMEOUT). The indoor,
mocap-only rules are in test_sitl_strict.py."""

from __future__ import annotations

import hashlib
import math
import time

import pytest
from sitl_mav_client import LOITER, OUTDOOR_ARDUPILOT, OUTDOOR_PX4, MavClient, SetpointStreamer

SPEED = 5.0
WALL = 1.0 / SPEED


def _client(handle, **kw) -> MavClient:
    c = MavClient(handle.pymavlink_url, **kw)
    c.heartbeat(10.0)
    c.ready_outdoors()
    return c


@pytest.fixture
def client(sitl):
    c = _client(sitl)
    yield c
    c.close()


@pytest.mark.parametrize("sitl", [{"speed": SPEED, "extra_args": OUTDOOR_PX4}], indirect=True)
def test_every_command_is_acknowledged(sitl, client):
    assert client.command(183, 1, 1500) == 3  # DO_SET_SERVO: MAV_RESULT_UNSUPPORTED
    assert client.command(512, 148) == 0  # REQUEST_MESSAGE AUTOPILOT_VERSION: ACCEPTED
    av = client.wait(lambda: client.latest.get("AUTOPILOT_VERSION"), 3.0, "AUTOPILOT_VERSION")
    assert (
        av.capabilities & 8192 and av.capabilities & 128
    )  # MAVLINK2, SET_POSITION_TARGET_LOCAL_NED
    assert (
        client.command(512, 9999) == 2
    )  # no such message: DENIED (handle_request_message_command)
    assert client.command(400, 0) == 0  # disarm while disarmed: accepted, nothing to do
    assert client.command(176, 1, 4, 4) == 3  # AUTO.MISSION is not emulated: UNSUPPORTED
    # while disarmed every mode change is accepted (UserModeIntention::change), take-off too
    assert client.command(22, 0, 0, 0, math.nan, math.nan, math.nan, math.nan) == 0
    client.wait(lambda: client.px4_mode == (4, 2), 3.0, "AUTO.TAKEOFF")
    assert not client.armed and not sitl.truth()["armed"]
    assert client.command(176, 1, 4, 3) == 0  # back to Hold
    # COMMAND_INT is answered too
    n = len(client.acks)
    client.conn.mav.command_int_send(1, 1, 0, 512, 0, 0, 242, 0, 0, 0, 0, 0, 0)
    ack = client.wait(
        lambda: next((a for a in client.acks[n:] if a.command == 512), None),
        3.0,
        "ACK to COMMAND_INT",
    )
    assert ack.result == 0
    client.wait(lambda: client.latest.get("HOME_POSITION"), 3.0, "HOME_POSITION")
    client.conn.mav.mission_request_list_send(1, 1)
    mc = client.wait(lambda: client.latest.get("MISSION_COUNT"), 3.0, "MISSION_COUNT")
    assert mc.count == 0


@pytest.mark.parametrize("sitl", [{"speed": SPEED, "extra_args": OUTDOOR_PX4}], indirect=True)
def test_set_message_interval_and_timesync(sitl, client):
    counts = {"n": 0}
    t_first = client.sim_time_s
    assert client.command(511, 30, 10_000) == 0  # ATTITUDE at 100 Hz
    client.wait_sim_time(client.sim_time_s + 0.2, 2.0)
    t0 = client.latest["ATTITUDE"].time_boot_ms
    seen = set()

    def collect():
        a = client.latest["ATTITUDE"]
        seen.add(a.time_boot_ms)
        counts["n"] = len(seen)
        return a.time_boot_ms - t0 >= 2000

    client.wait(collect, 2.0 * WALL + 5.0, "2 s of ATTITUDE")
    # sampled from the reader's latest value: at least ~60 % of 200 must have been seen at 100 Hz
    assert counts["n"] > 100, counts
    assert client.command(511, 30, -1) == 0  # disable
    client.wait_sim_time(client.sim_time_s + 0.3, 3.0)
    last = client.latest["ATTITUDE"].time_boot_ms
    client.wait_sim_time(client.sim_time_s + 1.0, 3.0)
    assert client.latest["ATTITUDE"].time_boot_ms == last
    assert t_first >= 0
    # TIMESYNC: the SITL answers with its (simulated) time in ns
    client.conn.mav.timesync_send(0, 123456789)
    ts = client.wait(
        lambda: (m := client.latest.get("TIMESYNC")) and m.ts1 == 123456789 and m,
        3.0,
        "TIMESYNC reply",
    )
    assert abs(ts.tc1 / 1e9 - client.sim_time_s) < 0.5


@pytest.mark.parametrize("sitl", [{"speed": SPEED, "extra_args": OUTDOOR_PX4}], indirect=True)
def test_params_and_takeoff_altitude(sitl, client):
    client.conn.mav.param_request_list_send(1, 1)
    pv = client.wait(lambda: client.latest.get("PARAM_VALUE"), 3.0, "PARAM_VALUE")
    assert pv.param_count >= 5
    client.conn.mav.param_set_send(1, 1, b"MIS_TAKEOFF_ALT", 2.0, 9)
    client.wait(
        lambda: (
            (m := client.latest.get("PARAM_VALUE"))
            and m.param_id == "MIS_TAKEOFF_ALT"
            and m.param_value == 2.0
        ),
        3.0,
        "MIS_TAKEOFF_ALT echo",
    )
    assert client.command(400, 1) == 0
    assert client.command(22, 0, 0, 0, math.nan, math.nan, math.nan, math.nan) == 0
    client.wait(lambda: client.altitude_m() > 1.9, 10 * WALL + 5, "2 m take-off")
    client.wait(lambda: client.px4_mode == LOITER, 5 * WALL + 3, "LOITER")
    assert client.altitude_m() == pytest.approx(2.0, abs=0.1)
    gp = client.latest["GLOBAL_POSITION_INT"]
    assert gp.lat == pytest.approx(42.3505e7, abs=20) and gp.lon == pytest.approx(
        -71.1054e7, abs=20
    )
    assert gp.relative_alt == pytest.approx(2000, abs=100)
    assert gp.alt == pytest.approx(12000, abs=100)  # origin 10 m AMSL
    assert client.command(21) == 0


@pytest.mark.parametrize("sitl", [{"speed": SPEED, "extra_args": OUTDOOR_PX4}], indirect=True)
def test_px4_takeoff_altitude_is_amsl_and_at_least_mis_takeoff_alt(sitl, client):
    home = client.wait(lambda: client.latest.get("HOME_POSITION"), 5.0, "HOME_POSITION")
    home_amsl_m = home.altitude / 1000.0  # 10 m: the floor of the lab
    assert client.command(400, 1) == 0
    # below home + MIS_TAKEOFF_ALT (1.2 m): raised to it (Takeoff::set_takeoff_position)
    n = len(client.texts)
    assert client.command(22, 0, 0, 0, math.nan, math.nan, math.nan, home_amsl_m + 0.5) == 0
    client.wait(
        lambda: client.px4_mode == LOITER and client.altitude_m() > 1.1, 10 * WALL + 5, "1.2 m"
    )
    assert client.altitude_m() == pytest.approx(1.2, abs=0.08)
    assert any("minimum takeoff altitude" in t for _, t in client.texts[n:])


@pytest.mark.parametrize(
    "sitl",
    [{"speed": SPEED, "extra_args": [*OUTDOOR_PX4, "--signing-key", "rhtl-test-key"]}],
    indirect=True,
)
def test_signing_refuses_unsigned_arm(sitl):
    key = hashlib.sha256(b"rhtl-test-key").digest()
    unsigned = _client(sitl)  # heartbeats are accepted unsigned, telemetry flows
    try:
        with pytest.raises(TimeoutError):
            unsigned.command(400, 1, timeout_s=1.5)
        assert not unsigned.armed
        assert sitl.control({"op": "stats"})["rejected_unsigned"] >= 1
        assert (
            unsigned.latest["HEARTBEAT"].get_header().incompat_flags & 1
        )  # the vehicle signs what it sends
    finally:
        unsigned.close()
    signed = _client(sitl, signing_key=key)
    try:
        assert signed.command(400, 1) == 0
        signed.wait(lambda: signed.armed, 3.0, "armed")
        assert sitl.truth()["armed"]
    finally:
        signed.close()


MODE_GUIDED, MODE_LAND = 4, 9


@pytest.mark.parametrize(
    "sitl",
    [{"speed": SPEED, "autopilot": "ardupilot", "extra_args": OUTDOOR_ARDUPILOT}],
    indirect=True,
)
def test_ardupilot_guided_velocity_and_guid_timeout(sitl):
    c = _client(sitl, dialect="ardupilotmega")
    try:
        assert "LOCAL_POSITION_NED" not in c.latest  # SRn_* = 0: nothing but heartbeats
        c.conn.mav.request_data_stream_send(1, 1, 0, 20, 1)  # all groups at 20 Hz, as MAVProxy
        c.wait(lambda: c.local_position() is not None, 3.0, "LOCAL_POSITION_NED once asked for")
        hb = c.latest["HEARTBEAT"]
        assert hb.autopilot == 3 and hb.custom_mode == 0  # ARDUPILOTMEGA, STABILIZE
        assert c.command(400, 1) == 0
        assert c.command(22, 0, 0, 0, 0, 0, 0, 1.0) == 4  # not in GUIDED: FAILED
        assert c.command(176, 1, MODE_GUIDED) == 0
        c.wait(lambda: c.latest["HEARTBEAT"].custom_mode == MODE_GUIDED, 3 * WALL + 2, "GUIDED")
        assert c.command(22, 0, 0, 0, 0, 0, 0, 1.0) == 0  # param7: metres above home
        c.wait(lambda: c.altitude_m() > 0.95, 10 * WALL + 5, "take-off")
        # BODY_NED (8): forward = the heading, east at start (ENU yaw 0)
        t_cmd = c.sim_time_s
        c.velocity_ned(0.8, 0.0, 0.0, frame=8)
        c.wait(lambda: c.local_position().vy > 0.6, 3 * WALL + 3, "moving east")
        # no more set points: ArduPilot keeps the last velocity for GUID_TIMEOUT (3 s), then stops
        c.wait_sim_time(t_cmd + 2.7, 3 * WALL + 3)
        assert c.local_position().vy > 0.6
        n = len(c.texts)
        c.wait(lambda: any("timed out" in t for _, t in c.texts[n:]), 3 * WALL + 3, "GUID_TIMEOUT")
        t_stop = next(t for t, txt in c.texts[n:] if "timed out" in txt)
        # sim time known to the client to one LOCAL_POSITION_NED period (20 Hz) at each end
        assert 2.9 <= t_stop - t_cmd <= 3.25
        c.wait(lambda: abs(c.local_position().vy) < 0.05, 5 * WALL + 3, "stopped")
        assert c.latest["HEARTBEAT"].custom_mode == MODE_GUIDED  # still GUIDED
        assert c.command(176, 1, MODE_LAND) == 0
        c.wait(lambda: not c.armed, 20 * WALL + 5, "LAND disarms")
    finally:
        c.close()


@pytest.mark.parametrize("sitl", [{"speed": SPEED, "extra_args": OUTDOOR_PX4}], indirect=True)
def test_px4_velocity_setpoints_outside_offboard_are_ignored(sitl, client):
    assert client.command(400, 1) == 0
    assert client.command(22, 0, 0, 0, math.nan, math.nan, math.nan, math.nan) == 0
    client.wait(
        lambda: client.px4_mode == LOITER and client.altitude_m() > 1.1, 10 * WALL + 5, "hover"
    )
    sp = SetpointStreamer(client, rate_hz=20 * SPEED).start()
    sp.set(1.0, 0.0, 0.0)
    try:
        client.wait_sim_time(client.sim_time_s + 1.5, 1.5 * WALL + 3)
        lp = client.local_position()
        assert math.hypot(lp.vx, lp.vy) < 0.05 and abs(lp.x) < 0.05  # proof of life only
    finally:
        sp.stop()


@pytest.mark.parametrize(
    "sitl",
    [{"speed": SPEED, "extra_args": [*OUTDOOR_PX4, "--mavlink-latency-in-ms", "300"]}],
    indirect=True,
)
def test_mavlink_fault_injection(sitl, client):
    # 300 ms (simulated) added towards the vehicle: the ACK comes ~0.3 s of sim time later
    client.wait(lambda: client.latest.get("ATTITUDE"), 3.0, "telemetry")
    t_send = client.sim_time_s
    assert client.command(512, 9999, timeout_s=5.0) == 2
    # the client knows sim time only from the latest telemetry stamp, so each end of this
    # interval can lag by up to a telemetry period (ATTITUDE at 50 Hz: 20 ms) plus a physics
    # step; without the injected latency the interval is a few tens of ms
    assert 0.25 <= client.sim_time_s - t_send <= 0.45
    # total loss from the vehicle, set at run time through the control API: telemetry stops
    sitl.set_faults(mavlink_out_loss=1.0, mavlink_in_latency_s=0.0)
    # what was already on the wire has arrived once the SITL has dropped a few messages
    # after it (loopback UDP keeps order; the client's reader is far faster than 50 Hz)
    client.wait(
        lambda: sitl.control({"op": "stats"})["faults"]["mavlink_out_dropped"] >= 5,
        3.0,
        "the SITL to drop its telemetry",
    )
    # the client's reader thread may still be behind on a loaded machine: wait until the
    # last stamp has stood still for 0.2 s (with telemetry flowing it changes every 20 ms,
    # so this wait times out and fails if the loss did not take effect)
    stable_since, last = time.monotonic(), client.latest["ATTITUDE"].time_boot_ms
    give_up = time.monotonic() + 3.0
    while time.monotonic() - stable_since < 0.2:
        assert time.monotonic() < give_up, "telemetry did not stop"
        time.sleep(0.02)
        now_ms = client.latest["ATTITUDE"].time_boot_ms
        if now_ms != last:
            stable_since, last = time.monotonic(), now_ms
    last = last / 1000.0
    deadline = time.monotonic() + 1.0 * WALL + 0.5
    while time.monotonic() < deadline:
        assert client.latest["ATTITUDE"].time_boot_ms / 1000.0 == last
        time.sleep(0.02)
    assert sitl.control({"op": "stats"})["faults"]["mavlink_out_dropped"] > 10
    sitl.set_faults(mavlink_out_loss=0.0)
    client.wait_sim_time(last + 1.0, 3.0)  # telemetry resumes


@pytest.mark.slow
def test_udpin_link_and_gcs_link():
    """``--mavlink udpin:`` (the SITL binds, the client sends first) and a second GCS link
    that also gets telemetry and is obeyed."""
    from tests_paths import PAPER_MISSION

    from sitl.testing import free_udp_port, start_sitl

    port = free_udp_port()
    with start_sitl(
        PAPER_MISSION,
        speed=SPEED,
        gcs=True,
        extra_args=[*OUTDOOR_PX4, "--mavlink", f"udpin:127.0.0.1:{port}"],
    ) as h:
        assert h.ready["mavlink"] == f"udpin:127.0.0.1:{port}"
        api = MavClient(f"udpout:127.0.0.1:{port}")
        gcs = MavClient(f"udpin:127.0.0.1:{h.gcs_port}")
        try:
            # a udpout client must speak first so the vehicle learns where to answer
            api.conn.mav.heartbeat_send(6, 8, 0, 0, 0)
            api.heartbeat(10.0)
            gcs.heartbeat(10.0)
            gcs.ready_outdoors()
            assert gcs.command(400, 1) == 0  # armed from the GCS link
            api.wait(lambda: api.armed, 3.0, "armed seen on the API link")
            assert api.command(400, 0) == 0
            gcs.wait(lambda: not gcs.armed, 3.0, "disarmed seen on the GCS link")
        finally:
            api.close()
            gcs.close()
