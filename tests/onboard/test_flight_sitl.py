"""The flight interface against the bundled SITL over real MAVLink/UDP and zenoh:
PX4 and ArduPilot flavours, the MAVSDK backend, mocap dropout, geocage, signing, and
``rhtl fly`` end to end. Every test starts its own SITL on free ports and stops it, indoors
and configured as a lab configures its vehicle (the shipped mocap parameter set)."""

from __future__ import annotations

import json
import math
import re
import shutil
import subprocess
import sys
import threading
from dataclasses import replace
from pathlib import Path

import pytest
from flight_stack import KEY, MISSION, MISSION_PATH, SPEED, airborne, interface, serious, sitl_stack

from onboard.backend import BackendError
from onboard.flight_interface import FlightAborted
from onboard.mavlink_backend import MavlinkBackend
from onboard.mocap_forwarder import MocapForwarder, MocapSubscriber
from onboard.safety import State
from rhtl.messages import MocapPose

pytestmark = [pytest.mark.slow, pytest.mark.timeout(120)]


def test_px4_flies_a_path_with_turns_inside_current_union_target(tmp_path: Path) -> None:
    path = [(3, 2), (4, 2), (4, 1), (4, 1)]  # north, east, south, then a dwell
    tlog = tmp_path / "flight.tlog"
    with sitl_stack("px4") as st:
        backend = MavlinkBackend(st.handle.mavlink_client_url, st.clock, tlog_path=str(tlog))
        fi = interface(st, backend)
        try:
            start = fi.take_off()
            assert start.cell == MISSION.vehicle.start
            reached = [fi.fly_to(c) for c in path]
            assert [r.cell for r in reached] == path
            assert all(b.t_s > a.t_s for a, b in zip([start, *reached], reached, strict=False))
            # planner silence: no new target for > 2 s -> holding, the vehicle stays in its cell
            st.clock.sleep(3.0)
            assert fi.state == State.HOLDING
            truth = st.handle.truth()
            assert MISSION.grid.cell_at_enu_m(*truth["pos_enu_m"][:2]) == (4, 1)
            assert abs(truth["pos_enu_m"][2] - MISSION.vehicle.altitude_m) < 0.1
            telem = backend.telemetry()
            assert telem.autopilot == "px4" and telem.mode == "OFFBOARD" and telem.armed
        finally:
            fi.land()
        fi.land()  # idempotent
        assert fi.state == State.DISARMED
        assert not backend.telemetry().armed
        stats = fi.stats
        backend.close()
        assert serious(stats.failsafes) == []
        assert stats.max_excursion_m <= 0.02
        # 50 Hz of the simulated clock; on a loaded 2-core CI box at --speed 4 a tick is sometimes late
        assert 40.0 <= stats.setpoint_hz <= 51.0
        assert stats.setpoint_period_ms_p50 == pytest.approx(20.0, abs=1.0)
        # published for recording
        assert len(st.setpoints) >= 0.9 * stats.setpoints_sent
        sp = st.setpoints[len(st.setpoints) // 2]
        assert set(sp) >= {"t_s", "vel_ned_mps", "yaw_ned_rad", "cell", "target", "mode", "state"}
        assert max(math.hypot(*s["vel_ned_mps"][:2]) for s in st.setpoints) <= 0.6 + 1e-6
        tos = [s["transition"]["to"] for s in st.status if "transition" in s]
        assert tos[:3] == ["arming", "taking_off", "flying"] and tos[-4:] == [
            "holding",
            "landing",
            "landed",
            "disarmed",
        ]
        assert tos.count("holding") == 1  # only the planner silence at the end
    # the .tlog holds both directions and pymavlink reads it
    from pymavlink import mavutil

    log = mavutil.mavlink_connection(str(tlog))
    kinds: dict[str, int] = {}
    armed_seen = False  # MAVProxy's console counts a copter's flight time armed, on VFR_HUD
    while (m := log.recv_match()) is not None:
        kinds[m.get_type()] = kinds.get(m.get_type(), 0) + 1
        armed_seen |= m.get_type() == "VFR_HUD" and log.motors_armed()
    assert armed_seen
    assert kinds.get("SET_POSITION_TARGET_LOCAL_NED", 0) >= 0.9 * stats.setpoints_sent
    assert kinds.get("ODOMETRY", 0) > 100 and kinds.get("LOCAL_POSITION_NED", 0) > 10
    dump = _tool("mavlogdump.py", "--types", "COMMAND_ACK", str(tlog))
    assert dump is None or "COMMAND_ACK" in dump
    # what a ground station shows: the vehicle's modes, VFR_HUD; no GNSS fix indoors, so
    # mavflighttime.py (which reads only GPS_RAW_INT with a 3D fix) finds no flight
    assert kinds.get("VFR_HUD", 0) > 5 and kinds.get("GPS_RAW_INT", 0) > 0
    modes = _tool("mavflightmodes.py", str(tlog))
    # mavflightmodes prints PX4's modes by their last part (AUTO.LAND -> LAND)
    assert modes is None or ("OFFBOARD" in modes and re.search(r"^LAND\b", modes, re.M))
    flight = _tool("mavflighttime.py", "--groundspeed", "0.2", str(tlog))
    assert flight is None or "Total time in air: 0:00" in flight


def _tool(name: str, *args: str) -> str | None:
    """stdout of one of pymavlink's log tools (None if it is not installed).

    Looked for beside the interpreter first: CI runs ``venv/bin/python -m pytest`` without
    activating the venv, so the tools are not on PATH there.
    """
    beside = Path(sys.executable).parent / name
    path = str(beside) if beside.exists() else shutil.which(name)
    if path is None:
        return None
    out = subprocess.run([sys.executable, path, *args], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    return out.stdout


def test_outdoors_the_tlog_gives_mavflighttime_a_flight(tmp_path: Path) -> None:
    tlog = tmp_path / "outdoor.tlog"
    with sitl_stack("px4", lab=False, extra=("--gps", "--param", "MIS_TAKEOFF_ALT=1.2")) as st:
        backend = MavlinkBackend(st.handle.mavlink_client_url, st.clock, tlog_path=str(tlog))
        with airborne(st, backend) as fi:
            for cell in ((3, 2), (3, 3), (3, 4), (3, 5)):
                fi.fly_to(cell)
        assert st.handle.truth()["estimator"]["aiding"] == "gps"  # no vision fusion: EV_CTRL 0
    flight = _tool("mavflighttime.py", "--groundspeed", "0.2", str(tlog))
    if flight is not None:
        m = re.search(r"Total time in air: (\d+):(\d+)", flight)
        assert m is not None and 60 * int(m[1]) + int(m[2]) >= 1, flight


def test_ardupilot_flavour_flies_in_guided() -> None:
    with sitl_stack("ardupilot") as st:
        backend = MavlinkBackend(st.handle.mavlink_client_url, st.clock)
        with airborne(st, backend) as fi:
            assert backend.telemetry().mode == "GUIDED"
            assert fi.fly_to((3, 2)).cell == (3, 2)
            assert fi.fly_to((2, 2)).cell == (2, 2)
        assert fi.state == State.DISARMED
        assert serious(fi.stats.failsafes) == [] and fi.stats.max_excursion_m <= 0.02
        assert backend.autopilot == "ardupilot"


def test_forwarded_mocap_feeds_an_estimator_that_requires_external_vision() -> None:
    with sitl_stack("px4") as st:
        # without forwarding the estimator has no position: the interface refuses to arm
        silent = MavlinkBackend(st.handle.mavlink_client_url, st.clock)
        fi = interface(st, silent, forward_mocap=False, ready_timeout_s=4.0)
        with pytest.raises(FlightAborted, match="estimator to report a local position"):
            fi.take_off()
        assert not st.handle.truth()["armed"]
        silent.close()
        backend = MavlinkBackend(st.handle.mavlink_client_url, st.clock)
        with airborne(st, backend) as fi:
            assert fi.fly_to((3, 2)).cell == (3, 2)
        assert fi.state == State.DISARMED and serious(fi.stats.failsafes) == []


def test_mavsdk_backend_flies_too() -> None:
    from onboard.mavsdk_backend import MavsdkBackend

    with sitl_stack("px4") as st:
        backend = MavsdkBackend(st.handle.mavlink_client_url, st.clock)
        with airborne(st, backend) as fi:
            assert backend.telemetry().offboard
            assert fi.fly_to((3, 2)).cell == (3, 2)
        assert fi.state == State.DISARMED and serious(fi.stats.failsafes) == []


def test_mavsdk_backend_says_it_flies_px4_only() -> None:
    from onboard.mavsdk_backend import MavsdkBackend

    with sitl_stack("ardupilot") as st:
        backend = MavsdkBackend(st.handle.mavlink_client_url, st.clock)
        try:
            with pytest.raises(BackendError, match=r"PX4 only.*--backend pymavlink"):
                backend.connect()
        finally:
            backend.close()


def test_mocap_dropout_zeroes_velocity_then_lands() -> None:
    with sitl_stack("px4") as st:
        backend = MavlinkBackend(st.handle.mavlink_client_url, st.clock)
        with airborne(st, backend) as fi:
            fi.fly_to((3, 2))
            st.handle.set_faults(st.session, mocap_dropout_rate=1.0)
            with pytest.raises(FlightAborted, match="motion capture stale"):
                fi.hold(10.0)
        fs = fi.stats.failsafes
        kinds = [f["kind"] for f in fs]
        lost = kinds.index("mocap_lost")
        assert (
            lost >= 1
            and kinds[lost - 1] == "mocap_stale"
            and serious(fs)[0]["kind"] == "mocap_lost"
        )
        t_zero, t_land = fs[lost - 1]["t_s"], fs[lost]["t_s"]
        # > 100 ms -> zero velocity, > 500 ms -> land: 0.4 s apart, each found on a 20 ms
        # loop tick, so a tick late each way under load (CI: 0.418 s) is still on time
        assert 0.0 < t_land - t_zero <= 0.45
        assert any(
            s["mode"] == "zero" and s["vel_ned_mps"] == [0.0, 0.0, 0.0] for s in st.setpoints
        )
        assert fi.state == State.DISARMED
        assert not st.handle.truth()["armed"]
        assert any(s.get("failsafe", {}).get("kind") == "mocap_lost" for s in st.status)


def test_link_loss_is_reported_and_land_works_once_it_returns() -> None:
    with sitl_stack("px4") as st:
        backend = MavlinkBackend(st.handle.mavlink_client_url, st.clock)
        with airborne(st, backend) as fi:
            st.handle.set_faults(st.session, mavlink_out_loss=1.0)  # the vehicle's packets vanish
            with pytest.raises(FlightAborted, match="link to the autopilot lost"):
                fi.hold(10.0)
            assert fi.state == State.EMERGENCY
            st.handle.set_faults(st.session, mavlink_out_loss=0.0)
        assert [f["kind"] for f in serious(fi.stats.failsafes)] == ["link_lost"]
        tos = [t["to"] for t in fi.stats.transitions]
        assert tos[-4:] == ["emergency", "landing", "landed", "disarmed"]
        assert not st.handle.truth()["armed"]


class ShiftedPoses:
    """A pose source that reports the vehicle ``shift_m`` east once ``armed`` is set
    (as if pushed out of the arena)."""

    def __init__(self, inner: MocapSubscriber, shift_m: float) -> None:
        self.inner, self.shift_m, self.armed = inner, shift_m, threading.Event()

    def latest(self) -> MocapPose | None:
        p = self.inner.latest()
        if p is None or not self.armed.is_set():
            return p
        x, y, z = p.pos_enu_m
        return replace(p, pos_enu_m=(x + self.shift_m, y, z))


class ForeignClockPoses:
    """Only ``latest()``, and capture times from another process's clock (+1000 s), as a
    pose tracker fed by a real NatNet bridge would give."""

    def __init__(self, inner: MocapSubscriber) -> None:
        self.inner = inner

    def latest(self) -> MocapPose | None:
        p = self.inner.latest()
        return None if p is None else replace(p, t_s=p.t_s + 1000.0)


def test_plain_pose_source_on_a_foreign_clock_is_aged_by_arrival() -> None:
    with sitl_stack("px4") as st:
        backend = MavlinkBackend(st.handle.mavlink_client_url, st.clock)
        with airborne(
            st, backend, pose_source=ForeignClockPoses(st.poses), pose_times_on_clock=False
        ) as fi:
            assert fi.fly_to((3, 2)).cell == (3, 2)
            assert serious(fi.stats.failsafes) == []
            st.handle.set_faults(st.session, mocap_dropout_rate=1.0)
            with pytest.raises(FlightAborted, match="motion capture stale"):
                fi.hold(10.0)
        assert fi.state == State.DISARMED


def test_geocage_lands_a_vehicle_outside_the_grid() -> None:
    with sitl_stack("px4") as st:
        backend = MavlinkBackend(st.handle.mavlink_client_url, st.clock)
        poses = ShiftedPoses(st.poses, shift_m=8.0)  # 3.9 m + 8 m > 6.6 m + 0.3 m margin
        with airborne(st, backend, pose_source=poses) as fi:
            poses.armed.set()
            with pytest.raises(FlightAborted, match="outside the geocage"):
                fi.hold(5.0)
        assert serious(fi.stats.failsafes)[0]["kind"] == "geocage"
        assert fi.state == State.DISARMED


def test_signed_link_works_and_unsigned_is_refused() -> None:
    with sitl_stack("px4", extra=("--signing-key", KEY)) as st:
        signed = MavlinkBackend(st.handle.mavlink_client_url, st.clock, signing_key=KEY)
        forwarder = MocapForwarder(signed, st.poses, st.clock)
        try:
            signed.connect()
            forwarder.start()
            signed.wait_ready()
            signed.arm()
            assert signed.telemetry().armed
            signed.disarm()
            assert not signed.telemetry().armed
        finally:
            forwarder.stop()
            signed.close()
        unsigned = MavlinkBackend(st.handle.mavlink_client_url, st.clock)
        try:
            unsigned.connect()  # heartbeats and (signed) telemetry still arrive
            with pytest.raises(BackendError, match="ARM"):
                unsigned.arm(timeout_s=2.0)
            assert not st.handle.truth()["armed"]
        finally:
            unsigned.close()


def test_rhtl_fly_end_to_end_and_bad_input() -> None:
    cmd = [
        sys.executable,
        "-m",
        "rhtl.cli",
        "fly",
        str(MISSION_PATH),
        "--path",
        "3,1;3,2;4,2",
        "--sitl",
        "--speed",
        str(SPEED),
    ]
    out = subprocess.run(cmd, capture_output=True, text=True, timeout=100)
    assert out.returncode == 0, out.stderr[-2000:]
    summary = json.loads(out.stdout.strip().splitlines()[-1])
    assert [c["cell"] for c in summary["cells_reached"]] == [[3, 1], [3, 2], [4, 2]]
    assert summary["max_excursion_m"] <= 0.02 and serious(summary["failsafes"]) == []
    assert 40 <= summary["setpoint_hz"] <= 51 and "setpoint_jitter_ms" in summary
    for bad, fragment in (
        (["--path", "3,1;5,5", "--sitl"], "not adjacent"),
        (["--path", "3,1;3,x", "--sitl"], "expected X,Y"),
        (["--path", "3,1", "--autopilot", "udp:1.2.3.4"], "autopilot URL"),
        (["--path", "3,1"], "one of the arguments --sitl --autopilot is required"),
    ):
        res = subprocess.run(
            [sys.executable, "-m", "rhtl.cli", "fly", str(MISSION_PATH), *bad],
            capture_output=True,
            text=True,
            timeout=30,
        )
        assert res.returncode == 2 and fragment in res.stderr and res.stderr.count("\n") == 1, (
            res.stderr
        )
