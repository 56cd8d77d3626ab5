"""The strict SITL indoors, driven by a plain pymavlink client: the firmware rules issue 11
lists, each checked against what the firmware source says (the rule's function is named in
sitl/px4_dialect.py and sitl/ardupilot_dialect.py; the numbers here are the firmware's).

* PX4 with its defaults fuses no vision, reports a GNSS receiver without a fix and a
  disturbed compass, sends no LOCAL_POSITION_NED while it has none, and cannot arm in Hold.
* PX4's receiver routes ODOMETRY by estimator_type (MOCAP is ignored) and frame; an FRD pose
  never gives a global position; without an EKF origin there is none either.
* ArduPilot streams nothing unasked, ignores vision until VISO_TYPE is active (a reboot),
  drops ODOMETRY that is not LOCAL_FRD/BODY_FRD, cannot take off without an origin, sets
  home by itself after it, and stops on a set point in an unsupported frame.
* Failsafes as their parameters set them: PX4 NAV_DLL_ACT, ArduPilot FS_GCS_ENABLE with
  SYSID_MYGCS.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys

import pytest
from sitl_mav_client import LOITER, OUTDOOR_ARDUPILOT, OUTDOOR_PX4, MavClient, VisionSender, px4_int
from tests_paths import PAPER_MISSION, PX4_LAB_PARAMS

from sitl.testing import free_tcp_port

pytestmark = [pytest.mark.slow, pytest.mark.timeout(120)]
SPEED = 5.0
WALL = 1.0 / SPEED
ODOM_FRD, ODOM_NED, BODY_FRD = 20, 1, 12
GPS, MAG, GEOFENCE, VISION = 32, 4, 1 << 20, 128
ORIGIN = (423505000, -711054000, 10000)  # lat, lon (1e-7 deg), alt (mm)


def _client(handle, dialect: str = "common") -> MavClient:
    """A client once the filter has aligned (ATTITUDE is sent from then on; ArduPilot only
    once asked for: every stream group at 10 Hz, as MAVProxy asks)."""
    c = MavClient(handle.pymavlink_url, dialect=dialect)
    c.heartbeat(10.0)
    if dialect == "ardupilotmega":
        c.conn.mav.request_data_stream_send(1, 1, 0, 10, 1)
    c.wait(lambda: c.latest.get("ATTITUDE"), 10.0, "ATTITUDE (an aligned filter)")
    return c


def _flags(c: MavClient, kind: str = "ESTIMATOR_STATUS") -> int:
    return int(c.wait(lambda: c.latest.get(kind), 5.0, kind).flags)


def _origin(c: MavClient) -> None:
    c.conn.mav.set_gps_global_origin_send(1, *ORIGIN)


@pytest.mark.parametrize("sitl", [{"speed": SPEED}], indirect=True)
def test_px4_with_its_defaults_indoors(sitl):
    c = _client(sitl)
    vision = VisionSender(c, sitl.zenoh_endpoint)  # proper VISION odometry, but EKF2_EV_CTRL = 0
    try:
        c.wait_sim_time(c.sim_time_s + 1.0, 5.0)
        assert vision.sent > 5
        flags = _flags(c)
        assert flags & 1 and not flags & 8 and flags & 128  # attitude, no position, const-pos
        assert "LOCAL_POSITION_NED" not in c.latest  # LOCAL_POSITION_NED.hpp: only when valid
        st = c.wait(lambda: c.latest.get("SYS_STATUS"), 3.0, "SYS_STATUS")
        present, enabled, health = (st.onboard_control_sensors_present,
                                    st.onboard_control_sensors_enabled, st.onboard_control_sensors_health)  # fmt: skip
        assert present & GPS and enabled & GPS and not health & GPS  # a receiver without a fix
        assert present & MAG and not health & MAG  # a disturbed compass
        assert not present & GEOFENCE  # no fence, no "fence breach"
        gps = c.wait(lambda: c.latest.get("GPS_RAW_INT"), 3.0, "GPS_RAW_INT")
        assert gps.fix_type == 1 and gps.satellites_visible == 0
        n = len(c.texts)
        assert c.command(400, 1) == 1  # TEMPORARILY_REJECTED
        c.wait_text("No valid global position estimate", n)
        _origin(c)  # an origin alone gives no global position without a local one
        c.wait(lambda: c.latest.get("GPS_GLOBAL_ORIGIN"), 3.0, "GPS_GLOBAL_ORIGIN echo")
        c.wait_sim_time(c.sim_time_s + 1.0, 5.0)
        assert "GLOBAL_POSITION_INT" not in c.latest and "HOME_POSITION" not in c.latest
        assert sitl.truth()["estimator"]["vision_fused"] == 0
    finally:
        vision.close()
        c.close()


@pytest.mark.parametrize(
    "sitl",
    [{"speed": SPEED, "extra_args": ["--params", str(PX4_LAB_PARAMS)]}],
    indirect=True,
)
def test_px4_vision_routing_frames_and_origin(sitl):
    c = _client(sitl)
    vision = VisionSender(c, sitl.zenoh_endpoint, estimator_type=6)  # MAV_ESTIMATOR_TYPE_MOCAP
    try:
        c.wait_sim_time(c.sim_time_s + 1.0, 5.0)
        assert vision.sent > 5 and sitl.truth()["estimator"]["vision_fused"] == 0
        assert not _flags(c) & 8  # vehicle_mocap_odometry: EKF2 never sees it
        n = len(c.texts)
        vision.configure(estimator_type=4)  # GPS: refused by the receiver
        c.wait(
            lambda: any("estimator_type 4 unsupported" in t for t in c.texts_since(n)),
            3.0,
            "refusal",
        )
        # an FRD pose with vision yaw: a local position, but the heading is not north-aligned
        vision.configure(estimator_type=2, frame_id=ODOM_FRD)
        c.wait(lambda: c.local_position() is not None, 5.0, "LOCAL_POSITION_NED")
        _origin(c)
        c.wait(lambda: c.latest.get("GPS_GLOBAL_ORIGIN"), 3.0, "GPS_GLOBAL_ORIGIN echo")
        c.wait_sim_time(c.sim_time_s + 1.0, 5.0)
        assert not _flags(c) & 16 and "GLOBAL_POSITION_INT" not in c.latest
        assert c.command(400, 1) == 1  # Hold cannot run: no global position
        # reboot (origin gone), then a NED pose: aligned, origin, home, global position, arm
        vision.configure(frame_id=ODOM_NED)  # before: the first pose after the boot counts
        assert c.command(246, 1) == 0
        c.wait(lambda: sitl.truth()["boots"] == 1, 10.0, "the reboot")
        for kind in ("ESTIMATOR_STATUS", "LOCAL_POSITION_NED", "GPS_GLOBAL_ORIGIN"):
            c.latest.pop(kind, None)
        c.wait(lambda: _flags(c) & 8, 5.0 * WALL + 5, "a local position after the reboot")
        assert sitl.truth()["estimator"]["origin"] is None
        _origin(c)
        home = c.wait(lambda: c.latest.get("HOME_POSITION"), 5.0, "home set by itself")
        assert (home.latitude, home.longitude) == pytest.approx(ORIGIN[:2], abs=1000)  # ~10 m
        c.wait(lambda: c.latest.get("GLOBAL_POSITION_INT"), 3.0, "a global position")
        assert c.command(400, 1) == 0
        c.wait(lambda: c.armed, 3.0, "armed in Hold")
        assert c.px4_mode == LOITER
        assert c.command(400, 0) == 0
    finally:
        vision.close()
        c.close()


@pytest.mark.parametrize("sitl", [{"speed": SPEED, "autopilot": "ardupilot"}], indirect=True)
def test_ardupilot_vision_needs_viso_type_after_a_reboot_and_frd_frames(sitl):
    c = MavClient(sitl.pymavlink_url, dialect="ardupilotmega")
    c.heartbeat(10.0)
    vision = VisionSender(c, sitl.zenoh_endpoint, frame_id=ODOM_FRD, child_frame_id=BODY_FRD)
    try:
        c.wait(lambda: vision.sent > 30, 10.0, "a second of vision")
        assert set(c.latest) <= {"HEARTBEAT", "STATUSTEXT"}  # SRn_* = 0: nothing else
        for name, value in (("EK3_SRC1_POSXY", 6), ("EK3_SRC1_VELXY", 6), ("EK3_SRC1_YAW", 6),
                            ("VISO_TYPE", 1)):  # fmt: skip
            assert c.param_set(name, value).param_value == value
        c.conn.mav.request_data_stream_send(1, 1, 0, 10, 1)  # every group at 10 Hz
        c.wait(lambda: c.latest.get("ATTITUDE"), 5.0, "ATTITUDE once asked for")
        c.wait_sim_time(c.sim_time_s + 1.0, 5.0)
        truth = sitl.truth()
        assert truth["params_pending_reboot"] == ["VISO_TYPE"]
        assert truth["estimator"]["vision_fused"] == 0  # AP_VisualOdom does not exist yet
        assert c.command(246, 1) == 0
        c.wait(lambda: sitl.truth()["boots"] == 1, 10.0, "the reboot")
        c.latest.pop("EKF_STATUS_REPORT", None)
        c.conn.mav.request_data_stream_send(1, 1, 0, 10, 1)  # requests do not survive it
        c.wait(lambda: _flags(c, "EKF_STATUS_REPORT") & 8, 5.0, "EKF position from vision")
        # LOCAL_NED odometry is dropped by handle_odometry: the vision goes unhealthy
        vision.configure(frame_id=ODOM_NED)
        c.wait(
            lambda: not c.latest["SYS_STATUS"].onboard_control_sensors_health & VISION,
            5.0,
            "vision unhealthy",
        )
        vision.configure(frame_id=ODOM_FRD)
        c.wait(
            lambda: c.latest["SYS_STATUS"].onboard_control_sensors_health & VISION,
            5.0,
            "vision healthy",
        )
        assert "LOCAL_POSITION_NED" not in c.latest  # needs the origin
        assert c.command(176, 1, 4) == 0  # GUIDED: a relative position is enough
        assert c.command(400, 1) == 0
        assert c.command(22, 0, 0, 0, 0, 0, 0, 1.0) == 4  # FAILED: no origin
        _origin(c)
        c.wait(lambda: c.latest.get("GPS_GLOBAL_ORIGIN"), 3.0, "GPS_GLOBAL_ORIGIN")
        c.wait(lambda: c.latest.get("HOME_POSITION"), 3.0, "home by itself")
        _origin(c)  # a second origin is refused: none echoed, the first one stays
        assert c.command(400, 1) == 0  # (again: DISARM_DELAY disarms an idle vehicle)
        assert c.command(22, 0, 0, 0, 0, 0, 0, 1.0) == 0
        c.wait(lambda: c.altitude_m() > 0.95, 10 * WALL + 5, "take-off")
        n = len(c.texts)
        c.velocity_ned(0.5, 0.0, 0.0, frame=0)  # MAV_FRAME_GLOBAL: unsupported -> stop
        c.wait_text("unsupported frame", n)
        assert c.command(176, 1, 9) == 0
        c.wait(lambda: not c.armed, 20 * WALL + 5, "LAND disarms")
    finally:
        vision.close()
        c.close()


@pytest.mark.parametrize(
    "sitl",
    [
        {
            "speed": SPEED,
            "extra_args": [
                *OUTDOOR_PX4,
                "--param",
                "COM_DL_LOSS_T=5",
                "--param",
                "COM_FAIL_ACT_T=1",
            ],
        }
    ],
    indirect=True,
)
def test_px4_data_link_loss_is_nav_dll_act(sitl):
    c = _client(sitl)
    try:
        c.ready_outdoors()
        c.start_heartbeats(5.0)
        assert c.command(400, 1) == 0
        assert c.command(22, 0, 0, 0, math.nan, math.nan, math.nan, math.nan) == 0
        c.wait(lambda: c.px4_mode == LOITER and c.altitude_m() > 1.1, 10 * WALL + 5, "hover")
        c.stop_heartbeats()  # the ground station is killed
        t0 = c.sim_time_s
        c.wait_sim_time(t0 + 8.0, 8 * WALL + 5)
        assert c.armed and c.px4_mode == LOITER  # NAV_DLL_ACT = 0 (default): hover for ever
        n = len(c.texts)
        c.param_set("NAV_DLL_ACT", px4_int(3), 6)  # Land
        c.wait(lambda: c.px4_mode == (4, 6), 3 * WALL + 3, "AUTO.LAND")
        c.wait_text("no connection to the ground station", n)
        c.wait(lambda: not c.armed, 20 * WALL + 5, "landed and disarmed")
    finally:
        c.close()


@pytest.mark.parametrize(
    "sitl",
    [
        {
            "speed": SPEED,
            "autopilot": "ardupilot",
            "extra_args": [*OUTDOOR_ARDUPILOT, "--param", "FS_GCS_ENABLE=5"],
        }
    ],
    indirect=True,
)
def test_ardupilot_gcs_failsafe_follows_sysid_mygcs(sitl):
    c = _client(sitl, dialect="ardupilotmega")  # system id 245: not SYSID_MYGCS (255)
    try:
        c.ready_outdoors()
        c.start_heartbeats(5.0)
        assert c.command(176, 1, 4) == 0
        assert c.command(400, 1) == 0
        assert c.command(22, 0, 0, 0, 0, 0, 0, 1.0) == 0
        c.wait(lambda: c.altitude_m() > 0.95, 10 * WALL + 5, "take-off")
        c.stop_heartbeats()
        c.wait_sim_time(c.sim_time_s + 7.0, 7 * WALL + 5)
        assert c.armed and c.latest["HEARTBEAT"].custom_mode == 4  # never a GCS: no failsafe
        c.param_set("SYSID_MYGCS", 245)
        c.start_heartbeats(5.0)
        c.wait_sim_time(c.sim_time_s + 1.0, 3.0)
        c.stop_heartbeats()
        c.wait(lambda: c.latest["HEARTBEAT"].custom_mode == 9, 7 * WALL + 3, "LAND after 5 s")
        c.wait(lambda: not c.armed, 20 * WALL + 5, "landed and disarmed")
    finally:
        c.close()


def _sitl_once(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "rhtl.cli", "sitl", str(PAPER_MISSION), "--speed", "max",
         "--duration", "0.1", "--no-camera", "--gcs", "none", "--mavlink", "udpout:127.0.0.1:9",
         "--zenoh-listen", f"tcp/127.0.0.1:{free_tcp_port()}", *args],
        capture_output=True, text=True, timeout=60,
    )  # fmt: skip


def test_parameter_files_in_every_spelling_and_their_errors(tmp_path):
    good = tmp_path / "lab.params"
    good.write_text(
        "# comment\n1\t1\tEKF2_EV_CTRL\t15\t6\nparam set EKF2_HGT_REF 3\n"
        "param set-default MIS_TAKEOFF_ALT 1.2\nCOM_OBL_RC_ACT,4\nNAV_DLL_ACT 3 # trailing\n"
    )
    r = _sitl_once("--params", str(good), "--param", "RTL_RETURN_ALT=1.5")
    assert r.returncode == 0, r.stderr
    ready = json.loads(r.stdout.splitlines()[0])
    assert ready["params"] == ["EKF2_EV_CTRL=15", "EKF2_HGT_REF=3", "MIS_TAKEOFF_ALT=1.2",
                               "COM_OBL_RC_ACT=4", "NAV_DLL_ACT=3", "RTL_RETURN_ALT=1.5"]  # fmt: skip
    for text, needle in (
        ("EKF2_EV_CTRL 15\nVISO_TYPE 1\n", ":2: unknown parameter 'VISO_TYPE'"),
        ("EKF2_EV_CTRL fifteen\n", ":1: value 'fifteen' is not a number"),
        ("RTL_RETURN_ALT 500\n", ":1: RTL_RETURN_ALT = 500 is outside 0..150"),
        ("EKF2_EV_CTRL 1.5\n", "integer parameter"),
        ("EKF2_EV_CTRL\n", "expected NAME VALUE"),
    ):
        bad = tmp_path / "bad.params"
        bad.write_text(text)
        r = _sitl_once("--params", str(bad))
        lines = r.stderr.strip().splitlines()
        assert r.returncode == 2 and len(lines) == 1 and needle in lines[0], r.stderr
        assert str(bad) in lines[0] and "Traceback" not in r.stderr
    r = _sitl_once("--param", "NOPE")
    assert r.returncode == 2 and "expected NAME=VALUE" in r.stderr
    r = _sitl_once("--params", str(tmp_path / "missing.params"))
    assert r.returncode == 2 and "cannot read" in r.stderr
