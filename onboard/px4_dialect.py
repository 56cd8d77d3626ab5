"""PX4 as the flight interface sees it: modes, vision frames, streams, take-off, parameters.

Facts from the PX4 source (v1.15 to main; the functions are named where they are used):

* Modes: ``custom_mode = main << 16 | sub << 24`` (``px4_custom_mode.h``); DO_SET_MODE
  param1 = MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, param2 main, param3 sub.
* Vision: ODOMETRY with ``estimator_type`` VISION reaches EKF2; MOCAP (what rhtl sent
  before) goes to ``vehicle_mocap_odometry``, which EKF2 ignores
  (``MavlinkReceiver::handle_message_odometry``, ``EKF2.hpp``). The pose goes in
  ``MAV_FRAME_LOCAL_NED``: issue 11 asked for LOCAL_FRD, but EKF2 treats vision yaw in an FRD
  frame as un-aligned with north (``Ekf::controlEvYawFusion``), then publishes no global
  position (``EKF2::PublishGlobalPosition`` needs ``yaw_align``) and Hold — PX4's boot mode —
  cannot run, so the vehicle cannot arm. The lab frame is taken as "north" (the compass is
  not used indoors, ``EKF2_MAG_TYPE`` = None). Velocity in ``MAV_FRAME_BODY_FRD``.
* Take-off: NAV_TAKEOFF param7 is AMSL (home altitude + height); a height below
  ``MIS_TAKEOFF_ALT`` is raised to it (navigator ``Takeoff::set_takeoff_position``).
* Readiness: ESTIMATOR_STATUS flags (``Ekf::get_ekf_soln_status``).
* Parameters: see :meth:`Px4Dialect.preflight_rules`; defaults from ``ekf2/module.yaml``,
  ``commander_params.c``, ``navigator`` params; reboot-required ones are marked.
"""

from __future__ import annotations

from typing import Any, ClassVar

from pymavlink.dialects.v20 import common as mavlink

from onboard.backend import VisionPose
from onboard.dialect import LabContext, ParamRule, between, equals, odometry_fields, one_of

MODES: dict[str, tuple[int, int]] = {
    "MANUAL": (1, 0), "ALTCTL": (2, 0), "POSCTL": (3, 0), "AUTO.READY": (4, 1),
    "AUTO.TAKEOFF": (4, 2), "AUTO.LOITER": (4, 3), "AUTO.MISSION": (4, 4), "AUTO.RTL": (4, 5),
    "AUTO.LAND": (4, 6), "ACRO": (5, 0), "OFFBOARD": (6, 0), "STABILIZED": (7, 0),
}  # fmt: skip


class Px4Dialect:
    name: ClassVar[str] = "px4"
    mav_autopilot: ClassVar[int] = mavlink.MAV_AUTOPILOT_PX4
    offboard_mode: ClassVar[str] = "OFFBOARD"
    status_message: ClassVar[str] = "ESTIMATOR_STATUS"
    # what the flight interface reads, at what rate; ATTITUDE_QUATERNION (100 Hz by default
    # on an onboard link) is not read and only costs CPU on both sides
    streams_hz: ClassVar[dict[str, float]] = {
        "LOCAL_POSITION_NED": 30.0, "ESTIMATOR_STATUS": 5.0, "EXTENDED_SYS_STATE": 5.0,
        "SYS_STATUS": 2.0, "HOME_POSITION": 1.0, "GPS_GLOBAL_ORIGIN": 1.0,
        "GLOBAL_POSITION_INT": 5.0, "ATTITUDE": 10.0, "VFR_HUD": 4.0, "GPS_RAW_INT": 1.0,
        "ATTITUDE_QUATERNION": 0.0,
    }  # fmt: skip
    required_streams: ClassVar[tuple[str, ...]] = (
        "LOCAL_POSITION_NED",
        "ESTIMATOR_STATUS",
        "HOME_POSITION",
    )
    int_bytewise: ClassVar[bool] = True

    def modes(self) -> tuple[str, ...]:
        return tuple(MODES)

    def mode_name(self, custom_mode: int) -> str:
        main, sub = (custom_mode >> 16) & 0xFF, (custom_mode >> 24) & 0xFF
        for name, (m, s) in MODES.items():
            if m == main and (s == sub or (s == 0 and main != 4)):
                return name
        return f"PX4({main},{sub})"

    def set_mode_params(self, mode: str) -> tuple[float, float, float]:
        main, sub = MODES[mode]
        return float(mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED), float(main), float(sub)

    def odometry(self, pose: VisionPose) -> dict[str, Any]:
        return odometry_fields(pose, mavlink.MAV_FRAME_LOCAL_NED, mavlink.MAV_FRAME_BODY_FRD)

    def takeoff_param7(self, altitude_m: float, home_alt_amsl_m: float | None) -> float:
        return float("nan") if home_alt_amsl_m is None else home_alt_amsl_m + altitude_m

    def arm_mode(self) -> str | None:
        return None  # arm in Hold, PX4's boot mode (it needs the global position we set up)

    def land_mode(self) -> str | None:
        return None  # MAV_CMD_NAV_LAND

    def preflight_rules(self, ctx: LabContext) -> list[ParamRule]:
        top = ctx.max_climb_m
        return [
            ParamRule(
                "EKF2_EV_CTRL", 15, "15 (at least bits 0 and 3)",
                "fuse vision position, height, velocity and yaw; 0 (the default) fuses none, "
                "so indoors there is no position (ev_pos_control.cpp, ev_yaw_control.cpp)",
                lambda v: int(v) & 9 == 9,
            ),
            ParamRule(
                "EKF2_HGT_REF", 3, "3 (vision)",
                "height from vision; 1 (GNSS, the default) falls back to the barometer indoors, "
                "which drifts and sees ground effect",
                equals(3), reboot=True,
            ),
            ParamRule(
                "EKF2_EV_DELAY", ctx.mocap_latency_ms, "1..100 ms",
                "motion capture to autopilot latency, so each pose is fused at its time; the "
                "default 0 fuses it late",
                between(1.0, 100.0), is_int=False, reboot=True,
            ),
            ParamRule(
                "EKF2_GPS_CTRL", 0, "0",
                "no GNSS fusion indoors: a fix caught near a window would fight the vision frame "
                "(default 7)",
                equals(0),
            ),
            ParamRule(
                "EKF2_MAG_TYPE", 5, "5 (none)",
                "the magnetometer is disturbed indoors; heading comes from vision (default 0)",
                equals(5), reboot=True,
            ),
            ParamRule(
                "COM_OBL_RC_ACT", 4, "4 (Land)",
                "offboard loss (rhtl gone): land. The default 0 (Position) needs RC; without it "
                "NAV_RCL_ACT runs, by default Return, which climbs to RTL_RETURN_ALT "
                "(failsafe.cpp checkModeFallback)",
                equals(4),
            ),
            ParamRule(
                "COM_OF_LOSS_T", 1.0, "0.2..1.0 s",
                "set-point silence before offboard loss; rhtl streams at 50 Hz",
                between(0.2, 1.0), is_int=False,
            ),
            ParamRule(
                "NAV_DLL_ACT", 3, "3 (Land)",
                "ground-station heartbeats lost (rhtl killed) outside Offboard: land. The default "
                "0 is disabled: the vehicle hovers in Hold until the battery is empty",
                equals(3),
            ),
            ParamRule(
                "NAV_RCL_ACT", 3, "3 (Land)",
                "RC lost, and what offboard loss does without RC: land. The default 2 (Return) "
                "climbs to RTL_RETURN_ALT",
                one_of(3),
            ),
            ParamRule(
                "RTL_RETURN_ALT", ctx.altitude_m, f"<= {top:g} m",
                f"every Return climbs to this height first; the default 60 m is above a {ctx.ceiling_m:g} m ceiling",
                between(0.0, top), is_int=False,
            ),
            ParamRule(
                "MIS_TAKEOFF_ALT", ctx.altitude_m, f"<= {ctx.altitude_m:g} m",
                "NAV_TAKEOFF never climbs lower than this (Takeoff::set_takeoff_position); the "
                "default 2.5 m overshoots the mission altitude",
                between(0.3, ctx.altitude_m + 0.05), is_int=False,
            ),
            ParamRule(
                "COM_RCL_EXCEPT", 0, "any",
                "RC-loss exceptions (bit 2: Offboard); an RC never seen is ignored anyway "
                "(failsafe.cpp); with a safety pilot keep 0 so RC loss lands",
                lambda v: True,
            ),
        ]  # fmt: skip
