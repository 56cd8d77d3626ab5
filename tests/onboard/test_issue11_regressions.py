"""One regression test per defect of issue 11, each against the strict SITL (indoors, set up
with the lab parameter set a real vehicle would have). Every one of them fails with the
flight interface as it was before the fix (checked by running this file on that code):

1. PX4 drops our vision: ODOMETRY with ``estimator_type`` MOCAP never reaches EKF2.
2. No EKF origin (and home) without GPS: PX4 cannot arm in Hold, ArduPilot cannot take off.
3. Failsafes: killing the flight interface in flight must land the vehicle (PX4
   COM_OBL_RC_ACT, ArduPilot FS_GCS_ENABLE with SYSID_MYGCS = rhtl's system id) — and never
   climb towards an RTL altitude.
4. Streams are requested, not assumed (ArduPilot sends none by default), and the start gate
   is the estimator's, not "every SYS_STATUS sensor healthy" (indoors the GNSS receiver and
   compass are not).
5. Signing: ``rhtl signing setup`` installs a key; unsigned heartbeats never confirm a mode
   or the armed state.
6. rhtl's own identity, not QGroundControl's: with a second GCS on the same link its
   acknowledgements are not taken for ours.
"""

from __future__ import annotations

import select
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

import pytest
from flight_stack import LAB_PARAMS, MISSION, MISSION_PATH, airborne, interface, sitl_stack
from pymavlink.dialects.v20 import common as mavlink2

from onboard.flight_interface import FlightAborted
from onboard.mavlink_backend import MavlinkBackend
from onboard.mocap_forwarder import MocapForwarder
from rhtl.processes import free_udp_port
from sitl.testing import start_sitl

pytestmark = [pytest.mark.slow, pytest.mark.timeout(150)]
KEY = "rhtl-regression-key"
QGC = (255, 190)


@contextmanager
def forwarding(st: Any, backend: Any) -> Iterator[MocapForwarder]:
    backend.connect()
    fwd = MocapForwarder(backend, st.poses, st.clock).start()
    try:
        yield fwd
    finally:
        fwd.stop()


# 1 -------------------------------------------------------------------------------------
def test_px4_fuses_the_forwarded_vision(tmp_path) -> None:
    tlog = tmp_path / "vision.tlog"
    with sitl_stack("px4") as st:
        backend = MavlinkBackend(st.handle.mavlink_client_url, st.clock, tlog_path=str(tlog))
        with forwarding(st, backend):
            st.clock.sleep(2.0)
            est = st.handle.truth()["estimator"]
        backend.close()
    assert est["aiding"] == "vision" and est["vision_fused"] > 40, est
    from pymavlink import mavutil

    kinds: dict[str, int] = {}
    log = mavutil.mavlink_connection(str(tlog))
    while (m := log.recv_match()) is not None:
        kinds[m.get_type()] = kinds.get(m.get_type(), 0) + 1
    assert kinds.get("ODOMETRY", 0) > 40 and "VISION_POSITION_ESTIMATE" not in kinds


# 2 -------------------------------------------------------------------------------------
@pytest.mark.parametrize("autopilot", ["px4", "ardupilot"])
def test_ekf_origin_and_home_are_set_before_take_off(autopilot: str) -> None:
    with sitl_stack(autopilot) as st:
        backend = MavlinkBackend(st.handle.mavlink_client_url, st.clock)
        with airborne(st, backend):
            truth = st.handle.truth()
        assert truth["estimator"]["origin"] is not None and truth["home_enu_m"] is not None
        assert truth["estimator"]["global_valid"]
        assert abs(truth["pos_enu_m"][2] - MISSION.vehicle.altitude_m) < 0.15


# 3 -------------------------------------------------------------------------------------
@pytest.mark.parametrize("autopilot", ["px4", "ardupilot"])
def test_killing_the_flight_interface_lands_the_vehicle(autopilot: str) -> None:
    speed = 2.0
    with start_sitl(
        MISSION_PATH, speed=speed, autopilot=autopilot, timeout_s=30,
        extra_args=["--params", str(LAB_PARAMS[autopilot])],
    ) as handle:  # fmt: skip
        fly = subprocess.Popen(
            [sys.executable, "-m", "rhtl.cli", "fly", str(MISSION_PATH), "--path",
             "3,1;3,2;3,3;3,4;3,5;3,6;2,6;2,5;2,4;2,3;2,2;2,1",
             "--autopilot", handle.mavlink_client_url, "--zenoh-connect", handle.zenoh_endpoint],
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        )  # fmt: skip
        try:
            deadline = time.monotonic() + 60
            while True:
                truth = handle.truth()
                if (
                    truth["armed"]
                    and not truth["on_ground"]
                    and truth["mode"] in ("OFFBOARD", "GUIDED")
                ):
                    break
                assert fly.poll() is None, fly.communicate()[1][-2000:]
                assert time.monotonic() < deadline, "rhtl fly never took off"
                time.sleep(0.2)
            time.sleep(1.0)
            fly.send_signal(signal.SIGKILL)  # the ground station dies: no landing from it
            fly.wait(10)
            top, t0 = 0.0, time.monotonic()
            while truth["armed"]:
                truth = handle.truth()
                top = max(top, truth["pos_enu_m"][2])
                assert time.monotonic() - t0 < 30.0 / speed + 10, f"still flying: {truth['mode']}"
                time.sleep(0.1)
        finally:
            if fly.poll() is None:
                fly.kill()
                fly.wait(10)
        assert truth["on_ground"] and not truth["armed"]
        assert truth["mode"] in ("AUTO.LOITER", "LAND"), truth[
            "mode"
        ]  # PX4 back to Hold after landing
        assert top < MISSION.vehicle.altitude_m + 0.3  # no climb towards an RTL altitude


# 4 -------------------------------------------------------------------------------------
@pytest.mark.parametrize("autopilot", ["px4", "ardupilot"])
def test_streams_are_requested_and_indoor_sensors_do_not_block_the_start(autopilot: str) -> None:
    with sitl_stack(autopilot) as st:
        backend = MavlinkBackend(st.handle.mavlink_client_url, st.clock)
        with forwarding(st, backend):
            telem = backend.wait_ready(timeout_s=15.0)
        backend.close()
    assert telem.pos_ned_m is not None and telem.landed is True
    assert telem.sensors_healthy is False  # a GNSS receiver without a fix, a disturbed compass


# 5 -------------------------------------------------------------------------------------
def test_signing_setup_installs_a_key_that_the_flight_then_uses() -> None:
    with sitl_stack("px4") as st:
        out = subprocess.run(
            [sys.executable, "-m", "rhtl.cli", "signing", "setup",
             "--autopilot", st.handle.mavlink_client_url, "--key", KEY],
            capture_output=True, text=True, timeout=60,
        )  # fmt: skip
        assert out.returncode == 0, out.stderr
        assert st.handle.truth()["signing"]
        signed = MavlinkBackend(st.handle.mavlink_client_url, st.clock, signing_key=KEY)
        with forwarding(st, signed):
            signed.wait_ready()
            signed.arm()
            assert st.handle.truth()["armed"]
            signed.disarm()
        signed.close()
        unsigned = MavlinkBackend(st.handle.mavlink_client_url, st.clock)
        unsigned.connect()  # the (signed) heartbeats still arrive
        with pytest.raises(Exception, match="ARM"):
            unsigned.arm(timeout_s=2.0)
        unsigned.close()
        assert not st.handle.truth()["armed"]


def test_unsigned_heartbeats_never_confirm_the_mode_or_arming() -> None:
    with sitl_stack("px4", extra=("--signing-key", KEY)) as st:
        backend = MavlinkBackend(st.handle.mavlink_client_url, st.clock, signing_key=KEY)
        backend.connect()
        assert not backend.telemetry().armed
        # an attacker on the radio: the autopilot's ids, armed, in OFFBOARD, unsigned
        forger = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
        hb = mavlink2.MAVLink_heartbeat_message(
            mavlink2.MAV_TYPE_QUADROTOR, mavlink2.MAV_AUTOPILOT_PX4,
            mavlink2.MAV_MODE_FLAG_SAFETY_ARMED | mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
            6 << 16, mavlink2.MAV_STATE_ACTIVE, 3,
        )  # fmt: skip
        seen = []
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            for _ in range(40):
                s.sendto(hb.pack(forger), ("127.0.0.1", st.handle.mavlink_port))
                time.sleep(0.025)
                t = backend.telemetry()
                seen.append((t.armed, t.mode))
        backend.close()
    assert all(not armed and mode != "OFFBOARD" for armed, mode in seen), seen[-3:]


# 6 -------------------------------------------------------------------------------------
class LinkHub:
    """A MAVLink router on loopback: the SITL on one side, two ground stations (rhtl and a
    QGroundControl-like client) on the other, every packet from the vehicle to both.

    When rhtl's DO_SET_MODE passes, the hub first lets the other GCS's own DO_SET_MODE (for
    a mode the vehicle does not have) reach the vehicle — two ground stations commanding at
    the same moment — so the vehicle's refusal, addressed to 255/190, arrives first."""

    def __init__(self, vehicle_port: int, client_ports: tuple[int, int]) -> None:
        self.vehicle = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.vehicle.bind(("127.0.0.1", vehicle_port))
        self.clients = [socket.socket(socket.AF_INET, socket.SOCK_DGRAM) for _ in client_ports]
        self.client_addrs = [("127.0.0.1", p) for p in client_ports]
        self.vehicle_addr: tuple[str, int] | None = None
        qgc = mavlink2.MAVLink(None, srcSystem=QGC[0], srcComponent=QGC[1])
        self.qgc_set_mode = mavlink2.MAVLink_command_long_message(
            1,
            1,
            mavlink2.MAV_CMD_DO_SET_MODE,
            0,
            1,
            4,
            4,
            0,
            0,
            0,
            0,  # AUTO.MISSION: not emulated
        ).pack(qgc)
        self._parser = mavlink2.MAVLink(None)
        self._parser.robust_parsing = True
        self.injected = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        socks = [self.vehicle, *self.clients]
        while not self._stop.is_set():
            ready, _, _ = select.select(socks, [], [], 0.05)
            for s in ready:
                data, addr = s.recvfrom(65536)
                if s is self.vehicle:
                    self.vehicle_addr = addr
                    for c, a in zip(self.clients, self.client_addrs, strict=True):
                        c.sendto(data, a)
                elif self.vehicle_addr is not None:
                    if s is self.clients[0] and not self.injected:
                        for m in self._parser.parse_buffer(data) or ():
                            if (
                                m.get_type() == "COMMAND_LONG"
                                and m.command == mavlink2.MAV_CMD_DO_SET_MODE
                            ):
                                self.vehicle.sendto(self.qgc_set_mode, self.vehicle_addr)
                                self.injected += 1
                    self.vehicle.sendto(data, self.vehicle_addr)

    def close(self) -> None:
        self._stop.set()
        self._thread.join(2.0)
        for s in (self.vehicle, *self.clients):
            s.close()


def test_own_identity_with_a_second_gcs_on_the_same_link() -> None:
    sys.path.insert(0, str(MISSION_PATH.parents[1] / "tests" / "sitl"))
    from sitl_mav_client import MavClient

    with sitl_stack("px4") as st:
        ours, qgc_port = free_udp_port(), free_udp_port()
        hub = LinkHub(st.handle.mavlink_port, (ours, qgc_port))
        qgc = MavClient(f"udpin:127.0.0.1:{qgc_port}", sysid=QGC[0], compid=QGC[1])
        backend = MavlinkBackend(f"udpin://127.0.0.1:{ours}", st.clock)
        try:
            qgc.start_heartbeats(2.0)
            qgc.heartbeat(10.0)
            backend.connect()
            st.clock.sleep(2.5)  # heartbeats from both ground stations reach the vehicle
            peers = {tuple(p[:2]): p[2] for p in st.handle.truth()["gcs_peers"]}
            assert QGC in peers and len(peers) == 2, peers
            ((rhtl_id, rhtl_type),) = ((k, v) for k, v in peers.items() if k != QGC)
            assert rhtl_id[0] != 255 and rhtl_type == mavlink2.MAV_TYPE_GCS
            backend.set_mode("AUTO.LOITER")  # ACCEPTED for us, though QGC's was refused first
            assert hub.injected == 1
            qgc.wait(lambda: any(a.command == 176 and a.result == 3 for a in qgc.acks), 3.0,
                     "QGroundControl's own (UNSUPPORTED) acknowledgement")  # fmt: skip
        finally:
            backend.close()
            qgc.close()
            hub.close()


# the take-off never overshoots the mission altitude -----------------------------------
def test_take_off_that_climbs_past_the_mission_altitude_is_refused() -> None:
    with sitl_stack("px4", extra=("--param", "MIS_TAKEOFF_ALT=2.5")) as st:  # PX4's default
        backend = MavlinkBackend(st.handle.mavlink_client_url, st.clock)
        fi = interface(st, backend)
        with pytest.raises(FlightAborted, match="climbs past"):
            fi.take_off()
        fi.land()
        backend.close()
        truth = st.handle.truth()
        assert not truth["armed"] and truth["on_ground"] and truth["pos_enu_m"][2] < 0.1
