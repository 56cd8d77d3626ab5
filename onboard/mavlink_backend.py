"""The default autopilot backend: MAVLink 2 over pymavlink, PX4 and ArduPilot dialects.

Design decisions:

* One reader thread owns receiving; it keeps the latest heartbeat, SYS_STATUS,
  EXTENDED_SYS_STATE, LOCAL_POSITION_NED, GLOBAL_POSITION_INT, COMMAND_ACKs and
  STATUSTEXTs. Sends go through one lock. A heartbeat thread sends ours (as a GCS) every
  clock second, so the autopilot sees a live link (and a ``udpout``/``tcp`` peer learns us).
* The dialect (PX4 or ArduPilot) is chosen from the autopilot field of its heartbeat.
  PX4: custom mode ``main << 16 | sub << 24``, offboard = OFFBOARD (6), take-off with
  NAV_TAKEOFF (PX4 takes param7 as AMSL: home AMSL from GLOBAL_POSITION_INT + height, NaN
  if unknown), land with NAV_LAND. ArduPilot: GUIDED (4) before arming and take-off
  (param7 relative height), land with mode LAND (9).
* Modes are confirmed from the heartbeat, never from a COMMAND_ACK alone.
* Commands are COMMAND_LONG with COMMAND_ACK, retried with an incremented confirmation;
  a refusal raises :class:`BackendError` naming the command and MAV_RESULT.
* Velocity setpoints: SET_POSITION_TARGET_LOCAL_NED, frame LOCAL_NED, type_mask 2503
  (velocity + yaw; position, acceleration and yaw rate ignored).
* Vision: ODOMETRY (frame LOCAL_FRD, child BODY_FRD, velocity rotated into body FRD,
  estimator MOCAP) when a velocity is known, else VISION_POSITION_ESTIMATE.
* Signing (MAVLink 2): ``signing_key`` is 32 raw bytes, 64 hex digits, or a passphrase
  hashed with SHA-256 (as MAVProxy's ``signing setup`` does). Outgoing frames are signed;
  unsigned incoming frames are dropped except heartbeats.
* ``tlog_path``: every frame in and out is written as a .tlog (8-byte big-endian Unix
  microseconds + the raw MAVLink frame) that ``mavlogdump.py`` reads.
* Every wait is measured on the injected clock.
"""

from __future__ import annotations

import collections
import hashlib
import logging
import math
import struct
import threading
import time
from collections.abc import Callable
from typing import Any

import numpy as np
from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mavlink2

from onboard.backend import (
    DEFAULT_HEALTH,
    BackendError,
    HealthRequirement,
    Telemetry,
    Vec3,
    VisionPose,
    disarm_after_landing,
)
from rhtl.clock import Clock, ClockClosed, ClockStalled
from rhtl.frames import quat_to_euler, quat_to_matrix
from rhtl.links import parse_link_url

log = logging.getLogger(__name__)

TYPE_MASK_VELOCITY_YAW = 2503
MAV_RESULT_NAMES = {v.name: k for k, v in mavlink2.enums["MAV_RESULT"].items()}
PX4_MODES: dict[str, tuple[int, int]] = {
    "MANUAL": (1, 0), "ALTCTL": (2, 0), "POSCTL": (3, 0), "AUTO.READY": (4, 1),
    "AUTO.TAKEOFF": (4, 2), "AUTO.LOITER": (4, 3), "AUTO.MISSION": (4, 4), "AUTO.RTL": (4, 5),
    "AUTO.LAND": (4, 6), "ACRO": (5, 0), "OFFBOARD": (6, 0), "STABILIZED": (7, 0),
}  # fmt: skip
ARDUPILOT_MODES: dict[str, int] = {
    "STABILIZE": 0, "ACRO": 1, "ALT_HOLD": 2, "AUTO": 3, "GUIDED": 4, "LOITER": 5, "RTL": 6,
    "CIRCLE": 7, "LAND": 9, "DRIFT": 11, "SPORT": 13, "POSHOLD": 16, "BRAKE": 17,
    "GUIDED_NOGPS": 20, "SMART_RTL": 21,
}  # fmt: skip
OFFBOARD_MODE = {"px4": "OFFBOARD", "ardupilot": "GUIDED"}


def signing_key_bytes(key: str | bytes) -> bytes:
    """A 32-byte MAVLink 2 secret from raw bytes, 64 hex digits or a passphrase."""
    if isinstance(key, bytes):
        if len(key) != 32:
            raise ValueError(f"signing key: expected 32 bytes, got {len(key)}")
        return key
    text = key.strip()
    if len(text) == 64:
        try:
            return bytes.fromhex(text)
        except ValueError:
            pass
    if not text:
        raise ValueError("signing key: expected 64 hex digits or a non-empty passphrase")
    return hashlib.sha256(text.encode("utf-8")).digest()


def px4_mode_name(custom_mode: int) -> str:
    main, sub = (custom_mode >> 16) & 0xFF, (custom_mode >> 24) & 0xFF
    for name, (m, s) in PX4_MODES.items():
        if m == main and (s == sub or (s == 0 and main != 4)):
            return name
    return f"PX4({main},{sub})"


def ardupilot_mode_name(custom_mode: int) -> str:
    for name, n in ARDUPILOT_MODES.items():
        if n == custom_mode:
            return name
    return f"ARDUPILOT({custom_mode})"


class MavlinkBackend:
    """:class:`onboard.backend.FlightBackend` over pymavlink."""

    def __init__(
        self,
        url: str,
        clock: Clock,
        signing_key: str | bytes | None = None,
        tlog_path: str | None = None,
        source_system: int = 255,
        source_component: int = 190,
    ) -> None:
        self.spec = parse_link_url(url)
        self.clock = clock
        self._key = signing_key_bytes(signing_key) if signing_key is not None else None
        self._tlog_path = tlog_path
        self._src = (source_system, source_component)
        self._conn: Any = None
        self._send_lock = threading.Lock()
        self._tlog_lock = threading.Lock()
        self._tlog: Any = None
        self._stop = threading.Event()
        self._threads: list[threading.Thread] = []
        self._state_lock = threading.Condition()
        self._target = (1, 1)
        self._autopilot = "unknown"
        self._hb: Any = None
        self._hb_t: float | None = None
        self._sys_status: Any = None
        self._ext_state: Any = None
        self._lpos: Any = None
        self._lpos_t: float | None = None
        self._gpos: Any = None
        self._acks: dict[int, Any] = {}
        self._texts: collections.deque[str] = collections.deque(maxlen=8)
        self.rx_count = 0
        self.tx_count = 0

    # ------------------------------------------------------------------ link
    def connect(self, timeout_s: float = 10.0) -> None:
        if self._conn is not None:
            return
        kwargs: dict[str, Any] = dict(
            source_system=self._src[0], source_component=self._src[1], autoreconnect=True
        )
        if self.spec.scheme == "serial":
            kwargs["baud"] = self.spec.baud
        try:
            conn = mavutil.mavlink_connection(self.spec.pymavlink_device(), **kwargs)
        except OSError as exc:
            raise BackendError(f"cannot open autopilot link {self.spec}: {exc}") from None
        # MAVLink 2 from the first byte (signing needs it), without touching the process env
        conn.mav = mavlink2.MAVLink(conn, srcSystem=self._src[0], srcComponent=self._src[1])
        conn.mav.robust_parsing = True
        conn.WIRE_PROTOCOL_VERSION = "2.0"
        conn.first_byte = False
        if self._key is not None:
            conn.setup_signing(
                self._key, sign_outgoing=True, allow_unsigned_callback=_allow_unsigned_heartbeat
            )
        if self._tlog_path:
            self._tlog = open(self._tlog_path, "wb")  # noqa: SIM115 - closed in close()
        self._conn = conn
        for target, name in ((self._reader, "mavlink-rx"), (self._heartbeats, "mavlink-hb")):
            t = threading.Thread(target=target, name=name, daemon=True)
            t.start()
            self._threads.append(t)
        self._wait(
            lambda: self._hb is not None,
            timeout_s,
            f"a heartbeat from the autopilot on {self.spec}",
        )
        log.info("autopilot %s (sys %d comp %d) on %s", self._autopilot, *self._target, self.spec)

    def close(self) -> None:
        self._stop.set()
        for t in self._threads:
            t.join(timeout=2.0)
        self._threads.clear()
        if self._conn is not None:
            self._conn.close()
            self._conn = None
        with self._tlog_lock:
            if self._tlog is not None:
                self._tlog.close()
                self._tlog = None

    @property
    def autopilot(self) -> str:
        return self._autopilot

    def _send(self, msg: Any) -> None:
        conn = self._conn
        if conn is None:
            raise BackendError("autopilot link is not connected")
        with self._send_lock:
            conn.mav.send(msg)
            self.tx_count += 1
        self._log_frame(msg)

    def _log_frame(self, msg: Any) -> None:
        if self._tlog is None:
            return
        with self._tlog_lock:
            if self._tlog is not None:
                self._tlog.write(struct.pack(">Q", int(time.time() * 1e6)) + msg.get_msgbuf())

    def _reader(self) -> None:
        while not self._stop.is_set():
            conn = self._conn
            if conn is None:
                return
            try:
                msg = conn.recv_match(blocking=True, timeout=0.05)
            except (OSError, ValueError) as exc:
                if self._stop.is_set():
                    return
                log.debug("mavlink receive: %s", exc)
                continue
            if msg is None:
                continue
            if msg.get_type() == "BAD_DATA":
                continue
            self._log_frame(msg)
            self.rx_count += 1
            self._handle(msg)

    def _heartbeats(self) -> None:
        try:
            while not self._stop.is_set():
                self._send(
                    mavlink2.MAVLink_heartbeat_message(
                        mavlink2.MAV_TYPE_GCS,
                        mavlink2.MAV_AUTOPILOT_INVALID,
                        0,
                        0,
                        mavlink2.MAV_STATE_ACTIVE,
                        3,
                    )
                )
                self.clock.sleep(1.0)
        except (ClockClosed, ClockStalled, BackendError, OSError) as exc:
            if not self._stop.is_set():
                log.warning("heartbeat sender stopped: %s", exc)

    def _handle(self, msg: Any) -> None:
        t = self.clock.now_s()
        kind = msg.get_type()
        with self._state_lock:
            if kind == "HEARTBEAT":
                if (
                    msg.type == mavlink2.MAV_TYPE_GCS
                    or msg.autopilot == mavlink2.MAV_AUTOPILOT_INVALID
                ):
                    return
                if self._hb is None:
                    self._target = (msg.get_srcSystem(), msg.get_srcComponent())
                    self._autopilot = {
                        mavlink2.MAV_AUTOPILOT_PX4: "px4",
                        mavlink2.MAV_AUTOPILOT_ARDUPILOTMEGA: "ardupilot",
                    }.get(msg.autopilot, "unknown")
                if msg.get_srcSystem() == self._target[0]:
                    self._hb, self._hb_t = msg, t
            elif kind == "SYS_STATUS":
                self._sys_status = msg
            elif kind == "EXTENDED_SYS_STATE":
                self._ext_state = msg
            elif kind == "LOCAL_POSITION_NED":
                self._lpos, self._lpos_t = msg, t
            elif kind == "GLOBAL_POSITION_INT":
                self._gpos = msg
            elif kind == "COMMAND_ACK":
                self._acks[msg.command] = msg
            elif kind == "STATUSTEXT":
                text = (
                    msg.text
                    if isinstance(msg.text, str)
                    else bytes(msg.text).decode("utf-8", "replace")
                )
                self._texts.append(text.rstrip("\x00"))
                log.info("autopilot says: %s", text)
            else:
                return
            self._state_lock.notify_all()

    # ------------------------------------------------------------------ waiting
    def _wait(self, pred: Callable[[], bool], timeout_s: float, what: str) -> None:
        deadline = self.clock.now_s() + timeout_s
        while True:
            with self._state_lock:
                if pred():
                    return
            if self.clock.now_s() >= deadline:
                raise BackendError(f"timed out after {timeout_s:.1f} s waiting for {what}")
            self.clock.sleep(0.02)

    # ------------------------------------------------------------------ state
    def _mode_name(self) -> str:
        if self._hb is None:
            return "UNKNOWN"
        if self._autopilot == "ardupilot":
            return ardupilot_mode_name(self._hb.custom_mode)
        return px4_mode_name(self._hb.custom_mode)

    def _armed(self) -> bool:
        return bool(
            self._hb is not None and self._hb.base_mode & mavlink2.MAV_MODE_FLAG_SAFETY_ARMED
        )

    def _sensors_healthy(self) -> bool | None:
        s = self._sys_status
        if s is None:
            return None
        wanted = s.onboard_control_sensors_present & s.onboard_control_sensors_enabled
        return (wanted & ~s.onboard_control_sensors_health) == 0

    def _height_m(self) -> float | None:
        return None if self._lpos is None else -float(self._lpos.z)

    def telemetry(self) -> Telemetry:
        t = self.clock.now_s()
        with self._state_lock:
            lp = self._lpos
            landed = None
            if self._ext_state is not None and self._ext_state.landed_state != 0:
                landed = self._ext_state.landed_state == mavlink2.MAV_LANDED_STATE_ON_GROUND
            mode = self._mode_name()
            return Telemetry(
                t_s=t,
                connected=self._hb_t is not None and t - self._hb_t <= 3.0,
                autopilot=self._autopilot,
                armed=self._armed(),
                mode=mode,
                offboard=mode == OFFBOARD_MODE.get(self._autopilot, "OFFBOARD"),
                landed=landed,
                pos_ned_m=None if lp is None else (float(lp.x), float(lp.y), float(lp.z)),
                vel_ned_mps=None if lp is None else (float(lp.vx), float(lp.vy), float(lp.vz)),
                sensors_healthy=self._sensors_healthy(),
                last_heartbeat_s=self._hb_t,
                status_texts=tuple(self._texts),
            )

    def wait_ready(
        self, health: HealthRequirement = DEFAULT_HEALTH, timeout_s: float = 20.0
    ) -> Telemetry:
        self.connect(timeout_s)

        def ready() -> bool:
            if self._hb is None:
                return False
            if health.sensors_healthy and not self._sensors_healthy():
                return False
            return not (
                health.local_position
                and (self._lpos_t is None or self.clock.now_s() - self._lpos_t > 1.0)
            )

        try:
            self._wait(ready, timeout_s, "autopilot health (sensors healthy and a local position)")
        except BackendError as exc:
            raise BackendError(f"{exc}; last status: {list(self._texts)[-3:]}") from None
        return self.telemetry()

    # ------------------------------------------------------------------ commands
    def _command(
        self, command: int, params: tuple[float, ...], timeout_s: float = 3.0, what: str = ""
    ) -> None:
        name = what or mavlink2.enums["MAV_CMD"][command].name
        p = (list(params) + [0.0] * 7)[:7]
        for confirmation in range(3):
            with self._state_lock:
                self._acks.pop(command, None)
            self._send(
                mavlink2.MAVLink_command_long_message(*self._target, command, confirmation, *p)
            )
            deadline = self.clock.now_s() + timeout_s / 3.0
            while self.clock.now_s() < deadline:
                with self._state_lock:
                    ack = self._acks.get(command)
                if ack is not None and ack.result == mavlink2.MAV_RESULT_IN_PROGRESS:
                    deadline = self.clock.now_s() + timeout_s
                    with self._state_lock:
                        self._acks.pop(command, None)
                elif ack is not None:
                    if ack.result == mavlink2.MAV_RESULT_ACCEPTED:
                        return
                    result = (
                        mavlink2.enums["MAV_RESULT"][ack.result].name
                        if ack.result in mavlink2.enums["MAV_RESULT"]
                        else ack.result
                    )
                    texts = f" ({self._texts[-1]})" if self._texts else ""
                    raise BackendError(f"{name} refused by the autopilot: {result}{texts}")
                self.clock.sleep(0.01)
        raise BackendError(f"{name}: no COMMAND_ACK from the autopilot after 3 tries")

    def set_mode(self, mode: str, timeout_s: float = 5.0) -> None:
        if self._autopilot == "ardupilot":
            if mode not in ARDUPILOT_MODES:
                raise BackendError(
                    f"unknown ArduPilot mode {mode!r} (known: {', '.join(ARDUPILOT_MODES)})"
                )
            main, sub = ARDUPILOT_MODES[mode], 0
        else:
            if mode not in PX4_MODES:
                raise BackendError(f"unknown PX4 mode {mode!r} (known: {', '.join(PX4_MODES)})")
            main, sub = PX4_MODES[mode]
        flag = mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        self._command(mavlink2.MAV_CMD_DO_SET_MODE, (flag, main, sub), what=f"DO_SET_MODE {mode}")
        self._wait(
            lambda: self._mode_name() == mode, timeout_s, f"the heartbeat to report mode {mode}"
        )

    def arm(self, timeout_s: float = 5.0) -> None:
        if self._autopilot == "ardupilot" and self._mode_name() != "GUIDED":
            self.set_mode("GUIDED", timeout_s)  # ArduCopter takes off only in GUIDED
        self._command(mavlink2.MAV_CMD_COMPONENT_ARM_DISARM, (1.0,), what="ARM")
        self._wait(self._armed, timeout_s, "the heartbeat to report armed")

    def disarm(self, timeout_s: float = 5.0) -> None:
        if not self._armed():
            return
        self._command(mavlink2.MAV_CMD_COMPONENT_ARM_DISARM, (0.0,), what="DISARM")
        self._wait(lambda: not self._armed(), timeout_s, "the heartbeat to report disarmed")

    def take_off(self, altitude_m: float, timeout_s: float = 20.0) -> None:
        if self._autopilot == "ardupilot":
            param7 = altitude_m
        else:
            g = self._gpos
            param7 = (g.alt - g.relative_alt) / 1000.0 + altitude_m if g is not None else math.nan
        nan = math.nan
        self._command(
            mavlink2.MAV_CMD_NAV_TAKEOFF, (0.0, 0.0, 0.0, nan, nan, nan, param7), what="NAV_TAKEOFF"
        )

        def high_enough() -> bool:
            h = self._height_m()
            return h is not None and h >= altitude_m - 0.12

        self._wait(high_enough, timeout_s, f"the vehicle to climb to {altitude_m:.2f} m")

    def start_offboard(self, timeout_s: float = 5.0) -> None:
        mode = OFFBOARD_MODE.get(self._autopilot, "OFFBOARD")
        if self._mode_name() != mode:
            self.set_mode(mode, timeout_s)

    def land(self, timeout_s: float = 30.0) -> None:
        if self._autopilot == "ardupilot":
            self.set_mode("LAND")
        else:
            self._command(
                mavlink2.MAV_CMD_NAV_LAND,
                (0.0, 0.0, 0.0, math.nan, math.nan, math.nan, math.nan),
                what="NAV_LAND",
            )

        def on_ground() -> bool:
            if not self._armed():
                return True
            if self._ext_state is not None:  # the autopilot says when it has landed
                return bool(self._ext_state.landed_state == mavlink2.MAV_LANDED_STATE_ON_GROUND)
            h = self._height_m()
            return h is not None and h < 0.05 and abs(self._lpos.vz) < 0.05

        self._wait(on_ground, timeout_s, "the vehicle to land")
        disarm_after_landing(self.disarm, self.clock)

    def set_velocity(self, vel_ned_mps: Vec3, yaw_ned_rad: float) -> None:
        vn, ve, vd = (float(v) for v in vel_ned_mps)
        self._send(
            mavlink2.MAVLink_set_position_target_local_ned_message(
                int(self.clock.now_s() * 1000) & 0xFFFFFFFF, *self._target, mavlink2.MAV_FRAME_LOCAL_NED,
                TYPE_MASK_VELOCITY_YAW, 0.0, 0.0, 0.0, vn, ve, vd, 0.0, 0.0, 0.0, float(yaw_ned_rad), 0.0,
            )
        )  # fmt: skip

    def send_vision_pose(self, pose: VisionPose) -> None:
        x, y, z = pose.pos_ned_m
        pv, av, vv = pose.pos_std_m**2, (0.02) ** 2, pose.vel_std_mps**2
        pose_cov = [0.0] * 21
        for i, var in zip((0, 6, 11, 15, 18, 20), (pv, pv, pv, av, av, av), strict=True):
            pose_cov[i] = var
        if pose.vel_ned_mps is None:
            roll, pitch, yaw = quat_to_euler(pose.quat_ned_frd_wxyz)
            self._send(mavlink2.MAVLink_vision_position_estimate_message(
                pose.t_usec, x, y, z, roll, pitch, yaw, pose_cov, pose.reset_counter))  # fmt: skip
            return
        r_ned_frd = quat_to_matrix(pose.quat_ned_frd_wxyz)
        v_body = r_ned_frd.T @ np.asarray(pose.vel_ned_mps, dtype=float)
        vel_cov = [0.0] * 21
        for i in (0, 6, 11):
            vel_cov[i] = vv
        for i in (15, 18, 20):
            vel_cov[i] = math.nan  # angular rates unknown
        self._send(
            mavlink2.MAVLink_odometry_message(
                pose.t_usec, mavlink2.MAV_FRAME_LOCAL_FRD, mavlink2.MAV_FRAME_BODY_FRD, x, y, z,
                list(pose.quat_ned_frd_wxyz), *map(float, v_body), math.nan, math.nan, math.nan,
                pose_cov, vel_cov, pose.reset_counter, mavlink2.MAV_ESTIMATOR_TYPE_MOCAP, 100,
            )
        )  # fmt: skip


def _allow_unsigned_heartbeat(mav: Any, msg_id: int) -> bool:
    return msg_id == mavlink2.MAVLINK_MSG_ID_HEARTBEAT
