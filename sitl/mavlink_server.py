"""The vehicle's MAVLink side: telemetry streams, commands, parameters, signing, reboot.

Design decisions:

* System 1, component 1 (MAV_COMP_ID_AUTOPILOT1), MAV_TYPE_QUADROTOR, on one or more
  :class:`sitl.mavlink_link.MavlinkLink` — link 0 is the offboard API link, link 1 the GCS
  link. Commands and set points are accepted on every link; telemetry goes to every link
  with its own rates. The *rules* are the flavour's (:class:`sitl.dialect.AutopilotDialect`):
  which streams run by default on which link, how SET_MESSAGE_INTERVAL and
  REQUEST_DATA_STREAM are answered, which commands are ours, what vision is fused, which
  unsigned messages are accepted. This module only encodes and schedules.
* A message is sent only when the firmware would have its data: LOCAL_POSITION_NED with a
  local position (ArduPilot also needs the origin), GLOBAL_POSITION_INT with a global one,
  HOME_POSITION with a home, GPS_GLOBAL_ORIGIN with an origin, ATTITUDE once the filter is
  aligned. REQUEST_MESSAGE for one that cannot be sent is DENIED
  (``MavlinkReceiver::handle_request_message_command``).
* Every COMMAND_LONG/COMMAND_INT addressed to us gets a COMMAND_ACK addressed to its sender;
  commands neither the flavour nor this server knows are UNSUPPORTED; refusals also send a
  STATUSTEXT saying why.
* Heartbeats from others are recorded (:class:`sitl.dialect.Peers`) for the data-link and
  GCS failsafes.
* SETUP_SIGNING installs, changes or clears the key on every link as the flavour allows;
  the key survives a reboot (PX4 keeps it on the SD card, ArduPilot in its storage).
* MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN (param1 = 1): refused while armed (PX4 Commander
  ``VEHICLE_CMD_PREFLIGHT_REBOOT_SHUTDOWN``, ArduPilot ``GCS_MAVLINK::handle_preflight_reboot``),
  else the ACK, then 1.5 s of silence (an emulation choice; a real boot takes longer), then
  a boot — stored parameters become active, origin, home and stream requests are gone.
* GNSS: the receiver is always there, so GPS_RAW_INT is sent (PX4 ``GPS_RAW_INT.hpp`` on
  every receiver update; ArduPilot's EXTENDED_STATUS group); indoors it reports no fix.
* All times (``time_boot_ms``, TIMESYNC) are the simulated clock.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable
from types import ModuleType
from typing import Any

from rhtl.frames import R_FRD_FROM_FLU, enu_to_ned, quat_enu_flu_to_ned_frd, quat_to_euler
from sitl.autopilot import AutopilotCore, Behaviour
from sitl.dialect import AutopilotDialect, Peers, param_int
from sitl.estimator import Estimator
from sitl.mavlink_link import MavlinkLink

log = logging.getLogger(__name__)

REBOOT_SILENCE_S = 1.5
ZERO_KEY = bytes(32)


class _Stream:
    __slots__ = ("interval_s", "name", "next_s")

    def __init__(self, name: str, rate_hz: float, now_s: float = 0.0) -> None:
        self.name = name
        self.interval_s = 1.0 / rate_hz if rate_hz > 0 else math.inf
        self.next_s = now_s


class MavlinkServer:
    def __init__(
        self,
        links: list[MavlinkLink],
        dialect: AutopilotDialect,
        core: AutopilotCore,
        estimator: Estimator,
        peers: Peers,
        mavlink_module: ModuleType,
        signing_key: bytes | None = None,
    ) -> None:
        self.links = links
        self.dialect = dialect
        self.core = core
        self.est = estimator
        self.peers = peers
        self.m = mavlink_module
        self._now_s = 0.0
        self._overrides: list[dict[str, float]] = [{} for _ in links]
        self._streams: list[dict[str, _Stream]] = [{} for _ in links]
        self._builders = {
            "HEARTBEAT": self._heartbeat,
            "SYS_STATUS": self._sys_status,
            "EXTENDED_SYS_STATE": self._extended_sys_state,
            "ATTITUDE": self._attitude,
            "ATTITUDE_QUATERNION": self._attitude_quaternion,
            "LOCAL_POSITION_NED": self._local_position,
            "GLOBAL_POSITION_INT": self._global_position,
            "HOME_POSITION": self._home_position,
            "GPS_GLOBAL_ORIGIN": self._gps_global_origin,
            "GPS_RAW_INT": self._gps_raw_int,
            "VFR_HUD": self._vfr_hud,
            "BATTERY_STATUS": self._battery_status,
            "ESTIMATOR_STATUS": self._estimator_status,
            "EKF_STATUS_REPORT": self._ekf_status_report,
            "AUTOPILOT_VERSION": self._autopilot_version,
        }
        self.signing_key = signing_key
        self._reboot_at_s: float | None = None
        self._boot_at_s: float | None = None
        self.commands_received = 0
        self.boots = 0
        self._apply_signing()
        self._rebuild_streams()

    # ------------------------------------------------------------------ streams
    def _rebuild_streams(self) -> None:
        for i in range(len(self.links)):
            rates = self.dialect.default_rates_hz(i)
            rates.update(self._overrides[i])
            old = self._streams[i]
            self._streams[i] = {
                n: old[n]
                if n in old and old[n].interval_s == (1.0 / r if r > 0 else math.inf)
                else _Stream(n, r, self._now_s)
                for n, r in rates.items()
                if r > 0 and n in self._builders
            }

    def stream_rate_hz(self, link_index: int, name: str) -> float:
        s = self._streams[link_index].get(name)
        return 0.0 if s is None or s.interval_s == math.inf else 1.0 / s.interval_s

    # ------------------------------------------------------------------ loop
    @property
    def rebooting(self) -> bool:
        return self._boot_at_s is not None

    def step(self, now_s: float) -> None:
        """Incoming messages, flavour timeouts, then the telemetry streams that are due."""
        self.service_incoming(now_s)
        if self._reboot_at_s is not None and now_s >= self._reboot_at_s:
            self._reboot_at_s = None
            self._boot_at_s = now_s + REBOOT_SILENCE_S
            log.info("rebooting")
        if self._boot_at_s is not None:
            if now_s < self._boot_at_s:
                return
            self._boot(now_s)
        for text in self.dialect.update(now_s):
            self.statustext(text, self.m.MAV_SEVERITY_WARNING)
        announce = getattr(self.dialect, "announce", None)
        if announce:
            for name in announce:
                self._send_all(name)
            announce.clear()
        for i, link in enumerate(self.links):
            for s in self._streams[i].values():
                if now_s >= s.next_s:
                    s.next_s = max(s.next_s + s.interval_s, now_s)
                    msg = self._builders[s.name]()
                    if msg is not None:
                        link.send(msg)

    def send_step_marker(self, now_s: float) -> None:
        """``--lockstep``: ``SYSTEM_TIME`` with this step's time, after everything else the
        step sent: a follower that has read it has read the whole step
        (:mod:`rhtl.lockstep`). ``time_boot_ms`` is the step time rounded to the ms."""
        if self.rebooting:
            return
        msg = self.m.MAVLink_system_time_message(0, round(now_s * 1000.0) & 0xFFFFFFFF)
        for link in self.links:
            link.send(msg)

    def _boot(self, now_s: float) -> None:
        self._boot_at_s = None
        self.boots += 1
        self.dialect.boot(now_s)
        self.peers.by_id.clear()
        self._overrides = [{} for _ in self.links]
        self._streams = [{} for _ in self.links]
        self._apply_signing()
        self._rebuild_streams()
        self.statustext("Booted (reboot on request)", self.m.MAV_SEVERITY_INFO)

    def _send_all(self, name: str) -> None:
        msg = self._builders[name]()
        if msg is not None:
            for link in self.links:
                link.send(msg)

    def service_incoming(self, now_s: float) -> None:
        """Read and answer what has arrived (also called between physics steps, so a command
        is answered at once rather than at the next step)."""
        self._now_s = now_s
        for i, link in enumerate(self.links):
            for msg in link.poll(now_s):
                if self.rebooting:
                    continue
                try:
                    self._handle(i, link, msg)
                except Exception:  # a malformed message must not stop the vehicle
                    log.exception("error handling %s", msg.get_type())

    def statustext(self, text: str, severity: int) -> None:
        if self.rebooting:
            return
        msg = self.m.MAVLink_statustext_message(
            severity, text[:50].encode("ascii", "replace"), 0, 0
        )
        for link in self.links:
            link.send(msg)

    # ------------------------------------------------------------------ signing
    def _apply_signing(self) -> None:
        for i, link in enumerate(self.links):
            link.configure_signing(self.signing_key, self._unsigned_policy(i))

    def _unsigned_policy(self, link_index: int) -> Callable[[int], bool]:
        return lambda msg_id: self.dialect.accepts_unsigned(link_index, msg_id)

    def _setup_signing(self, msg: Any) -> None:
        if int(msg.target_system) not in (0, self.dialect.sysid):
            return
        key = bytes(msg.secret_key)
        disable = key == ZERO_KEY and int(msg.initial_timestamp) == 0
        result, text = self.dialect.setup_signing(
            bool(getattr(msg, "_signed", False)), self.signing_key is not None, disable
        )
        if result != self.m.MAV_RESULT_ACCEPTED:
            if text:
                self.statustext(text, self.m.MAV_SEVERITY_WARNING)
            return
        self.signing_key = None if disable else key
        self._apply_signing()
        for link in self.links:
            sig = link.mav.signing
            sig.timestamp = max(int(sig.timestamp or 0), int(msg.initial_timestamp))
        if text:
            self.statustext(text, self.m.MAV_SEVERITY_INFO)

    # ------------------------------------------------------------------ incoming
    def _handle(self, link_index: int, link: MavlinkLink, msg: Any) -> None:
        t = msg.get_type()
        now = self._now_s
        d = self.dialect
        if t == "HEARTBEAT":
            if (msg.get_srcSystem(), msg.get_srcComponent()) != (self.dialect.sysid, 1):
                self.peers.heartbeat(msg.get_srcSystem(), msg.get_srcComponent(), msg.type, now)
        elif t in ("COMMAND_LONG", "COMMAND_INT"):
            self._command(link_index, link, msg)
        elif t == "SET_POSITION_TARGET_LOCAL_NED":
            text = d.handle_setpoint(msg, now)
            if text:
                self.statustext(text, self.m.MAV_SEVERITY_CRITICAL)
        elif t == "SET_MODE":
            if msg.target_system in (0, self.dialect.sysid):
                result, text = d.handle_set_mode(msg.base_mode, msg.custom_mode, now)
                if text:
                    self.statustext(
                        text, self.m.MAV_SEVERITY_WARNING if result else self.m.MAV_SEVERITY_INFO
                    )
        elif t in ("VISION_POSITION_ESTIMATE", "ODOMETRY", "ATT_POS_MOCAP",
                   "VISION_SPEED_ESTIMATE", "VICON_POSITION_ESTIMATE"):  # fmt: skip
            text = d.handle_vision(msg, now)
            if text:
                self.statustext(text, self.m.MAV_SEVERITY_CRITICAL)
        elif t == "SET_GPS_GLOBAL_ORIGIN":
            if d.handle_set_gps_global_origin(msg, now):
                self._send_all("GPS_GLOBAL_ORIGIN")
        elif t == "SETUP_SIGNING":
            self._setup_signing(msg)
        elif t == "REQUEST_DATA_STREAM":
            self._request_data_stream(link_index, msg)
        elif t == "TIMESYNC":
            if msg.tc1 == 0:
                link.send(self.m.MAVLink_timesync_message(int(now * 1e9), msg.ts1))
        elif t == "MISSION_REQUEST_LIST":
            if msg.target_system in (0, self.dialect.sysid):  # no mission storage: an empty plan
                link.send(
                    self.m.MAVLink_mission_count_message(
                        msg.get_srcSystem(), msg.get_srcComponent(), 0,
                        getattr(msg, "mission_type", 0),
                    )
                )  # fmt: skip
        elif t == "PARAM_REQUEST_LIST":
            if msg.target_system in (0, self.dialect.sysid):
                for name in d.params.names():
                    link.send(self._param_value(name))
        elif t == "PARAM_REQUEST_READ":
            if msg.target_system in (0, self.dialect.sysid):
                name = _param_id(msg.param_id)
                p = (
                    d.params.by_index(msg.param_index)
                    if msg.param_index >= 0
                    else d.params.get(name)
                )
                if p is not None:
                    link.send(self._param_value(p.name))
        elif t == "PARAM_SET" and msg.target_system in (0, self.dialect.sysid):
            p = d.params.set_from_wire(_param_id(msg.param_id), msg.param_value, msg.param_type)
            if p is not None:
                for lk in self.links:
                    lk.send(self._param_value(p.name))
                if p.name.startswith("SR"):
                    self._rebuild_streams()
            else:
                self.statustext(
                    f"Unknown parameter {_param_id(msg.param_id)}", self.m.MAV_SEVERITY_WARNING
                )

    def _request_data_stream(self, link_index: int, msg: Any) -> None:
        groups = self.dialect.data_stream_groups()
        if not groups or msg.target_system not in (0, self.dialect.sysid):
            return  # PX4 ignores REQUEST_DATA_STREAM
        sid = int(msg.req_stream_id)
        rate = float(msg.req_message_rate) if msg.start_stop else 0.0
        chosen = list(groups) if sid == self.m.MAV_DATA_STREAM_ALL else [sid]
        for g in chosen:
            for name in groups.get(g, ()):
                self._overrides[link_index][name] = rate
        self._rebuild_streams()

    def _param_value(self, name: str) -> Any:
        table = self.dialect.params
        p = table.get(name)
        assert p is not None
        value, ptype = table.encode(p)
        return self.m.MAVLink_param_value_message(
            name.encode("ascii"), value, ptype, len(table), table.index(name)
        )

    def _command(self, link_index: int, link: MavlinkLink, msg: Any) -> None:
        routed = self.dialect.commands_for_us(int(msg.target_system), int(msg.target_component))
        cmd = int(msg.command)
        if routed is not None:
            if routed[0] >= 0:
                self._ack(link, msg, cmd, routed[0])
            return
        self.commands_received += 1
        if msg.get_type() == "COMMAND_INT":
            params = (msg.param1, msg.param2, msg.param3, msg.param4,
                      msg.x / 1e7, msg.y / 1e7, msg.z)  # fmt: skip
        else:
            params = (msg.param1, msg.param2, msg.param3, msg.param4,
                      msg.param5, msg.param6, msg.param7)  # fmt: skip
        try:
            result, text = self._generic_command(link_index, link, cmd, params)
            if result is None:
                handled = self.dialect.handle_command(cmd, params, self._now_s)
                result, text = (
                    handled if handled is not None else (self.m.MAV_RESULT_UNSUPPORTED, None)
                )
        except (ValueError, TypeError, OverflowError) as exc:  # malformed parameters
            log.warning("command %d with parameters %s: %s", cmd, params, exc)
            result, text = self.m.MAV_RESULT_DENIED, f"Command {cmd}: bad parameters"
        self._ack(link, msg, cmd, result)
        if text:
            sev = (
                self.m.MAV_SEVERITY_INFO
                if result == self.m.MAV_RESULT_ACCEPTED
                else self.m.MAV_SEVERITY_WARNING
            )
            self.statustext(text, sev)

    def _ack(self, link: MavlinkLink, msg: Any, cmd: int, result: int) -> None:
        link.send(
            self.m.MAVLink_command_ack_message(
                cmd, result, 0, 0, msg.get_srcSystem(), msg.get_srcComponent()
            )
        )

    def _generic_command(
        self, link_index: int, link: MavlinkLink, cmd: int, p: tuple[float, ...]
    ) -> tuple[int | None, str | None]:
        m = self.m
        if cmd in (m.MAV_CMD_REQUEST_MESSAGE, m.MAV_CMD_GET_HOME_POSITION):
            msg_id = (
                param_int(p[0], -1)
                if cmd == m.MAV_CMD_REQUEST_MESSAGE
                else m.MAVLINK_MSG_ID_HOME_POSITION
            )
            name = self._message_name(msg_id)
            out = self._builders[name]() if name in self._builders else None
            if out is None:
                return m.MAV_RESULT_DENIED, None
            link.send(out)
            return m.MAV_RESULT_ACCEPTED, None
        if cmd == m.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES:
            link.send(self._autopilot_version())
            return m.MAV_RESULT_ACCEPTED, None
        if cmd == m.MAV_CMD_SET_MESSAGE_INTERVAL:
            name = self._message_name(param_int(p[0], -1))
            if name is not None and name not in self._builders:
                name = None  # a message this SITL does not emulate counts as unknown
            result, rate = self.dialect.interval_request(name, p[1], p[2], link_index)
            if rate is not None and name is not None:
                self._overrides[link_index][name] = rate
                self._rebuild_streams()
            return result, None
        if cmd == m.MAV_CMD_GET_MESSAGE_INTERVAL:
            name = self._message_name(param_int(p[0], -1))
            if name is None or name not in self._builders:
                return m.MAV_RESULT_DENIED, None
            hz = self.stream_rate_hz(link_index, name)
            link.send(
                m.MAVLink_message_interval_message(param_int(p[0]), int(1e6 / hz) if hz > 0 else -1)
            )
            return m.MAV_RESULT_ACCEPTED, None
        if cmd == m.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN:
            if param_int(p[0]) != 1:
                return m.MAV_RESULT_UNSUPPORTED, None
            if self.core.armed:
                return m.MAV_RESULT_DENIED, "Reboot denied: disarm first"
            self._reboot_at_s = self._now_s + 0.1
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
        present, enabled, healthy = self.dialect.sys_status_bits()
        return self.m.MAVLink_sys_status_message(
            present, enabled, healthy, 250, 16800, -1, 100, 0, 0, 0, 0, 0, 0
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

    def _q_ned_frd(self) -> tuple[float, float, float, float]:
        return quat_enu_flu_to_ned_frd(tuple(self.core.vehicle.state.q_enu_flu_wxyz))

    def _attitude(self) -> Any:
        if not self.est.attitude_valid:
            return None
        roll, pitch, yaw = quat_to_euler(self._q_ned_frd())
        p, q_, r = self._rates_frd()
        return self.m.MAVLink_attitude_message(self._time_boot_ms(), roll, pitch, yaw, p, q_, r)

    def _attitude_quaternion(self) -> Any:
        if not self.est.attitude_valid:
            return None
        p, q_, r = self._rates_frd()
        return self.m.MAVLink_attitude_quaternion_message(
            self._time_boot_ms(), *self._q_ned_frd(), p, q_, r, [0.0, 0.0, 0.0, 0.0]
        )

    def _local_position(self) -> Any:
        e = self.est
        if not e.local_xy_valid or (self.dialect.name == "ardupilot" and e.origin is None):
            return None
        s = self.core.vehicle.state
        x, y, z = e.local_ned_m(s.pos_enu_m)
        vx, vy, vz = enu_to_ned(tuple(s.vel_enu_mps))
        return self.m.MAVLink_local_position_ned_message(self._time_boot_ms(), x, y, z, vx, vy, vz)

    def _global_position(self) -> Any:
        if not self.est.global_valid:
            return None
        s = self.core.vehicle.state
        g = self.est.geodetic(s.pos_enu_m)
        assert g is not None
        lat, lon, alt = g
        home = self.dialect.home
        rel = alt - (home.geo.alt_amsl_m if home is not None else self.est.origin.alt_amsl_m)  # type: ignore[union-attr]
        vx, vy, vz = enu_to_ned(tuple(s.vel_enu_mps))
        hdg = math.degrees(quat_to_euler(self._q_ned_frd())[2]) % 360.0
        return self.m.MAVLink_global_position_int_message(
            self._time_boot_ms(), round(lat * 1e7), round(lon * 1e7), round(alt * 1000),
            round(rel * 1000), round(vx * 100), round(vy * 100), round(vz * 100),
            round(hdg * 100) % 36000,
        )  # fmt: skip

    def _home_position(self) -> Any:
        home = self.dialect.home
        if home is None:
            return None
        x, y, z = self.est.local_ned_m(home.pos_enu_m)
        g = home.geo
        return self.m.MAVLink_home_position_message(
            round(g.lat_deg * 1e7), round(g.lon_deg * 1e7), round(g.alt_amsl_m * 1000),
            x, y, z, [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0, int(self._now_s * 1e6),
        )  # fmt: skip

    def _gps_global_origin(self) -> Any:
        o = self.est.origin
        if o is None:
            return None
        return self.m.MAVLink_gps_global_origin_message(
            round(o.lat_deg * 1e7), round(o.lon_deg * 1e7), round(o.alt_amsl_m * 1000),
            int(self._now_s * 1e6),
        )  # fmt: skip

    def _gps_raw_int(self) -> Any:
        m = self.m
        t_us = int(self._now_s * 1e6)
        if not self.est.gps_fix:  # indoors: the receiver is there, without a fix
            return m.MAVLink_gps_raw_int_message(
                t_us, m.GPS_FIX_TYPE_NO_FIX, 0, 0, 0, 65535, 65535, 65535, 65535, 0
            )
        s = self.core.vehicle.state
        d = s.pos_enu_m - self.est.start_enu_m
        o = self.est.true_origin
        lat, lon = o.lat_lon_deg(float(d[1]), float(d[0]))
        ve, vn = float(s.vel_enu_mps[0]), float(s.vel_enu_mps[1])
        cog = math.degrees(math.atan2(ve, vn)) % 360.0
        return m.MAVLink_gps_raw_int_message(
            t_us, m.GPS_FIX_TYPE_3D_FIX, round(lat * 1e7), round(lon * 1e7),
            round((o.alt_amsl_m + float(d[2])) * 1000), 80, 120, round(math.hypot(ve, vn) * 100),
            round(cog * 100) % 36000, 12,
        )  # fmt: skip

    def _vfr_hud(self) -> Any:
        s = self.core.vehicle.state
        ve, vn, vu = (float(v) for v in s.vel_enu_mps)
        heading = round(math.degrees(quat_to_euler(self._q_ned_frd())[2])) % 360
        g = self.est.geodetic(s.pos_enu_m)
        alt = g[2] if g is not None else float(s.pos_enu_m[2] - self.core.ground_z_m)
        thrust = float(sum(s.rotor_thrust_n))
        throttle = round(100 * thrust / self.core.vehicle.params.max_total_thrust_n)
        speed = math.hypot(ve, vn)
        return self.m.MAVLink_vfr_hud_message(speed, speed, heading, throttle, alt, vu)

    def _battery_status(self) -> Any:
        cells = [4200] * 4 + [65535] * 6
        return self.m.MAVLink_battery_status_message(
            0, self.m.MAV_BATTERY_FUNCTION_ALL, self.m.MAV_BATTERY_TYPE_LIPO, 2500, cells,
            -1, -1, -1, 100,
        )  # fmt: skip

    def _estimator_status(self) -> Any:
        if self.dialect.name != "px4":
            return None
        ok = self.est.local_xy_valid
        return self.m.MAVLink_estimator_status_message(
            int(self._now_s * 1e6), self.dialect.estimator_flags(), 0.1, 0.1 if ok else 1.5,
            0.1, 0.0, 0.0, 0.0, 0.02 if ok else 99.0, 0.02,
        )  # fmt: skip

    def _ekf_status_report(self) -> Any:
        if self.dialect.name != "ardupilot" or not hasattr(
            self.m, "MAVLink_ekf_status_report_message"
        ):
            return None
        ok = self.est.local_xy_valid
        return self.m.MAVLink_ekf_status_report_message(
            self.dialect.estimator_flags(), 0.05, 0.05 if ok else 1.2, 0.05, 0.05, 0.0, 0.0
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
            sw = (1 << 24) | (15 << 16) | (0 << 8) | 255  # PX4 1.15.0 official
        else:
            caps |= m.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST
            sw = (4 << 24) | (5 << 16) | (7 << 8) | 255  # ArduCopter 4.5.7 official
        return m.MAVLink_autopilot_version_message(
            caps, sw, 0, 0, 0, bytes(8), bytes(8), bytes(8), 0, 0, 0x52485443, [0] * 18
        )


def _param_id(raw: Any) -> str:
    if isinstance(raw, bytes):
        raw = raw.decode("ascii", "replace")
    return str(raw).split("\x00", 1)[0]
