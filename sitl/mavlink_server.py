"""The vehicle's MAVLink side: telemetry streams, commands, parameters, time sync.

Design decisions:

* System 1, component 1 (MAV_COMP_ID_AUTOPILOT1), MAV_TYPE_QUADROTOR, on one or more
  :class:`sitl.mavlink_link.MavlinkLink` (the offboard API link and a GCS link). Commands and
  set points are accepted on every link; telemetry goes to every link with its own rates
  (SET_MESSAGE_INTERVAL changes the rates of the link it arrives on, as PX4 instances do).
* Every COMMAND_LONG/COMMAND_INT addressed to us gets a COMMAND_ACK; commands neither the
  flavour nor this server knows are answered MAV_RESULT_UNSUPPORTED. Refusals also send a
  STATUSTEXT saying why.
* Frames: LOCAL_POSITION_NED is relative to the EKF origin = the vehicle's start position
  (:class:`sitl.dialect.LocalFrame`); GLOBAL_POSITION_INT/HOME_POSITION derive latitude and
  longitude from a fixed geodetic origin at that point with a flat-earth approximation.
  ATTITUDE is NED/FRD.
* All times (``time_boot_ms``, TIMESYNC) are the simulated clock.
* With an estimator that requires external vision and has none, the position messages stop
  and the position bits of SYS_STATUS go unhealthy, as PX4 does without a valid estimate.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable
from dataclasses import dataclass
from types import ModuleType
from typing import Any

from rhtl.frames import R_FRD_FROM_FLU, enu_to_ned, quat_enu_flu_to_ned_frd, quat_to_euler
from sitl.autopilot import AutopilotCore, Behaviour
from sitl.dialect import AutopilotDialect, LocalFrame, param_int
from sitl.mavlink_link import MavlinkLink

log = logging.getLogger(__name__)

EARTH_RADIUS_M = 6378137.0


@dataclass(frozen=True)
class GeodeticOrigin:
    """Where the EKF origin (the start position) is on Earth; default: Boston University."""

    lat_deg: float = 42.350500
    lon_deg: float = -71.105400
    alt_amsl_m: float = 10.0

    def lat_lon_deg(self, north_m: float, east_m: float) -> tuple[float, float]:
        lat = self.lat_deg + math.degrees(north_m / EARTH_RADIUS_M)
        lon = self.lon_deg + math.degrees(
            east_m / (EARTH_RADIUS_M * math.cos(math.radians(self.lat_deg)))
        )
        return lat, lon


# default stream rates [Hz]
DEFAULT_RATES_HZ = {
    "HEARTBEAT": 1.0,
    "SYS_STATUS": 1.0,
    "EXTENDED_SYS_STATE": 2.0,
    "ATTITUDE": 30.0,
    "ATTITUDE_QUATERNION": 30.0,
    "LOCAL_POSITION_NED": 30.0,
    "GLOBAL_POSITION_INT": 10.0,
    "HOME_POSITION": 0.5,
    "BATTERY_STATUS": 0.5,
}


class _Stream:
    __slots__ = ("interval_s", "name", "next_s")

    def __init__(self, name: str, rate_hz: float) -> None:
        self.name = name
        self.interval_s = 1.0 / rate_hz if rate_hz > 0 else math.inf
        self.next_s = 0.0


class MavlinkServer:
    def __init__(
        self,
        links: list[MavlinkLink],
        dialect: AutopilotDialect,
        core: AutopilotCore,
        frame: LocalFrame,
        origin: GeodeticOrigin,
        mavlink_module: ModuleType,
    ) -> None:
        self.links = links
        self.dialect = dialect
        self.core = core
        self.frame = frame
        self.origin = origin
        self.m = mavlink_module
        self._streams: dict[int, dict[str, _Stream]] = {
            id(link): {n: _Stream(n, r) for n, r in DEFAULT_RATES_HZ.items()} for link in links
        }
        self._now_s = 0.0
        self._builders: dict[str, Callable[[], Any]] = {
            "HEARTBEAT": self._heartbeat,
            "SYS_STATUS": self._sys_status,
            "EXTENDED_SYS_STATE": self._extended_sys_state,
            "ATTITUDE": self._attitude,
            "ATTITUDE_QUATERNION": self._attitude_quaternion,
            "LOCAL_POSITION_NED": self._local_position,
            "GLOBAL_POSITION_INT": self._global_position,
            "HOME_POSITION": self._home_position,
            "BATTERY_STATUS": self._battery_status,
            "AUTOPILOT_VERSION": self._autopilot_version,
        }
        self._position_messages = {"LOCAL_POSITION_NED", "GLOBAL_POSITION_INT"}
        self.commands_received = 0

    # ------------------------------------------------------------------ loop
    def step(self, now_s: float) -> None:
        """Incoming messages, flavour timeouts, then the telemetry streams that are due."""
        self.service_incoming(now_s)
        for text in self.dialect.update(now_s):
            self.statustext(text, self.m.MAV_SEVERITY_WARNING)
        pos_ok = self.core.position_valid()
        for link in self.links:
            for s in self._streams[id(link)].values():
                if now_s >= s.next_s:
                    s.next_s = (
                        max(s.next_s + s.interval_s, now_s)
                        if s.next_s > 0
                        else now_s + s.interval_s
                    )
                    if s.name in self._position_messages and not pos_ok:
                        continue
                    link.send(self._builders[s.name]())

    def service_incoming(self, now_s: float) -> None:
        """Read and answer what has arrived (also called between physics steps, so a command
        is answered at once rather than at the next step)."""
        self._now_s = now_s
        for link in self.links:
            for msg in link.poll(now_s):
                try:
                    self._handle(link, msg)
                except Exception:  # a malformed message must not stop the vehicle
                    log.exception("error handling %s", msg.get_type())

    def statustext(self, text: str, severity: int) -> None:
        msg = self.m.MAVLink_statustext_message(
            severity, text[:50].encode("ascii", "replace"), 0, 0
        )
        for link in self.links:
            link.send(msg)

    # ------------------------------------------------------------------ incoming
    def _for_us(self, msg: Any) -> bool:
        ts = getattr(msg, "target_system", 0)
        tc = getattr(msg, "target_component", 0)
        return ts in (0, 1) and tc in (0, 1)

    def _handle(self, link: MavlinkLink, msg: Any) -> None:
        t = msg.get_type()
        now = self._now_s
        if t in ("COMMAND_LONG", "COMMAND_INT"):
            if self._for_us(msg):
                self._command(link, msg)
        elif t == "SET_POSITION_TARGET_LOCAL_NED":
            if self._for_us(msg):
                self.dialect.handle_setpoint(msg, now)
        elif t == "SET_MODE":
            if msg.target_system in (0, 1):
                result, text = self.dialect.handle_set_mode(msg.base_mode, msg.custom_mode, now)
                if text:
                    self.statustext(
                        text, self.m.MAV_SEVERITY_WARNING if result else self.m.MAV_SEVERITY_INFO
                    )
        elif t in (
            "VISION_POSITION_ESTIMATE",
            "ODOMETRY",
            "ATT_POS_MOCAP",
            "VISION_SPEED_ESTIMATE",
        ):
            if t != "VISION_SPEED_ESTIMATE":
                self.core.note_external_vision(now)
        elif t == "TIMESYNC":
            if msg.tc1 == 0:
                link.send(self.m.MAVLink_timesync_message(int(now * 1e9), msg.ts1))
        elif t == "MISSION_REQUEST_LIST":
            if self._for_us(msg):  # no mission storage: an empty plan, so GCSs stop asking
                link.send(
                    self.m.MAVLink_mission_count_message(
                        msg.get_srcSystem(),
                        msg.get_srcComponent(),
                        0,
                        getattr(msg, "mission_type", 0),
                    )
                )
        elif t == "PARAM_REQUEST_LIST":
            if self._for_us(msg):
                for name in self.dialect.params.names():
                    link.send(self._param_value(name))
        elif t == "PARAM_REQUEST_READ":
            if self._for_us(msg):
                name = _param_id(msg.param_id)
                p = (
                    self.dialect.params.by_index(msg.param_index)
                    if msg.param_index >= 0
                    else self.dialect.params.get(name)
                )
                if p is not None:
                    link.send(self._param_value(p.name))
        elif t == "PARAM_SET" and self._for_us(msg):
            p = self.dialect.params.set_from_wire(
                _param_id(msg.param_id), msg.param_value, msg.param_type
            )
            if p is not None:
                for lk in self.links:
                    lk.send(self._param_value(p.name))
            else:
                self.statustext(
                    f"Unknown parameter {_param_id(msg.param_id)}", self.m.MAV_SEVERITY_WARNING
                )

    def _param_value(self, name: str) -> Any:
        table = self.dialect.params
        p = table.get(name)
        assert p is not None
        value, ptype = table.encode(p)
        return self.m.MAVLink_param_value_message(
            name.encode("ascii"), value, ptype, len(table), table.index(name)
        )

    def _command(self, link: MavlinkLink, msg: Any) -> None:
        self.commands_received += 1
        if msg.get_type() == "COMMAND_INT":
            params = (
                msg.param1,
                msg.param2,
                msg.param3,
                msg.param4,
                float(msg.x),
                float(msg.y),
                msg.z,
            )
        else:
            params = (
                msg.param1,
                msg.param2,
                msg.param3,
                msg.param4,
                msg.param5,
                msg.param6,
                msg.param7,
            )
        cmd = int(msg.command)
        try:
            result, text = self._generic_command(link, cmd, params)
            if result is None:
                handled = self.dialect.handle_command(cmd, params, self._now_s)
                result, text = (
                    handled if handled is not None else (self.m.MAV_RESULT_UNSUPPORTED, None)
                )
        except (ValueError, TypeError, OverflowError) as exc:  # malformed parameters
            log.warning("command %d with parameters %s: %s", cmd, params, exc)
            result, text = self.m.MAV_RESULT_DENIED, f"Command {cmd}: bad parameters"
        link.send(
            self.m.MAVLink_command_ack_message(
                cmd, result, 0, 0, msg.get_srcSystem(), msg.get_srcComponent()
            )
        )
        if text:
            sev = (
                self.m.MAV_SEVERITY_INFO
                if result == self.m.MAV_RESULT_ACCEPTED
                else self.m.MAV_SEVERITY_WARNING
            )
            self.statustext(text, sev)

    def _generic_command(
        self, link: MavlinkLink, cmd: int, p: tuple[float, ...]
    ) -> tuple[int | None, str | None]:
        m = self.m
        if cmd == m.MAV_CMD_REQUEST_MESSAGE:
            name = self._message_name(param_int(p[0], -1))
            if name is None or name not in self._builders:
                return m.MAV_RESULT_UNSUPPORTED, None
            link.send(self._builders[name]())
            return m.MAV_RESULT_ACCEPTED, None
        if cmd == m.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES:
            link.send(self._autopilot_version())
            return m.MAV_RESULT_ACCEPTED, None
        if cmd == m.MAV_CMD_SET_MESSAGE_INTERVAL:
            name = self._message_name(param_int(p[0], -1))
            streams = self._streams[id(link)]
            if name is None or name not in self._builders or name == "AUTOPILOT_VERSION":
                return m.MAV_RESULT_UNSUPPORTED, None
            interval_us = p[1]
            if interval_us == 0:
                rate = DEFAULT_RATES_HZ.get(name, 0.0)
            elif interval_us < 0:
                rate = 0.0
            else:
                rate = min(1e6 / interval_us, 250.0)
            streams[name] = _Stream(name, rate)
            streams[name].next_s = self._now_s
            return m.MAV_RESULT_ACCEPTED, None
        if cmd == m.MAV_CMD_GET_MESSAGE_INTERVAL:
            name = self._message_name(param_int(p[0], -1))
            if name is None or name not in self._builders:
                return m.MAV_RESULT_UNSUPPORTED, None
            s = self._streams[id(link)].get(name)
            interval = -1 if s is None or s.interval_s == math.inf else int(s.interval_s * 1e6)
            link.send(m.MAVLink_message_interval_message(param_int(p[0]), interval))
            return m.MAV_RESULT_ACCEPTED, None
        return None, None

    def _message_name(self, msg_id: int) -> str | None:
        cls = self.m.mavlink_map.get(msg_id)
        return None if cls is None else cls.msgname

    # ------------------------------------------------------------------ outgoing
    def _time_boot_ms(self) -> int:
        return int(self._now_s * 1000) & 0xFFFFFFFF

    def _heartbeat(self) -> Any:
        m = self.m
        base, custom = self.dialect.heartbeat_modes()
        status = m.MAV_STATE_ACTIVE if self.core.armed else m.MAV_STATE_STANDBY
        return m.MAVLink_heartbeat_message(
            m.MAV_TYPE_QUADROTOR, self.dialect.mav_autopilot, base, custom, status, 3
        )

    def _sys_status(self) -> Any:
        m = self.m
        present = (
            m.MAV_SYS_STATUS_SENSOR_3D_GYRO
            | m.MAV_SYS_STATUS_SENSOR_3D_ACCEL
            | m.MAV_SYS_STATUS_SENSOR_3D_MAG
            | m.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
            | m.MAV_SYS_STATUS_SENSOR_GPS
            | m.MAV_SYS_STATUS_SENSOR_VISION_POSITION
            | m.MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL
            | m.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION
            | m.MAV_SYS_STATUS_SENSOR_YAW_POSITION
            | m.MAV_SYS_STATUS_SENSOR_Z_ALTITUDE_CONTROL
            | m.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL
            | m.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
            | m.MAV_SYS_STATUS_AHRS
            | m.MAV_SYS_STATUS_PREARM_CHECK
        )
        healthy = present
        if not self.core.position_valid():
            healthy &= ~(
                m.MAV_SYS_STATUS_SENSOR_GPS
                | m.MAV_SYS_STATUS_SENSOR_VISION_POSITION
                | m.MAV_SYS_STATUS_PREARM_CHECK
            )
        return m.MAVLink_sys_status_message(
            present, present, healthy, 250, 16800, -1, 100, 0, 0, 0, 0, 0, 0
        )

    def _extended_sys_state(self) -> Any:
        m = self.m
        core = self.core
        if not core.in_air:
            landed = m.MAV_LANDED_STATE_ON_GROUND
        elif core.behaviour is Behaviour.TAKEOFF:
            landed = m.MAV_LANDED_STATE_TAKEOFF
        elif core.behaviour is Behaviour.LAND:
            landed = m.MAV_LANDED_STATE_LANDING
        else:
            landed = m.MAV_LANDED_STATE_IN_AIR
        return m.MAVLink_extended_sys_state_message(m.MAV_VTOL_STATE_UNDEFINED, landed)

    def _rates_frd(self) -> tuple[float, float, float]:
        w = R_FRD_FROM_FLU @ self.core.vehicle.state.rate_flu_radps
        return float(w[0]), float(w[1]), float(w[2])

    def _attitude(self) -> Any:
        q = quat_enu_flu_to_ned_frd(tuple(self.core.vehicle.state.q_enu_flu_wxyz))
        roll, pitch, yaw = quat_to_euler(q)
        p, q_, r = self._rates_frd()
        return self.m.MAVLink_attitude_message(self._time_boot_ms(), roll, pitch, yaw, p, q_, r)

    def _attitude_quaternion(self) -> Any:
        q = quat_enu_flu_to_ned_frd(tuple(self.core.vehicle.state.q_enu_flu_wxyz))
        p, q_, r = self._rates_frd()
        return self.m.MAVLink_attitude_quaternion_message(
            self._time_boot_ms(), *q, p, q_, r, [0.0, 0.0, 0.0, 0.0]
        )

    def _local_position(self) -> Any:
        s = self.core.vehicle.state
        x, y, z = self.frame.ned_from_world(s.pos_enu_m)
        vx, vy, vz = enu_to_ned(tuple(s.vel_enu_mps))
        return self.m.MAVLink_local_position_ned_message(self._time_boot_ms(), x, y, z, vx, vy, vz)

    def _global_position(self) -> Any:
        s = self.core.vehicle.state
        n, e, d = self.frame.ned_from_world(s.pos_enu_m)
        lat, lon = self.origin.lat_lon_deg(n, e)
        vx, vy, vz = enu_to_ned(tuple(s.vel_enu_mps))
        q = quat_enu_flu_to_ned_frd(tuple(s.q_enu_flu_wxyz))
        hdg = math.degrees(quat_to_euler(q)[2]) % 360.0
        return self.m.MAVLink_global_position_int_message(
            self._time_boot_ms(),
            round(lat * 1e7),
            round(lon * 1e7),
            round((self.origin.alt_amsl_m - d) * 1000),
            round(-d * 1000),
            round(vx * 100),
            round(vy * 100),
            round(vz * 100),
            round(hdg * 100) % 36000,
        )

    def _home_position(self) -> Any:
        o = self.origin
        return self.m.MAVLink_home_position_message(
            round(o.lat_deg * 1e7),
            round(o.lon_deg * 1e7),
            round(o.alt_amsl_m * 1000),
            0.0,
            0.0,
            0.0,
            [1.0, 0.0, 0.0, 0.0],
            0.0,
            0.0,
            0.0,
            int(self._now_s * 1e6),
        )

    def _battery_status(self) -> Any:
        cells = [4200] * 4 + [65535] * 6
        return self.m.MAVLink_battery_status_message(
            0,
            self.m.MAV_BATTERY_FUNCTION_ALL,
            self.m.MAV_BATTERY_TYPE_LIPO,
            2500,
            cells,
            -1,
            -1,
            -1,
            100,
        )

    def _autopilot_version(self) -> Any:
        m = self.m
        caps = (
            m.MAV_PROTOCOL_CAPABILITY_MAVLINK2
            | m.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
            | m.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
            | m.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
        )
        if self.dialect.params.int_bytewise:
            caps |= m.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE
        else:
            caps |= m.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST
        # version 1.14.0 official (PX4 style: major<<24 | minor<<16 | patch<<8 | type)
        sw = (1 << 24) | (14 << 16) | (0 << 8) | 255
        return m.MAVLink_autopilot_version_message(
            caps, sw, 0, 0, 0, bytes(8), bytes(8), bytes(8), 0, 0, 0x52485443, [0] * 18
        )


def _param_id(raw: Any) -> str:
    if isinstance(raw, bytes):
        raw = raw.decode("ascii", "replace")
    return str(raw).split("\x00", 1)[0]
