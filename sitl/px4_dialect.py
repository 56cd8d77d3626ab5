"""PX4 flavour: modes, commands, requirements, vision input, origin/home, failsafes, streams.

Every rule names the PX4 function it comes from (PX4-Autopilot ``src/modules/...``; v1.15 to
main). Where the firmware and issue 11's text disagree, the firmware wins and the rule says so.

* Modes (``px4_custom_mode.h``): ``custom_mode = main << 16 | sub << 24``. The vehicle boots
  in Hold (AUTO.LOITER, ``UserModeIntention``). Mode changes are always accepted while
  disarmed; armed, only into a mode that can run (``UserModeIntention::change``).
  Requirements (``ModeUtil/mode_requirements.cpp``): Hold needs a global and a local
  position; Return also a home; Takeoff a local position; Land a local altitude and a
  relaxed local position; Offboard attitude and a live offboard signal (plus a local
  velocity for velocity set points, ``offboardCheck.cpp``); the manual modes need manual
  control, which this vehicle (no RC) never has. Return, Land and Descend prevent arming.
* Arming (``HealthAndArmingChecks/checks/modeCheck.cpp``): refused, TEMPORARILY_REJECTED,
  with the modeCheck message ("No valid global position estimate", ...) unless the current
  mode can run. So indoors, without an EKF origin, PX4 cannot be armed in its boot mode.
* NAV_TAKEOFF (``Commander::handle_command`` → ``UserModeIntention::change``): a mode change
  to Takeoff, accepted disarmed too; the climb starts once armed. param7 is AMSL, NaN means
  home + ``MIS_TAKEOFF_ALT``, and an altitude below home + ``MIS_TAKEOFF_ALT`` is *raised* to
  it ("Using minimum takeoff altitude", navigator ``Takeoff::set_takeoff_position``): with
  the default 2.5 m a 1.2 m take-off climbs to 2.5 m.
* Vision (``MavlinkReceiver::handle_message_odometry``): ODOMETRY with ``estimator_type``
  UNKNOWN/NAIVE/VISION/VIO goes to ``vehicle_visual_odometry``, MOCAP to
  ``vehicle_mocap_odometry``, which EKF2 does not subscribe to (``EKF2.hpp``), anything else
  is refused with "ODOMETRY: estimator_type N unsupported". The pose frame is NED for
  LOCAL_NED/LOCAL_ENU, FRD for LOCAL_FRD/LOCAL_FLU, unusable otherwise. VISION_POSITION_ESTIMATE
  is a NED pose; ATT_POS_MOCAP goes to mocap odometry (ignored). EKF2 fuses them per
  ``EKF2_EV_CTRL`` (bit 0 position, bit 3 yaw; ``ev_pos_control.cpp``, ``ev_yaw_control.cpp``):
  vision yaw in an FRD frame leaves the heading un-aligned, so — against issue 11's "LOCAL_FRD
  for PX4" — an FRD pose never gives a global position.
* SET_GPS_GLOBAL_ORIGIN (``handle_message_set_gps_global_origin``): for our system id it
  sets the EKF origin (``Ekf::setEkfGlobalOrigin``, on the ground) and GPS_GLOBAL_ORIGIN is
  sent back. Home (``HomePosition::update``) is set automatically while disarmed once a global
  position exists, and again at arming; DO_SET_HOME needs the origin.
* Set points (``handle_message_set_position_target_local_ned``): frames LOCAL_NED and
  BODY_NED; any other frame is refused with "SET_POSITION_TARGET_LOCAL_NED coordinate frame
  N unsupported" and is no proof of life. A set point counts for the offboard signal only
  when it carries a position, velocity or acceleration.
* Failsafes (``failsafe/failsafe.cpp``, ``framework.cpp``): offboard signal lost for
  ``COM_OF_LOSS_T`` in Offboard → ``COM_OBL_RC_ACT`` (default 0 = Position mode, which
  without manual control becomes ``NAV_RCL_ACT``, default 2 = Return: with an origin set the
  vehicle climbs to ``RTL_RETURN_ALT`` = 60 m — not "hold" as the old README said); data link
  (GCS heartbeats) lost for ``COM_DL_LOSS_T`` while armed → ``NAV_DLL_ACT`` (default 0 =
  disabled: a vehicle whose ground station is killed hovers in Hold until the battery is
  empty); an intended mode that cannot run → Return. An action whose mode cannot run falls
  through Hold → Return → Land → Descend → Terminate (``FailsafeBase::getSelectedAction``).
* Streams (``Mavlink::configure_streams_to_default``): the offboard link runs in ONBOARD
  mode, the GCS link in NORMAL mode, as PX4's SITL starts them (``px4-rc.mavlink``); each
  stream sends only when its data is valid (``LOCAL_POSITION_NED.hpp`` needs ``xy_valid`` —
  against issue 11, PX4 does *not* send it while invalid; ``GLOBAL_POSITION_INT.hpp``,
  ``HOME_POSITION.hpp`` and ``GPS_GLOBAL_ORIGIN.hpp`` need their data).
  SET_MESSAGE_INTERVAL (``MavlinkReceiver::set_message_interval``): HEARTBEAT or an unknown
  message → FAILED, −1 stops, 0 restores the default.
* Signing (v1.18, spec-aligned ``mavlink_sign_control.cpp``): without a key everything is
  accepted; with one, unsigned HEARTBEAT and RADIO_STATUS only. SETUP_SIGNING installs a key
  on any link while none is installed (trust on first use); changing it needs a signed
  message and the vehicle disarmed; an all-zero key clears it only if signed.
* INT32 parameters travel byte-wise (PARAM_ENCODE_BYTEWISE).
"""

from __future__ import annotations

import logging
import math
from typing import Any

from pymavlink.dialects.v20 import common as mavlink

from sitl.autopilot import ArmRefused, AutopilotCore, Behaviour
from sitl.dialect import (
    MAV_TYPE_GCS,
    Home,
    Peers,
    Result,
    home_here,
    param_int,
    setpoint_to_target,
)
from sitl.estimator import Estimator, EstimatorConfig, GeodeticOrigin
from sitl.params import Param, ParamTable

log = logging.getLogger(__name__)

MODES: dict[str, tuple[int, int]] = {
    "MANUAL": (1, 0), "ALTCTL": (2, 0), "POSCTL": (3, 0), "AUTO.TAKEOFF": (4, 2),
    "AUTO.LOITER": (4, 3), "AUTO.RTL": (4, 5), "AUTO.LAND": (4, 6), "ACRO": (5, 0),
    "OFFBOARD": (6, 0), "STABILIZED": (7, 0),
}  # fmt: skip
# nav states that have no custom mode of their own (get_px4_custom_mode)
REPORTED_AS = {"DESCEND": "AUTO.LAND", "TERMINATION": "MANUAL"}
MANUAL_MODES = ("MANUAL", "ALTCTL", "POSCTL", "ACRO", "STABILIZED")
PREVENTS_ARMING = ("AUTO.RTL", "AUTO.LAND", "DESCEND", "TERMINATION")
FORCE_MAGIC = 21196  # param2 of ARM_DISARM that forces it
EKF2_EV_CTRL_HPOS, EKF2_EV_CTRL_VPOS, EKF2_EV_CTRL_VEL, EKF2_EV_CTRL_YAW = 1, 2, 4, 8
EKF2_HGT_REF_VISION = 3
EKF2_MAG_TYPE_NONE = 5
# COM_OBL_RC_ACT (offboard_loss_failsafe_mode) -> failsafe action
OBL_ACTIONS = {0: "POSCTL", 1: "ALTCTL", 2: "STABILIZED", 3: "RTL", 4: "LAND", 5: "HOLD",
               6: "TERMINATE", 7: "DISARM"}  # fmt: skip
# NAV_DLL_ACT / NAV_RCL_ACT (gcs_connection_loss_failsafe_mode) -> action (0, 7: none)
LINK_LOSS_ACTIONS = {1: "HOLD", 2: "RTL", 3: "LAND", 5: "TERMINATE", 6: "DISARM"}
ACTION_MODES = {"HOLD": "AUTO.LOITER", "RTL": "AUTO.RTL", "LAND": "AUTO.LAND",
                "DESCEND": "DESCEND", "TERMINATE": "TERMINATION"}  # fmt: skip
FALLTHROUGH = ("HOLD", "RTL", "LAND", "DESCEND", "TERMINATE")
SEVERITY = ("POSCTL", "ALTCTL", "STABILIZED", "HOLD", "RTL", "LAND", "DESCEND", "DISARM",
            "TERMINATE")  # fmt: skip
# Mavlink::configure_streams_to_default, rates in Hz of the messages this SITL emulates
ONBOARD_RATES = {
    "HEARTBEAT": 1.0, "SYS_STATUS": 5.0, "EXTENDED_SYS_STATE": 5.0, "ATTITUDE": 100.0,
    "ATTITUDE_QUATERNION": 100.0, "LOCAL_POSITION_NED": 100.0, "GLOBAL_POSITION_INT": 50.0,
    "GPS_GLOBAL_ORIGIN": 1.0, "GPS_RAW_INT": 10.0, "HOME_POSITION": 0.5,
    "ESTIMATOR_STATUS": 1.0, "VFR_HUD": 10.0,
}  # fmt: skip
NORMAL_RATES = {
    "HEARTBEAT": 1.0, "SYS_STATUS": 1.0, "EXTENDED_SYS_STATE": 1.0, "ATTITUDE": 15.0,
    "ATTITUDE_QUATERNION": 10.0, "LOCAL_POSITION_NED": 1.0, "GLOBAL_POSITION_INT": 5.0,
    "GPS_GLOBAL_ORIGIN": 1.0, "GPS_RAW_INT": 5.0, "HOME_POSITION": 0.5,
    "ESTIMATOR_STATUS": 0.5, "VFR_HUD": 4.0, "BATTERY_STATUS": 0.5,
}  # fmt: skip


def custom_mode(main: int, sub: int = 0) -> int:
    """PX4's union px4_custom_mode as the HEARTBEAT.custom_mode uint32."""
    return (main << 16) | (sub << 24)


def decode_custom_mode(value: int) -> tuple[int, int]:
    return (value >> 16) & 0xFF, (value >> 24) & 0xFF


def _params() -> list[Param]:
    """Defaults from PX4's parameter definitions (``src/modules/ekf2/module.yaml``,
    ``commander/commander_params.c``, ``navigator/*_params.c``, ``mc_pos_control``)."""
    return [
        Param("EKF2_EV_CTRL", 0, is_int=True, minimum=0, maximum=15),
        Param("EKF2_HGT_REF", 1, is_int=True, minimum=0, maximum=3, reboot_required=True),
        Param("EKF2_EV_DELAY", 0.0, minimum=0.0, maximum=300.0, reboot_required=True),
        Param("EKF2_GPS_CTRL", 7, is_int=True, minimum=0, maximum=15),
        Param("EKF2_MAG_TYPE", 0, is_int=True, minimum=0, maximum=6, reboot_required=True),
        Param("EKF2_NOAID_TOUT", 5_000_000, is_int=True, minimum=500_000, maximum=10_000_000),
        Param("COM_OBL_RC_ACT", 0, is_int=True, minimum=0, maximum=7),
        Param("COM_OF_LOSS_T", 1.0, minimum=0.0, maximum=60.0),
        Param("NAV_DLL_ACT", 0, is_int=True, minimum=0, maximum=6),
        Param("COM_DL_LOSS_T", 10, is_int=True, minimum=5, maximum=300),
        Param("NAV_RCL_ACT", 2, is_int=True, minimum=0, maximum=7),
        Param("COM_RCL_EXCEPT", 0, is_int=True, minimum=0, maximum=31),
        Param("COM_DLL_EXCEPT", 0, is_int=True, minimum=0, maximum=31),
        Param("COM_FAIL_ACT_T", 5.0, minimum=0.0, maximum=25.0),
        Param("COM_HOME_EN", 1, is_int=True, minimum=0, maximum=1, reboot_required=True),
        Param("RTL_RETURN_ALT", 60.0, minimum=0.0, maximum=150.0),
        Param("MIS_TAKEOFF_ALT", 2.5, minimum=0.0, maximum=100.0),
        Param("MPC_TKO_SPEED", 1.5, minimum=1.0, maximum=5.0),
        Param("MPC_LAND_SPEED", 0.7, minimum=0.6, maximum=3.0),
        Param("COM_DISARM_LAND", 2.0, minimum=-1.0, maximum=20.0),
        Param("COM_DISARM_PRFLT", 10.0, minimum=-1.0, maximum=20.0),
        Param("MAV_SYS_ID", 1, is_int=True, minimum=1, maximum=250, reboot_required=True),
    ]


class Px4Dialect:
    name = "px4"
    mav_autopilot = mavlink.MAV_AUTOPILOT_PX4

    def __init__(self, core: AutopilotCore, estimator: Estimator, peers: Peers) -> None:
        self.core = core
        self.est = estimator
        self.peers = peers
        self.params = ParamTable(_params(), int_bytewise=True)
        p = self.params
        st = core.settings
        for name, fn in (
            ("MPC_TKO_SPEED", lambda v: setattr(st, "takeoff_speed_mps", v)),
            ("MPC_LAND_SPEED", lambda v: setattr(st, "land_speed_mps", v)),
            ("COM_DISARM_LAND", lambda v: setattr(st, "disarm_after_land_s", v if v >= 0 else math.inf)),
            ("COM_DISARM_PRFLT", lambda v: setattr(st, "disarm_preflight_s", v if v >= 0 else math.inf)),
        ):  # fmt: skip
            param = p.get(name)
            assert param is not None
            param.on_set = fn
            fn(param.active)
        # the estimator's sources follow their parameters at once (reboot-required ones
        # change their active value only at boot)
        self.params.on_change = self._reconfigure_estimator
        self.mode = "AUTO.LOITER"
        self.home: Home | None = None
        self.last_setpoint_s: float | None = None
        self._setpoint_velocity = False
        self._takeoff_height_m: float | None = None
        self._dll_since_s: float | None = None
        self._pending: list[str] = []
        self.announce: list[str] = []  # messages the server sends once, now (none on PX4)
        self.now_s = 0.0
        core.listeners.append(self._on_core_event)
        self.boot(0.0)

    # ----------------------------------------------------------------- boot, estimator
    def boot(self, now_s: float) -> None:
        self.params.reboot()
        self.est.reset(now_s)
        self.est.config = self._estimator_config()
        self.mode = "AUTO.LOITER"  # UserModeIntention: the default intended nav state
        self.home = None
        self.last_setpoint_s = None
        self._dll_since_s = None
        self._takeoff_height_m = None

    def _reconfigure_estimator(self) -> None:
        self.est.config = self._estimator_config()

    def _estimator_config(self) -> EstimatorConfig:
        p = self.params
        ev = p.int_value("EKF2_EV_CTRL")
        return EstimatorConfig(
            ev_pos=bool(ev & EKF2_EV_CTRL_HPOS),
            ev_yaw=bool(ev & EKF2_EV_CTRL_YAW),
            ev_hgt=bool(ev & EKF2_EV_CTRL_VPOS) and p.int_value("EKF2_HGT_REF") == EKF2_HGT_REF_VISION,
            gps_pos=bool(p.int_value("EKF2_GPS_CTRL") & 1),
            mag_yaw=p.int_value("EKF2_MAG_TYPE") != EKF2_MAG_TYPE_NONE,
            # an emulation constant: vision stops aiding 0.4 s after the last sample; the
            # estimate then dead-reckons for EKF2_NOAID_TOUT (Ekf::controlEvPosFusion)
            ev_timeout_s=0.4,
            no_aid_timeout_s=p.value("EKF2_NOAID_TOUT") / 1e6,
            frd_pose_clears_yaw_align=True,
            global_needs_yaw_align=True,
        )  # fmt: skip

    # ----------------------------------------------------------------- modes
    def heartbeat_modes(self) -> tuple[int, int]:
        reported = REPORTED_AS.get(self.mode, self.mode)
        main, sub = MODES[reported]
        base = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        if main in (4, 6, 3):  # auto, offboard, position: guided + stabilized
            base |= mavlink.MAV_MODE_FLAG_GUIDED_ENABLED | mavlink.MAV_MODE_FLAG_STABILIZE_ENABLED
        if main == 4:
            base |= mavlink.MAV_MODE_FLAG_AUTO_ENABLED
        if self.core.armed:
            base |= mavlink.MAV_MODE_FLAG_SAFETY_ARMED
        return base, custom_mode(main, sub)

    def mode_name(self) -> str:
        return self.mode

    def _offboard_alive(self) -> bool:
        return (
            self.last_setpoint_s is not None
            and self.now_s - self.last_setpoint_s <= self.params.value("COM_OF_LOSS_T")
        )

    def _missing(self, mode: str) -> str | None:
        """What ``mode`` needs and does not have (mode_requirements.cpp, modeCheck.cpp)."""
        e = self.est
        if not e.attitude_valid:
            return "No valid attitude estimate"
        if mode in MANUAL_MODES:
            return "No manual control input"
        if mode in ("AUTO.LOITER", "AUTO.RTL") and not e.global_valid:
            return "No valid global position estimate"
        if mode in ("AUTO.LOITER", "AUTO.RTL", "AUTO.TAKEOFF", "AUTO.LAND"):
            if not e.local_xy_valid:
                return "No valid local position estimate"
            if not e.local_z_valid:
                return "No valid altitude estimate"
        if mode == "AUTO.RTL" and self.home is None:
            return "Home position not set"
        if mode == "OFFBOARD":
            if not self._offboard_alive():
                return "No offboard signal"
            if self._setpoint_velocity and not e.local_xy_valid:
                return "No valid local velocity estimate"
        return None

    def can_run(self, mode: str) -> bool:
        return self._missing(mode) is None

    def _enter(self, mode: str) -> None:
        core = self.core
        self.mode = mode
        if mode == "OFFBOARD":
            core.follow_external()
        elif mode == "AUTO.TAKEOFF":
            if core.armed and not core.in_air:
                core.takeoff(self._takeoff_height())
            elif core.in_air:
                core.hold()
                self.mode = "AUTO.LOITER"
        elif mode in ("AUTO.LAND", "DESCEND"):
            core.land()
        elif mode == "AUTO.RTL":
            assert self.home is not None
            core.rtl(self.home.pos_enu_m, self.params.value("RTL_RETURN_ALT"))
        elif mode == "TERMINATION":
            core.terminate("flight termination")
        else:
            core.hold()

    def _request_mode(self, mode: str) -> Result:
        """UserModeIntention::change: always while disarmed, armed only if it can run."""
        if self.core.armed:
            missing = self._missing(mode)
            if missing is not None:
                return (
                    mavlink.MAV_RESULT_TEMPORARILY_REJECTED,
                    f"Switching to {mode} is currently not possible: {missing}",
                )
        self._enter(mode)
        return mavlink.MAV_RESULT_ACCEPTED, None

    def handle_set_mode(self, base_mode: int, custom_mode_value: int, now_s: float) -> Result:
        if not base_mode & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            return mavlink.MAV_RESULT_UNSUPPORTED, "Only custom modes are supported"
        key = decode_custom_mode(custom_mode_value)
        name = next((n for n, v in MODES.items() if v == key), None)
        if name is None:
            return mavlink.MAV_RESULT_UNSUPPORTED, f"Mode main {key[0]} sub {key[1]} not emulated"
        return self._request_mode(name)

    # ----------------------------------------------------------------- commands
    def _takeoff_height(self) -> float:
        """Navigator Takeoff::set_takeoff_position: at least MIS_TAKEOFF_ALT above home."""
        minimum = self.params.value("MIS_TAKEOFF_ALT")
        h = self._takeoff_height_m
        if h is None or self.home is None or h < minimum:
            if h is not None and h < minimum - 0.1:
                self._pending.append(f"Using minimum takeoff altitude: {minimum:.2f} m")
            return minimum
        return h

    def _arm_check(self) -> str | None:
        if self.mode in PREVENTS_ARMING:
            return "Mode not suitable for arming"
        return self._missing(self.mode)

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
                    return mavlink.MAV_RESULT_TEMPORARILY_REJECTED, f"Arming denied: {reason}"
                core.arm()
                return mavlink.MAV_RESULT_ACCEPTED, None
            try:
                core.disarm(force=param_int(p[1]) == FORCE_MAGIC)
            except ArmRefused as exc:
                return mavlink.MAV_RESULT_TEMPORARILY_REJECTED, str(exc)
            return mavlink.MAV_RESULT_ACCEPTED, None
        if command == mavlink.MAV_CMD_NAV_TAKEOFF:
            home_alt = self.home.geo.alt_amsl_m if self.home is not None else math.nan
            self._takeoff_height_m = None if math.isnan(p[6]) else p[6] - home_alt
            if math.isnan(home_alt):
                self._takeoff_height_m = None
            return self._request_mode("AUTO.TAKEOFF")
        if command == mavlink.MAV_CMD_NAV_LAND:
            return self._request_mode("AUTO.LAND")
        if command == mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH:
            return self._request_mode("AUTO.RTL")
        if command == mavlink.MAV_CMD_NAV_LOITER_UNLIM:
            return self._request_mode("AUTO.LOITER")
        if command == mavlink.MAV_CMD_DO_SET_MODE:
            return self.handle_set_mode(
                param_int(p[0]), custom_mode(param_int(p[1]) & 0xFF, param_int(p[2]) & 0xFF), now_s
            )
        if command == mavlink.MAV_CMD_DO_SET_HOME:
            return self._set_home(p)
        return None

    def _set_home(self, p: tuple[float, ...]) -> Result:
        """Commander VEHICLE_CMD_DO_SET_HOME: COM_HOME_EN 0 → DENIED; param1 > 0.5 → here;
        else lat/lon/alt (param5..7), which needs the origin (HomePosition::setManually)."""
        if self.params.int_value("COM_HOME_EN") == 0:
            return mavlink.MAV_RESULT_DENIED, "Home disabled (COM_HOME_EN)"
        pos = self.core.vehicle.state.pos_enu_m
        if p[0] > 0.5:
            home = home_here(self.est, pos) if self.est.global_valid else None
        else:
            if not all(math.isfinite(x) for x in p[4:7]):
                return mavlink.MAV_RESULT_DENIED, None
            home = None
            if self.est.origin is not None:
                n, e = self.est.origin.ned_m(p[4], p[5])
                d = self.est.origin.alt_amsl_m - p[6]
                home = Home(self.est.world_enu_m((n, e, d)), GeodeticOrigin(p[4], p[5], p[6]))
        if home is None:
            return mavlink.MAV_RESULT_TEMPORARILY_REJECTED, "Home not set: no global position"
        self.home = home
        return mavlink.MAV_RESULT_ACCEPTED, None

    @property
    def sysid(self) -> int:
        """MAV_SYS_ID: the multi-vehicle SITL sets it to instance + 1 as PX4's
        ``ROMFS/px4fmu_common/init.d-posix/rcS`` does (``param set MAV_SYS_ID
        $((px4_instance+1))``)."""
        return self.params.int_value("MAV_SYS_ID")

    def commands_for_us(self, target_system: int, target_component: int) -> Result | None:
        """MavlinkReceiver::evaluate_target_ok: our system and component (or all
        components); otherwise FAILED (this vehicle forwards nothing)."""
        if target_system == self.sysid and target_component in (0, 1):
            return None
        return mavlink.MAV_RESULT_FAILED, None

    # ----------------------------------------------------------------- set points, vision
    def handle_setpoint(self, msg: Any, now_s: float) -> str | None:
        if int(msg.target_system) not in (0, self.sysid) or int(msg.target_component) not in (0, 1):
            return None
        frame = int(msg.coordinate_frame)
        if frame not in (mavlink.MAV_FRAME_LOCAL_NED, mavlink.MAV_FRAME_BODY_NED):
            return f"SET_POSITION_TARGET_LOCAL_NED coordinate frame {frame} unsupported"
        target = setpoint_to_target(
            msg, self.est.world_enu_m, self.core.yaw_enu_rad(), self.core.vehicle.state.pos_enu_m,
            body=frame == mavlink.MAV_FRAME_BODY_NED, offset=False,
        )  # fmt: skip
        has_v = any(not math.isnan(x) for x in target.vel_enu_mps)
        has_p = any(not math.isnan(x) for x in target.pos_enu_m)
        has_a = any(not math.isnan(x) for x in target.accel_ff_enu_mps2)
        if not (has_p or has_v or has_a):
            return "SET_POSITION_TARGET_LOCAL_NED invalid"
        self.last_setpoint_s = now_s
        self._setpoint_velocity = has_v
        if self.mode == "OFFBOARD":  # the trajectory set point is published only in Offboard
            self.core.set_external_target(target)
        return None

    def handle_vision(self, msg: Any, now_s: float) -> str | None:
        kind = msg.get_type()
        if kind == "ODOMETRY":
            est_type = int(getattr(msg, "estimator_type", 0))
            if est_type == mavlink.MAV_ESTIMATOR_TYPE_MOCAP:
                return None  # vehicle_mocap_odometry: EKF2 does not subscribe to it
            if est_type not in (0, 1, 2, 3):
                return f"ODOMETRY: estimator_type {est_type} unsupported"
            pos = (float(msg.x), float(msg.y), float(msg.z))
            if not all(math.isfinite(v) for v in pos):
                return None
            f = int(msg.frame_id)
            if f == mavlink.MAV_FRAME_LOCAL_NED:
                self._fuse("ned", pos, now_s)
            elif f == mavlink.MAV_FRAME_LOCAL_ENU:
                self._fuse("ned", (pos[1], pos[0], -pos[2]), now_s)
            elif f == mavlink.MAV_FRAME_LOCAL_FRD:
                self._fuse("frd", pos, now_s)
            elif f == mavlink.MAV_FRAME_LOCAL_FLU:
                self._fuse("frd", (pos[0], -pos[1], -pos[2]), now_s)
        elif kind == "VISION_POSITION_ESTIMATE":
            self._fuse("ned", (float(msg.x), float(msg.y), float(msg.z)), now_s)
        return None  # ATT_POS_MOCAP: vehicle_mocap_odometry too

    def _fuse(self, frame: str, pos_ned_m: tuple[float, float, float], now_s: float) -> None:
        if self.est.config.ev_pos or self.est.config.ev_yaw:
            self.est.fuse_vision(now_s, frame, pos_ned_m, self.core.vehicle.state.pos_enu_m)

    def handle_set_gps_global_origin(self, msg: Any, now_s: float) -> bool:
        if int(msg.target_system) == self.sysid and not self.core.in_air:
            lat, lon, alt = msg.latitude * 1e-7, msg.longitude * 1e-7, msg.altitude * 1e-3
            if abs(lat) <= 90 and abs(lon) <= 180 and -12000 < alt < 100000:
                self.est.set_origin(GeodeticOrigin(lat, lon, alt))
        return True  # the receiver always answers with GPS_GLOBAL_ORIGIN (if it has one)

    # ----------------------------------------------------------------- the loop
    def update(self, now_s: float) -> list[str]:
        self.now_s = now_s
        core = self.core
        self.est.step(now_s, core.vehicle.state.pos_enu_m)
        if (
            self.home is None
            and not core.armed
            and self.est.global_valid
            and self.params.int_value("COM_HOME_EN")
        ):
            self.home = home_here(self.est, core.vehicle.state.pos_enu_m)  # HomePosition::update
        if core.armed and core.in_air:
            action = self._failsafe_action(now_s)
            if action is not None:
                self._apply(action)
        if core.behaviour is Behaviour.HOLD and self.mode == "AUTO.TAKEOFF":
            self.mode = "AUTO.LOITER"
        out, self._pending = self._pending, []
        return out

    def _gcs_lost(self, now_s: float) -> bool:
        """Commander::dataLinkCheck: lost when the last GCS heartbeat (MAV_TYPE_GCS) is older
        than COM_DL_LOSS_T — only once a GCS has been seen at all."""
        t = self.peers.last_heartbeat_s(lambda peer: peer.mav_type == MAV_TYPE_GCS)
        return t is not None and now_s - t > self.params.value("COM_DL_LOSS_T")

    def _failsafe_action(self, now_s: float) -> str | None:
        """Failsafe::checkStateAndMode + checkModeFallback: the most severe action due."""
        p = self.params
        due: list[str] = []
        if self.mode == "OFFBOARD" and not self._offboard_alive():
            due.append(OBL_ACTIONS.get(p.int_value("COM_OBL_RC_ACT"), "POSCTL"))
        dll = p.int_value("NAV_DLL_ACT")
        excepted = self.mode == "AUTO.LAND" or self._excepted(p.int_value("COM_DLL_EXCEPT"))
        if dll in LINK_LOSS_ACTIONS and not excepted and self._gcs_lost(now_s):
            # COM_FAIL_ACT_T: hold first, so a user can take over, then act
            if self._dll_since_s is None:
                self._dll_since_s = now_s
                self._pending.append("Failsafe: no connection to the ground station")
            delayed = now_s - self._dll_since_s < p.value("COM_FAIL_ACT_T")
            due.append("HOLD" if delayed else LINK_LOSS_ACTIONS[dll])
        else:
            self._dll_since_s = None
        if not due and self.mode not in ("AUTO.LAND", "DESCEND", "TERMINATION"):
            if self.mode != "AUTO.RTL" and not self.can_run(self.mode):
                due.append("RTL")  # checkModeFallback: the intended mode cannot run
            elif self.mode == "AUTO.RTL" and not self.can_run("AUTO.RTL"):
                due.append("LAND")
        if not due:
            return None
        action = max(due, key=SEVERITY.index)
        if action in ("POSCTL", "ALTCTL", "STABILIZED"):  # no manual control: NAV_RCL_ACT
            action = LINK_LOSS_ACTIONS.get(p.int_value("NAV_RCL_ACT"), "HOLD")
        if action == "DISARM":
            return action
        i = FALLTHROUGH.index(action)
        while i < len(FALLTHROUGH) - 1 and not self.can_run(ACTION_MODES[FALLTHROUGH[i]]):
            i += 1
        return FALLTHROUGH[i]

    def _excepted(self, mask: int) -> bool:
        """Failsafe::isFailsafeIgnored: bit 1 auto modes, bit 2 offboard."""
        if self.mode == "OFFBOARD":
            return bool(mask & 4)
        return bool(mask & 2) and self.mode.startswith("AUTO.")

    def _apply(self, action: str) -> None:
        if action == "DISARM":
            self.core.terminate("failsafe: disarm")
            return
        mode = ACTION_MODES[action]
        if mode == self.mode:
            return
        log.warning("px4 failsafe: %s (mode %s)", action, self.mode)
        self._pending.append(f"Failsafe activated: {action.lower()} from {self.mode}")
        self._enter(mode)

    def _on_core_event(self, event: str, reason: str) -> None:
        if event == "armed":
            if self.mode == "AUTO.TAKEOFF":
                self.core.takeoff(self._takeoff_height())
            if self.est.global_valid and self.params.int_value("COM_HOME_EN"):
                self.home = home_here(self.est, self.core.vehicle.state.pos_enu_m)
        elif event == "takeoff_complete" and self.mode == "AUTO.TAKEOFF":
            self.mode = "AUTO.LOITER"
        elif event == "disarmed":
            if self.mode in ("AUTO.LAND", "AUTO.RTL", "DESCEND", "TERMINATION"):
                self.mode = "AUTO.LOITER"
            if reason != "command":
                self._pending.append(f"Disarmed: {reason}")

    # ----------------------------------------------------------------- streams, status
    def default_rates_hz(self, link_index: int) -> dict[str, float]:
        return dict(ONBOARD_RATES if link_index == 0 else NORMAL_RATES)

    def interval_request(
        self, name: str | None, interval_us: float, param3: float, link_index: int
    ) -> tuple[int, float | None]:
        """MavlinkReceiver::set_message_interval."""
        if name is None or name == "HEARTBEAT":
            return mavlink.MAV_RESULT_FAILED, None
        if interval_us < 0:
            return mavlink.MAV_RESULT_ACCEPTED, 0.0
        if interval_us == 0:
            return mavlink.MAV_RESULT_ACCEPTED, self.default_rates_hz(link_index).get(name, 0.0)
        return mavlink.MAV_RESULT_ACCEPTED, 1e6 / interval_us

    def data_stream_groups(self) -> dict[int, tuple[str, ...]]:
        return {}  # PX4 does not implement REQUEST_DATA_STREAM

    def accepts_unsigned(self, link_index: int, msg_id: int) -> bool:
        return msg_id in (mavlink.MAVLINK_MSG_ID_HEARTBEAT, mavlink.MAVLINK_MSG_ID_RADIO_STATUS)

    def setup_signing(self, signed: bool, key_installed: bool, disable: bool) -> Result:
        if not key_installed:
            return mavlink.MAV_RESULT_ACCEPTED, "Signing key installed"
        if not signed:
            return mavlink.MAV_RESULT_DENIED, None
        if self.core.armed:
            return mavlink.MAV_RESULT_DENIED, "Signing key change refused while armed"
        return mavlink.MAV_RESULT_ACCEPTED, "Signing disabled" if disable else "Signing key changed"

    def sys_status_bits(self) -> tuple[int, int, int]:
        """SYS_STATUS.hpp from health_report: present components, enabled = present,
        healthy = no health failure (GNSS without fix and an interfered magnetometer in use
        are failures indoors)."""
        m = mavlink
        e = self.est
        present = (
            m.MAV_SYS_STATUS_SENSOR_3D_GYRO | m.MAV_SYS_STATUS_SENSOR_3D_ACCEL
            | m.MAV_SYS_STATUS_SENSOR_3D_MAG | m.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
            | m.MAV_SYS_STATUS_SENSOR_GPS | m.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION
            | m.MAV_SYS_STATUS_AHRS | m.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL
            | m.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS | m.MAV_SYS_STATUS_SENSOR_BATTERY
            | m.MAV_SYS_STATUS_LOGGING | m.MAV_SYS_STATUS_PREARM_CHECK
        )  # fmt: skip
        healthy = present
        if not e.gps_fix:
            healthy &= ~m.MAV_SYS_STATUS_SENSOR_GPS
            if e.config.mag_yaw:
                healthy &= ~m.MAV_SYS_STATUS_SENSOR_3D_MAG
        if not e.attitude_valid:
            healthy &= ~(m.MAV_SYS_STATUS_AHRS | m.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION)
        if not e.local_xy_valid:
            healthy &= ~m.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL
        if not (self.core.armed or self.arm_check_passes()):
            healthy &= ~m.MAV_SYS_STATUS_PREARM_CHECK
        return present, present, healthy

    def estimator_flags(self) -> int:
        return estimator_status_flags(self.est)


def estimator_status_flags(e: Estimator) -> int:
    """ESTIMATOR_STATUS_FLAGS / EKF_STATUS_FLAGS (same bits): Ekf::get_ekf_soln_status and
    NavEKF3_core::getFilterStatus. Without aiding both report a constant-position mode."""
    m = mavlink
    flags = 0
    if e.attitude_valid:
        flags |= m.ESTIMATOR_ATTITUDE
        if e.local_z_valid:
            flags |= m.ESTIMATOR_VELOCITY_VERT | m.ESTIMATOR_POS_VERT_ABS
        if e.local_xy_valid:
            flags |= m.ESTIMATOR_VELOCITY_HORIZ | m.ESTIMATOR_POS_HORIZ_REL
            flags |= m.ESTIMATOR_PRED_POS_HORIZ_REL
        else:
            flags |= m.ESTIMATOR_CONST_POS_MODE
        if e.global_valid:
            flags |= m.ESTIMATOR_POS_HORIZ_ABS | m.ESTIMATOR_PRED_POS_HORIZ_ABS
    return flags
