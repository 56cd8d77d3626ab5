"""ArduPilot (Copter 4.5/4.6) flavour: modes, commands, GUIDED rules, vision, origin/home,
failsafes, streams, signing.

Every rule names the ArduPilot function it comes from (``ArduCopter/``, ``libraries/``).

* Modes: ``custom_mode`` is the Copter mode number; the vehicle boots in STABILIZE.
  ``Copter::set_mode`` refuses a mode that ``requires_GPS()`` without ``position_ok()``
  ("Mode change failed: requires position"); GUIDED, LOITER, RTL and BRAKE require it;
  ``ModeRTL::init`` needs a home. Refusals are FAILED.
* Arming (``AP_Arming_Copter``): the mode must allow arming (``Mode::allows_arming``: not
  LAND, RTL or BRAKE); ``mandatory_gps_checks``: a mode that requires GPS needs a position
  ("PreArm: Need Position Estimate"), whatever ``ARMING_CHECK`` says.
* Take-off (``GCS_MAVLINK_Copter::handle_MAV_CMD_NAV_TAKEOFF`` → ``Mode::do_user_takeoff``):
  armed, landed, GUIDED, param7 metres above home above the current height, and
  ``ModeGuided::do_user_takeoff_start`` converts the target to an altitude above the EKF
  origin — without an origin the take-off FAILS.
* Vision (``GCS_MAVLINK::handle_odometry``): only ``frame_id`` LOCAL_FRD with
  ``child_frame_id`` BODY_FRD; anything else (LOCAL_NED included) is silently dropped.
  VISION_POSITION_ESTIMATE and ATT_POS_MOCAP are accepted. Nothing is used unless
  ``VISO_TYPE`` is MAVLink (1, needs a reboot: ``AP_VisualOdom``); EKF3 fuses it per
  ``EK3_SRC1_POSXY/VELXY/POSZ/VELZ/YAW`` = 6 (ExternalNav, ``AP_NavEKF_Source``). Vision is
  unhealthy 300 ms after the last sample (``AP_VISUALODOM_TIMEOUT_MS``); the EKF failsafe
  follows after one more second of bad variances (``Copter::ekf_check``,
  ``EKF_CHECK_ITERATIONS_MAX`` 10 at 10 Hz) and does ``FS_EKF_ACTION`` (1 Land).
* Origin and home (``GCS_MAVLINK::handle_set_gps_global_origin`` → ``set_ekf_origin``):
  refused while the EKF is not initialised, when an origin exists, or while GNSS is the
  position source; on success GPS_GLOBAL_ORIGIN is sent. ``Copter::update_home_from_EKF``
  then sets home by itself while disarmed; DO_SET_HOME needs the origin. LOCAL_POSITION_NED
  needs the origin (``get_relative_position_NED_origin``), GLOBAL_POSITION_INT a position.
* Set points (``handle_message_set_position_target_local_ned``): only in GUIDED; frames
  LOCAL_NED, LOCAL_OFFSET_NED, BODY_NED, BODY_OFFSET_NED; any other frame, a NaN or absurd
  velocity or an unsupported type_mask stops the vehicle (``mode_guided.init(true)``).
  ``GUID_TIMEOUT`` (3 s) without a velocity target zeroes it (hover), still in GUIDED.
* GCS failsafe (``Copter::failsafe_gcs_check``): only once a GCS — a heartbeat from
  ``SYSID_MYGCS`` (``GCS::sysid_is_gcs``) — was seen; ``FS_GCS_ENABLE`` (default 0 =
  disabled) acts after ``FS_GCS_TIMEOUT``: 1 RTL (climbs to ``RTL_ALT``, 15 m by default),
  5 Land, 7 Brake ... (``failsafe_gcs_on_event``; RTL without a home lands). Landed, it
  disarms.
* Streams (``GCS_MAVLink_Parameters.cpp``): every ``SRn_*`` rate defaults to 0, so only
  HEARTBEAT is sent until a GCS asks (REQUEST_DATA_STREAM groups or
  MAV_CMD_SET_MESSAGE_INTERVAL: param3 ≠ 0 or an unknown message DENIED, 0 restores the
  default, −1 stops, ``handle_command_set_message_interval``).
* Signing (``GCS_Signing.cpp``): once a key is set, unsigned packets are refused except on
  the first channel (``MAVLINK_COMM_0``, USB: always accepted) and RADIO/RADIO_STATUS;
  SETUP_SIGNING is refused while armed; an all-zero key clears signing.
* Parameters travel as floats (PARAM_ENCODE_C_CAST).
"""

from __future__ import annotations

import logging
import math
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from sitl.autopilot import ArmRefused, AutopilotCore
from sitl.controller import FlightTarget
from sitl.dialect import Home, Peers, Result, home_here, param_int, setpoint_to_target
from sitl.estimator import Estimator, EstimatorConfig, GeodeticOrigin
from sitl.params import Param, ParamTable
from sitl.px4_dialect import estimator_status_flags

log = logging.getLogger(__name__)

STABILIZE, ALT_HOLD, GUIDED, LOITER, RTL, LAND, BRAKE = 0, 2, 4, 5, 6, 9, 17
MODE_NAMES = {
    STABILIZE: "STABILIZE", ALT_HOLD: "ALT_HOLD", GUIDED: "GUIDED", LOITER: "LOITER",
    RTL: "RTL", LAND: "LAND", BRAKE: "BRAKE",
}  # fmt: skip
REQUIRES_GPS = (GUIDED, LOITER, RTL, BRAKE)
NOT_ARMABLE = (LAND, RTL, BRAKE)
FORCE_MAGIC = 21196
SOURCE_EXTERNAL_NAV, SOURCE_GPS, SOURCE_COMPASS, SOURCE_GPS_COMPASS = 6, 3, 1, 3
_SETPOINT_FRAMES = (
    mavlink.MAV_FRAME_LOCAL_NED,
    mavlink.MAV_FRAME_LOCAL_OFFSET_NED,
    mavlink.MAV_FRAME_BODY_NED,
    mavlink.MAV_FRAME_BODY_OFFSET_NED,
)
# SRn_* parameter -> REQUEST_DATA_STREAM id -> the emulated messages of that group
STREAM_GROUPS: dict[str, tuple[int, tuple[str, ...]]] = {
    "EXT_STAT": (mavlink.MAV_DATA_STREAM_EXTENDED_STATUS, ("SYS_STATUS", "GPS_RAW_INT")),
    "POSITION": (mavlink.MAV_DATA_STREAM_POSITION, ("GLOBAL_POSITION_INT", "LOCAL_POSITION_NED")),
    "EXTRA1": (mavlink.MAV_DATA_STREAM_EXTRA1, ("ATTITUDE",)),
    "EXTRA2": (mavlink.MAV_DATA_STREAM_EXTRA2, ("VFR_HUD",)),
    "EXTRA3": (mavlink.MAV_DATA_STREAM_EXTRA3, ("EKF_STATUS_REPORT", "BATTERY_STATUS")),
}
# messages sent on request or by interval only (no group)
ON_REQUEST = ("HOME_POSITION", "GPS_GLOBAL_ORIGIN", "EXTENDED_SYS_STATE", "ATTITUDE_QUATERNION")
# FS_GCS_ENABLE -> the action this vehicle can take (SmartRTL has no recorded path here)
GCS_FS_ACTIONS = {1: RTL, 2: RTL, 3: RTL, 4: LAND, 5: LAND, 6: RTL, 7: BRAKE}


def _params() -> list[Param]:
    """Defaults from ArduCopter ``Parameters.cpp`` and the libraries' ``@Param`` tables
    (``AP_VisualOdom``, ``AP_NavEKF_Source``, ``GCS_MAVLink_Parameters``, ``AP_Arming``)."""
    params = [
        Param("VISO_TYPE", 0, is_int=True, minimum=0, maximum=3, reboot_required=True),
        Param("VISO_DELAY_MS", 10, is_int=True, minimum=0, maximum=250),
        Param("EK3_SRC1_POSXY", SOURCE_GPS, is_int=True, minimum=0, maximum=6),
        Param("EK3_SRC1_VELXY", SOURCE_GPS, is_int=True, minimum=0, maximum=7),
        Param("EK3_SRC1_POSZ", 1, is_int=True, minimum=0, maximum=6),
        Param("EK3_SRC1_VELZ", SOURCE_GPS, is_int=True, minimum=0, maximum=6),
        Param("EK3_SRC1_YAW", SOURCE_COMPASS, is_int=True, minimum=0, maximum=8),
        Param("GUID_TIMEOUT", 3.0, minimum=0.1, maximum=5.0),
        Param("FS_GCS_ENABLE", 0, is_int=True, minimum=0, maximum=7),
        Param("FS_GCS_TIMEOUT", 5.0, minimum=2.0, maximum=120.0),
        Param("FS_EKF_ACTION", 1, is_int=True, minimum=1, maximum=3),
        Param("FS_EKF_THRESH", 0.8, minimum=0.0, maximum=1.0),
        Param("ARMING_CHECK", 1, is_int=True, minimum=0, maximum=2**21),
        Param("SYSID_MYGCS", 255, is_int=True, minimum=1, maximum=255),
        Param("SYSID_THISMAV", 1, is_int=True, minimum=1, maximum=255),
        Param("RTL_ALT", 1500, is_int=True, minimum=30, maximum=300000),
        Param("PILOT_TKOFF_ALT", 0, is_int=True, minimum=0, maximum=1000),
        Param("WPNAV_SPEED_UP", 250.0, minimum=10.0, maximum=1000.0),
        Param("LAND_SPEED", 50, is_int=True, minimum=30, maximum=200),
        Param("DISARM_DELAY", 10, is_int=True, minimum=0, maximum=127),
    ]
    for link in (0, 1):
        params += [
            Param(f"SR{link}_{g}", 0, is_int=True, minimum=0, maximum=50) for g in STREAM_GROUPS
        ]
    return params


class ArduPilotDialect:
    name = "ardupilot"
    mav_autopilot = mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA

    def __init__(self, core: AutopilotCore, estimator: Estimator, peers: Peers) -> None:
        self.core = core
        self.est = estimator
        self.peers = peers
        self.params = ParamTable(_params(), int_bytewise=False)
        st = core.settings
        for name, fn in (
            ("WPNAV_SPEED_UP", lambda v: setattr(st, "takeoff_speed_mps", v / 100.0)),
            ("LAND_SPEED", lambda v: setattr(st, "land_speed_mps", v / 100.0)),
            ("DISARM_DELAY", lambda v: setattr(st, "disarm_preflight_s", v if v > 0 else math.inf)),
        ):  # fmt: skip
            param = self.params.get(name)
            assert param is not None
            param.on_set = fn
            fn(param.active)
        # the estimator's sources follow their parameters at once (reboot-required ones
        # change their active value only at boot)
        self.params.on_change = self._reconfigure_estimator
        self.mode = STABILIZE
        self.home: Home | None = None
        self.last_velocity_target_s: float | None = None
        self._stopped = False
        self._gcs_failsafe = False
        self._ekf_bad_since_s: float | None = None
        self._ekf_failsafe = False
        self._pending: list[str] = []
        self.announce: list[str] = []  # messages the server sends once, now
        self.now_s = 0.0
        core.listeners.append(self._on_core_event)
        self.boot(0.0)

    def boot(self, now_s: float) -> None:
        self.params.reboot()
        self.est.reset(now_s)
        self.est.config = self._estimator_config()
        self.mode = STABILIZE
        self.home = None
        self.last_velocity_target_s = None
        self._gcs_failsafe = self._ekf_failsafe = False
        self._ekf_bad_since_s = None

    def _reconfigure_estimator(self) -> None:
        self.est.config = self._estimator_config()

    def _estimator_config(self) -> EstimatorConfig:
        p = self.params
        viso = p.int_value("VISO_TYPE") == 1
        yaw = p.int_value("EK3_SRC1_YAW")
        return EstimatorConfig(
            ev_pos=viso and p.int_value("EK3_SRC1_POSXY") == SOURCE_EXTERNAL_NAV,
            ev_yaw=viso and yaw == SOURCE_EXTERNAL_NAV,
            ev_hgt=viso and p.int_value("EK3_SRC1_POSZ") == SOURCE_EXTERNAL_NAV,
            gps_pos=p.int_value("EK3_SRC1_POSXY") == SOURCE_GPS,
            mag_yaw=yaw in (SOURCE_COMPASS, SOURCE_GPS_COMPASS),
            ev_timeout_s=0.3,  # AP_VISUALODOM_TIMEOUT_MS
            no_aid_timeout_s=1.0,  # ekf_check: 1 s of bad variances
        )

    # ----------------------------------------------------------------- modes
    def heartbeat_modes(self) -> tuple[int, int]:
        base = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | mavlink.MAV_MODE_FLAG_STABILIZE_ENABLED
        if self.mode == GUIDED:
            base |= mavlink.MAV_MODE_FLAG_GUIDED_ENABLED
        if self.core.armed:
            base |= mavlink.MAV_MODE_FLAG_SAFETY_ARMED
        return base, self.mode

    def mode_name(self) -> str:
        return MODE_NAMES.get(self.mode, f"mode {self.mode}")

    def _enter(self, mode: int, now_s: float) -> Result:
        """Copter::set_mode."""
        core = self.core
        if mode not in MODE_NAMES:
            return mavlink.MAV_RESULT_UNSUPPORTED, f"Mode {mode} not emulated"
        if mode in REQUIRES_GPS and not core.position_valid():
            return mavlink.MAV_RESULT_FAILED, "Mode change failed: requires position"
        if mode == RTL and self.home is None:
            return mavlink.MAV_RESULT_FAILED, "Mode change failed: RTL needs a home"
        if mode == STABILIZE and core.in_air:
            return mavlink.MAV_RESULT_FAILED, "STABILIZE needs a pilot: refused in flight"
        self.mode = mode
        if mode == LAND:
            core.land()
        elif mode == RTL:
            assert self.home is not None
            core.rtl(self.home.pos_enu_m, self.params.value("RTL_ALT") / 100.0)
        elif mode == ALT_HOLD and core.in_air:  # FS_EKF_ACTION 2: no pilot, sticks centred
            core.follow_external(FlightTarget(vel_enu_mps=(0.0, 0.0, 0.0)))
        else:  # GUIDED, LOITER, BRAKE, STABILIZE on the ground: hold where we are
            core.hold()
            self.last_velocity_target_s = None
        return mavlink.MAV_RESULT_ACCEPTED, None

    def handle_set_mode(self, base_mode: int, custom_mode_value: int, now_s: float) -> Result:
        if not base_mode & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            return mavlink.MAV_RESULT_UNSUPPORTED, "Only custom modes are supported"
        return self._enter(int(custom_mode_value), now_s)

    # ----------------------------------------------------------------- commands
    def _arm_check(self) -> str | None:
        if self.mode in NOT_ARMABLE:
            return "Arm: Mode not armable"
        if self.mode in REQUIRES_GPS and not self.core.position_valid():
            return "PreArm: Need Position Estimate"
        return None

    def arm_check_passes(self) -> bool:
        return self._arm_check() is None

    def handle_command(self, command: int, p: tuple[float, ...], now_s: float) -> Result | None:
        core = self.core
        if command == mavlink.MAV_CMD_COMPONENT_ARM_DISARM:
            if param_int(p[0]) == 1:
                if core.armed:
                    return mavlink.MAV_RESULT_ACCEPTED, None
                reason = self._arm_check()
                if reason is not None:
                    return mavlink.MAV_RESULT_FAILED, reason
                core.arm()
                return mavlink.MAV_RESULT_ACCEPTED, None
            try:
                core.disarm(force=param_int(p[1]) == FORCE_MAGIC)
            except ArmRefused as exc:
                return mavlink.MAV_RESULT_FAILED, str(exc)
            return mavlink.MAV_RESULT_ACCEPTED, None
        if command == mavlink.MAV_CMD_NAV_TAKEOFF:
            return self._takeoff(p[6])
        if command == mavlink.MAV_CMD_NAV_LAND:
            return self._enter(LAND, now_s)
        if command == mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH:
            return self._enter(RTL, now_s)
        if command == mavlink.MAV_CMD_DO_SET_MODE:
            return self.handle_set_mode(param_int(p[0]), param_int(p[1]), now_s)
        if command == mavlink.MAV_CMD_DO_SET_HOME:
            return self._set_home(p)
        return None

    def _takeoff(self, alt_m: float) -> Result:
        core = self.core
        if not core.armed or core.in_air or self.mode != GUIDED:
            return mavlink.MAV_RESULT_FAILED, "Takeoff needs GUIDED, armed and landed"
        height = alt_m if math.isfinite(alt_m) else self.params.value("PILOT_TKOFF_ALT") / 100.0
        if height <= 0.0:
            return mavlink.MAV_RESULT_FAILED, f"Takeoff altitude {height:.2f} m not above home"
        if self.est.origin is None:  # ModeGuided::do_user_takeoff_start: ABOVE_ORIGIN fails
            return mavlink.MAV_RESULT_FAILED, "Takeoff failed: no EKF origin"
        core.takeoff(height)
        return mavlink.MAV_RESULT_ACCEPTED, None

    def _set_home(self, p: tuple[float, ...]) -> Result:
        """MAV_CMD_DO_SET_HOME: param1 1 = here, 0 = param5..7 (absolute); needs the
        origin (Copter::set_home rejects without it)."""
        pos = self.core.vehicle.state.pos_enu_m
        if param_int(p[0]) == 1:
            home = home_here(self.est, pos) if self.est.global_valid else None
        elif (
            param_int(p[0]) == 0
            and self.est.origin is not None
            and all(math.isfinite(x) for x in p[4:7])
        ):
            n, e = self.est.origin.ned_m(p[4], p[5])
            d = self.est.origin.alt_amsl_m - p[6]
            home = Home(self.est.world_enu_m((n, e, d)), GeodeticOrigin(p[4], p[5], p[6]))
        else:
            home = None
        if home is None:
            return mavlink.MAV_RESULT_FAILED, None
        self.home = home
        self.announce.append("HOME_POSITION")
        return mavlink.MAV_RESULT_ACCEPTED, None

    @property
    def sysid(self) -> int:
        """SYSID_THISMAV (ArduPilot's multi-vehicle SITL gives each instance its own)."""
        return self.params.int_value("SYSID_THISMAV")

    def commands_for_us(self, target_system: int, target_component: int) -> Result | None:
        """MAVLink routing: a command for another system is not ours and gets no answer."""
        if target_system in (0, self.sysid):
            return None
        return -1, None

    # ----------------------------------------------------------------- set points, vision
    def handle_setpoint(self, msg: Any, now_s: float) -> str | None:
        if int(msg.target_system) not in (0, self.sysid) or self.mode != GUIDED:
            return None
        frame = int(msg.coordinate_frame)
        if frame not in _SETPOINT_FRAMES:
            self._stop("Guided: unsupported frame, stopping")
            return None
        target = setpoint_to_target(
            msg, self.est.world_enu_m, self.core.yaw_enu_rad(), self.core.vehicle.state.pos_enu_m,
            body=frame in (mavlink.MAV_FRAME_BODY_NED, mavlink.MAV_FRAME_BODY_OFFSET_NED),
            offset=frame == mavlink.MAV_FRAME_LOCAL_OFFSET_NED,
        )  # fmt: skip
        v = [float(msg.vx), float(msg.vy), float(msg.vz)]
        has_p = any(not math.isnan(x) for x in target.pos_enu_m)
        has_v = any(not math.isnan(x) for x in target.vel_enu_mps)
        if has_v and not all(math.isfinite(x) and abs(x) <= 1000.0 for x in v):
            self._stop("Guided: bad velocity, stopping")
            return None
        if not (has_p or has_v):
            self._stop("Guided: unsupported type_mask, stopping")
            return None
        self.last_velocity_target_s = None if has_p else now_s
        self._stopped = False
        if self.core.armed and (self.core.in_air or has_v):
            self.core.follow_external(target)
        else:
            self.core.set_external_target(target)
        return None

    def _stop(self, text: str) -> None:
        """mode_guided.init(true): stop and hold."""
        self.core.hold()
        self.last_velocity_target_s = None
        self._pending.append(text)

    def handle_vision(self, msg: Any, now_s: float) -> str | None:
        if self.params.int_value("VISO_TYPE") != 1:
            return None  # AP_VisualOdom not enabled: the handlers return at once
        kind = msg.get_type()
        if kind == "ODOMETRY":
            if (int(msg.frame_id), int(msg.child_frame_id)) != (
                mavlink.MAV_FRAME_LOCAL_FRD,
                mavlink.MAV_FRAME_BODY_FRD,
            ):
                return None  # handle_odometry drops it silently
        elif kind not in ("VISION_POSITION_ESTIMATE", "ATT_POS_MOCAP", "VICON_POSITION_ESTIMATE"):
            return None
        pos = (float(msg.x), float(msg.y), float(msg.z))
        if all(math.isfinite(v) for v in pos) and (
            self.est.config.ev_pos or self.est.config.ev_yaw
        ):
            self.est.fuse_vision(now_s, "ned", pos, self.core.vehicle.state.pos_enu_m)
        return None

    def handle_set_gps_global_origin(self, msg: Any, now_s: float) -> bool:
        """set_ekf_origin: only an initialised EKF without an origin, not using GNSS."""
        if int(msg.target_system) not in (0, self.sysid):
            return False
        lat, lon, alt = msg.latitude * 1e-7, msg.longitude * 1e-7, msg.altitude * 1e-3
        if not (abs(lat) <= 90 and abs(lon) <= 180) or (lat == 0 and lon == 0):
            return False
        e = self.est
        if not e.tilt_aligned or e.origin is not None or e.aiding == "gps":
            return False
        e.set_origin(GeodeticOrigin(lat, lon, alt))
        return True

    # ----------------------------------------------------------------- the loop
    def update(self, now_s: float) -> list[str]:
        self.now_s = now_s
        core = self.core
        self.est.step(now_s, core.vehicle.state.pos_enu_m)
        if self.home is None and not core.armed and self.est.global_valid:
            self.home = home_here(self.est, core.vehicle.state.pos_enu_m)  # update_home_from_EKF
            self.announce += ["HOME_POSITION", "GPS_GLOBAL_ORIGIN"]
        self._guided_timeout(now_s)
        self._gcs_failsafe_check(now_s)
        self._ekf_check(now_s)
        out, self._pending = self._pending, []
        return out

    def _guided_timeout(self, now_s: float) -> None:
        t = self.last_velocity_target_s
        timeout = self.params.value("GUID_TIMEOUT")
        if self.mode == GUIDED and t is not None and not self._stopped and now_s - t > timeout:
            self._stopped = True
            self.core.hold()
            log.warning("ardupilot: no GUIDED velocity for %.1f s, stopping", timeout)
            self._pending.append("Guided: velocity target timed out, stopping")

    def _gcs_failsafe_check(self, now_s: float) -> None:
        action = self.params.int_value("FS_GCS_ENABLE")
        mygcs = self.params.int_value("SYSID_MYGCS")
        last = self.peers.last_heartbeat_s(lambda peer: peer.sysid == mygcs)
        if action == 0 or last is None:
            return
        if now_s - last < self.params.value("FS_GCS_TIMEOUT"):
            self._gcs_failsafe = False
            return
        if self._gcs_failsafe or not self.core.armed:
            return
        self._gcs_failsafe = True
        self._pending.append("GCS Failsafe")
        if not self.core.in_air:
            self.core.disarm(force=True, reason="GCS failsafe")
            return
        mode = GCS_FS_ACTIONS.get(action, LAND)
        if mode == RTL and self.home is None:
            mode = LAND  # set_mode_RTL_or_land_with_pause
        if self._enter(mode, now_s)[0] != mavlink.MAV_RESULT_ACCEPTED:
            self._enter(LAND, now_s)

    def _ekf_check(self, now_s: float) -> None:
        bad = self.est.attitude_valid and not self.core.position_valid()
        action = self.params.int_value("FS_EKF_ACTION")
        if not bad or self.params.value("FS_EKF_THRESH") <= 0.0:
            self._ekf_failsafe = False
            return
        in_scope = self.mode in REQUIRES_GPS or action == 3
        if self._ekf_failsafe or not in_scope or not (self.core.armed and self.core.in_air):
            return
        self._ekf_failsafe = True
        self._pending.append(
            "EKF Failsafe: changed to LAND Mode"
            if action != 2
            else "EKF Failsafe: changed to ALT_HOLD Mode"
        )
        self._enter(ALT_HOLD if action == 2 else LAND, now_s)

    def _on_core_event(self, event: str, reason: str) -> None:
        if event == "disarmed" and reason != "command":
            self._pending.append(f"Disarmed: {reason}")

    # ----------------------------------------------------------------- streams, status
    def default_rates_hz(self, link_index: int) -> dict[str, float]:
        rates = {"HEARTBEAT": 1.0}  # initialise_message_intervals_from_streamrates
        for group, (_, names) in STREAM_GROUPS.items():
            hz = self.params.value(f"SR{min(link_index, 1)}_{group}")
            for n in names:
                rates[n] = hz
        return rates

    def interval_request(
        self, name: str | None, interval_us: float, param3: float, link_index: int
    ) -> tuple[int, float | None]:
        known = {n for _, names in STREAM_GROUPS.values() for n in names} | set(ON_REQUEST)
        if param3 != 0 or name is None or (name not in known and name != "HEARTBEAT"):
            return mavlink.MAV_RESULT_DENIED, None
        if interval_us < 0:
            return mavlink.MAV_RESULT_ACCEPTED, 0.0
        if interval_us == 0:
            return mavlink.MAV_RESULT_ACCEPTED, self.default_rates_hz(link_index).get(name, 0.0)
        interval_us = min(max(interval_us, 1000.0), 60e6)
        return mavlink.MAV_RESULT_ACCEPTED, 1e6 / interval_us

    def data_stream_groups(self) -> dict[int, tuple[str, ...]]:
        return {sid: names for sid, names in STREAM_GROUPS.values()}

    def accepts_unsigned(self, link_index: int, msg_id: int) -> bool:
        return link_index == 0 or msg_id in (
            mavlink.MAVLINK_MSG_ID_RADIO_STATUS,
            mavlink.MAVLINK_MSG_ID_RADIO,
        )

    def setup_signing(self, signed: bool, key_installed: bool, disable: bool) -> Result:
        if self.core.armed:
            return mavlink.MAV_RESULT_DENIED, "Won't setup signing when armed"
        return (
            mavlink.MAV_RESULT_ACCEPTED,
            "Signing disabled" if disable else "Signing key installed",
        )

    def sys_status_bits(self) -> tuple[int, int, int]:
        """GCS::update_sensor_status_flags + Copter::update_vehicle_sensor_status_flags."""
        m = mavlink
        e = self.est
        sensors = (
            m.MAV_SYS_STATUS_SENSOR_3D_GYRO | m.MAV_SYS_STATUS_SENSOR_3D_ACCEL
            | m.MAV_SYS_STATUS_SENSOR_3D_MAG | m.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
            | m.MAV_SYS_STATUS_SENSOR_GPS | m.MAV_SYS_STATUS_AHRS | m.MAV_SYS_STATUS_SENSOR_BATTERY
            | m.MAV_SYS_STATUS_LOGGING | m.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
            | m.MAV_SYS_STATUS_PREARM_CHECK
        )  # fmt: skip
        control = (
            m.MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL
            | m.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION
            | m.MAV_SYS_STATUS_SENSOR_YAW_POSITION
            | m.MAV_SYS_STATUS_SENSOR_Z_ALTITUDE_CONTROL
            | m.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL
        )
        present = sensors | control
        enabled = sensors | (
            m.MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL
            | m.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION
            | m.MAV_SYS_STATUS_SENSOR_YAW_POSITION
        )
        if self.mode != STABILIZE:
            enabled |= m.MAV_SYS_STATUS_SENSOR_Z_ALTITUDE_CONTROL
        if self.mode in REQUIRES_GPS:
            enabled |= m.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL
        if self.params.int_value("ARMING_CHECK") == 0:
            enabled &= ~m.MAV_SYS_STATUS_PREARM_CHECK
        viso = m.MAV_SYS_STATUS_SENSOR_VISION_POSITION
        if self.params.int_value("VISO_TYPE") != 0:
            present |= viso
            enabled |= viso
        healthy = present
        if not e.gps_fix:
            healthy &= ~m.MAV_SYS_STATUS_SENSOR_GPS
            if e.config.mag_yaw:
                healthy &= ~m.MAV_SYS_STATUS_SENSOR_3D_MAG
        if not e.vision_fresh():
            healthy &= ~viso
        if not e.attitude_valid:
            healthy &= ~m.MAV_SYS_STATUS_AHRS
        if not self.core.position_valid():
            healthy &= ~m.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL
        if not (self.core.armed or self.arm_check_passes()):
            healthy &= ~m.MAV_SYS_STATUS_PREARM_CHECK
        return present, enabled, healthy

    def estimator_flags(self) -> int:
        flags = estimator_status_flags(self.est)
        if not self.est.attitude_valid:
            flags |= mavlink.EKF_UNINITIALIZED
        return flags
