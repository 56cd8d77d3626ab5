"""ArduPilot Copter as the flight interface sees it: modes, vision frames, streams, take-off,
parameters.

Facts from the ArduPilot source (functions named where they are used):

* Modes: ``custom_mode`` is the Copter mode number; DO_SET_MODE param1 =
  MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, param2 the number. Take-off and set points only in
  GUIDED (``Mode::do_user_takeoff``, ``handle_message_set_position_target_local_ned``).
* Vision: ``GCS_MAVLINK::handle_odometry`` takes ODOMETRY only with ``frame_id`` LOCAL_FRD and
  ``child_frame_id`` BODY_FRD (anything else is dropped without a word); ``estimator_type``
  is not checked (we send VISION). The pose values are our lab-frame NED, which EKF3 uses
  as its ExternalNav frame (``EK3_SRC1_YAW`` = 6).
* Take-off: NAV_TAKEOFF param7 is the height above home in metres; it FAILS without an EKF
  origin (``ModeGuided::do_user_takeoff_start``).
* Streams: every ``SRn_*`` defaults to 0, so the flight interface asks for each message it
  reads (``GCS_MAVLink_Parameters.cpp``). Readiness: EKF_STATUS_REPORT flags
  (``NavEKF3_core::send_status_report``). LOCAL_POSITION_NED exists only after the origin.
* Parameters: see :meth:`ArduPilotDialect.preflight_rules` (``AP_VisualOdom``,
  ``AP_NavEKF_Source``, ``Copter`` failsafes; ``VISO_TYPE`` needs a reboot).
"""

from __future__ import annotations

from typing import Any, ClassVar

from pymavlink.dialects.v20 import common as mavlink

from onboard.backend import VisionPose
from onboard.dialect import LabContext, ParamRule, between, equals, odometry_fields, one_of

MODES: dict[str, int] = {
    "STABILIZE": 0, "ACRO": 1, "ALT_HOLD": 2, "AUTO": 3, "GUIDED": 4, "LOITER": 5, "RTL": 6,
    "CIRCLE": 7, "LAND": 9, "DRIFT": 11, "SPORT": 13, "POSHOLD": 16, "BRAKE": 17,
    "GUIDED_NOGPS": 20, "SMART_RTL": 21,
}  # fmt: skip
MAV_AUTOPILOT_ARDUPILOTMEGA = 3


class ArduPilotDialect:
    name: ClassVar[str] = "ardupilot"
    mav_autopilot: ClassVar[int] = MAV_AUTOPILOT_ARDUPILOTMEGA
    offboard_mode: ClassVar[str] = "GUIDED"
    status_message: ClassVar[str] = "EKF_STATUS_REPORT"
    streams_hz: ClassVar[dict[str, float]] = {
        "LOCAL_POSITION_NED": 30.0, "EKF_STATUS_REPORT": 5.0, "EXTENDED_SYS_STATE": 5.0,
        "SYS_STATUS": 2.0, "GLOBAL_POSITION_INT": 5.0, "ATTITUDE": 10.0, "VFR_HUD": 4.0,
        "GPS_RAW_INT": 1.0,
    }  # fmt: skip
    required_streams: ClassVar[tuple[str, ...]] = ("LOCAL_POSITION_NED", "EKF_STATUS_REPORT")
    int_bytewise: ClassVar[bool] = False

    def modes(self) -> tuple[str, ...]:
        return tuple(MODES)

    def mode_name(self, custom_mode: int) -> str:
        for name, n in MODES.items():
            if n == custom_mode:
                return name
        return f"ARDUPILOT({custom_mode})"

    def set_mode_params(self, mode: str) -> tuple[float, float, float]:
        return float(mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED), float(MODES[mode]), 0.0

    def odometry(self, pose: VisionPose) -> dict[str, Any]:
        return odometry_fields(pose, mavlink.MAV_FRAME_LOCAL_FRD, mavlink.MAV_FRAME_BODY_FRD)

    def takeoff_param7(self, altitude_m: float, home_alt_amsl_m: float | None) -> float:
        return altitude_m

    def arm_mode(self) -> str | None:
        return "GUIDED"  # ArduCopter takes off only in GUIDED

    def land_mode(self) -> str | None:
        return "LAND"

    def preflight_rules(self, ctx: LabContext) -> list[ParamRule]:
        top = ctx.max_climb_m
        ext = "ExternalNav (vision); the default 3 is GNSS"
        return [
            ParamRule(
                "VISO_TYPE", 1, "1 (MAVLink)",
                "accept vision over MAVLink; 0 (the default) ignores every vision message "
                "(AP_VisualOdom)",
                equals(1), reboot=True,
            ),
            ParamRule("EK3_SRC1_POSXY", 6, "6", f"horizontal position from {ext}", equals(6)),
            ParamRule("EK3_SRC1_VELXY", 6, "6 or 0", f"horizontal velocity from {ext}", one_of(6, 0)),
            ParamRule(
                "EK3_SRC1_POSZ", 6, "6 or 1",
                "height from vision (6) or the barometer (1, the default; drifts indoors)",
                one_of(6, 1),
            ),
            ParamRule("EK3_SRC1_VELZ", 6, "6 or 0", f"vertical velocity from {ext}", one_of(6, 0)),
            ParamRule(
                "EK3_SRC1_YAW", 6, "6",
                "heading from vision; 1 (the default) is the compass, disturbed indoors",
                equals(6),
            ),
            ParamRule(
                "VISO_DELAY_MS", ctx.mocap_latency_ms, "1..250 ms",
                "motion capture to autopilot latency (default 10 ms)", between(1, 250),
            ),
            ParamRule(
                "GUID_TIMEOUT", 3.0, "<= 3 s",
                "a velocity target older than this stops the vehicle; rhtl streams at 50 Hz",
                between(0.1, 3.0), is_int=False,
            ),
            ParamRule(
                "FS_GCS_ENABLE", 5, "5 (Land)",
                "GCS heartbeats (SYSID_MYGCS) lost: land. The default 0 is disabled, so with rhtl "
                "gone the vehicle hovers in GUIDED for ever; 1 (RTL) climbs to RTL_ALT "
                "(Copter::failsafe_gcs_check)",
                equals(5),
            ),
            ParamRule(
                "SYSID_MYGCS", ctx.gcs_sysid, f"{ctx.gcs_sysid} (rhtl's system id)",
                "the GCS failsafe follows heartbeats from this system id only "
                "(GCS::sysid_is_gcs); the default 255 is QGroundControl's",
                equals(ctx.gcs_sysid), aliases=("MAV_GCS_SYSID",),
            ),
            ParamRule(
                "FS_EKF_ACTION", 1, "1 or 3 (Land)",
                "EKF failsafe (vision lost): land (Copter::ekf_check)", one_of(1, 3),
            ),
            ParamRule(
                "ARMING_CHECK", 1, "1 (all)",
                "keep every pre-arm check; the vision and EKF checks are among them",
                equals(1),
            ),
            ParamRule(
                "RTL_ALT", round(ctx.altitude_m * 100), f"<= {top * 100:g} cm",
                f"every RTL climbs to this height first; the default 1500 cm is above a {ctx.ceiling_m:g} m ceiling",
                between(30, top * 100),
            ),
        ]  # fmt: skip
