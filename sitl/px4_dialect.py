"""PX4 flavour: modes, custom-mode encoding, commands, offboard rules and parameters.

Facts taken from PX4 (px4_custom_mode.h, the offboard-mode documentation, commander):

* ``custom_mode = main_mode << 16 | sub_mode << 24``; main modes MANUAL 1, ALTCTL 2, POSCTL 3,
  AUTO 4, ACRO 5, OFFBOARD 6, STABILIZED 7; AUTO sub modes READY 1, TAKEOFF 2, LOITER 3,
  MISSION 4, RTL 5, LAND 6. Emulated: OFFBOARD, AUTO.LOITER (hold; also the mode after
  boot), AUTO.TAKEOFF, AUTO.LAND and POSCTL (held like LOITER, as there are no sticks).
  Others are answered UNSUPPORTED.
* SET_POSITION_TARGET_LOCAL_NED: only frames LOCAL_NED (1) and BODY_NED (8); any message
  (in any mode) is proof of life for the offboard link. Entering OFFBOARD needs one within
  ``COM_OF_LOSS_T`` (1.0 s) or the mode change is TEMPORARILY_REJECTED; in OFFBOARD, no set
  point for ``COM_OF_LOSS_T`` is offboard loss and the vehicle falls back to hold
  (AUTO.LOITER, the no-RC action).
* MAV_CMD_NAV_TAKEOFF param7 is an AMSL altitude; NaN takes ``MIS_TAKEOFF_ALT`` (metres
  above home). The default ``MIS_TAKEOFF_ALT`` is the mission altitude.
* DO_SET_MODE: param1 must have MAV_MODE_FLAG_CUSTOM_MODE_ENABLED (bit 0); param2 is the
  main mode, param3 the sub mode (both uint8 carried as floats).
* Arming refused by a pre-flight check and a mode change that is not possible now are
  TEMPORARILY_REJECTED, as commander answers them.
* INT32 parameters travel byte-wise in the float field (MAVLink's PARAM_ENCODE_BYTEWISE).
"""

from __future__ import annotations

import logging
import math
from typing import Any

from pymavlink.dialects.v20 import common as mavlink

from sitl.autopilot import ArmRefused, AutopilotCore, Behaviour
from sitl.dialect import LocalFrame, Param, ParamTable, Result, param_int, setpoint_to_target

log = logging.getLogger(__name__)

MAIN_MANUAL, MAIN_ALTCTL, MAIN_POSCTL, MAIN_AUTO, MAIN_ACRO, MAIN_OFFBOARD, MAIN_STABILIZED = (
    1,
    2,
    3,
    4,
    5,
    6,
    7,
)
SUB_READY, SUB_TAKEOFF, SUB_LOITER, SUB_MISSION, SUB_RTL, SUB_LAND = 1, 2, 3, 4, 5, 6


def custom_mode(main: int, sub: int = 0) -> int:
    """PX4's union px4_custom_mode as the HEARTBEAT.custom_mode uint32."""
    return (main << 16) | (sub << 24)


def decode_custom_mode(value: int) -> tuple[int, int]:
    return (value >> 16) & 0xFF, (value >> 24) & 0xFF


MODE_NAMES = {
    (MAIN_OFFBOARD, 0): "OFFBOARD",
    (MAIN_AUTO, SUB_LOITER): "AUTO.LOITER",
    (MAIN_AUTO, SUB_TAKEOFF): "AUTO.TAKEOFF",
    (MAIN_AUTO, SUB_LAND): "AUTO.LAND",
    (MAIN_POSCTL, 0): "POSCTL",
}
FORCE_MAGIC = 21196  # param2 of ARM_DISARM that forces it


class Px4Dialect:
    name = "px4"
    mav_autopilot = mavlink.MAV_AUTOPILOT_PX4

    def __init__(self, core: AutopilotCore, frame: LocalFrame, home_alt_amsl_m: float) -> None:
        self.core = core
        self.frame = frame
        self.home_alt_amsl_m = home_alt_amsl_m
        self.mode: tuple[int, int] = (MAIN_AUTO, SUB_LOITER)
        self.last_setpoint_s: float | None = None
        st = core.settings
        self.params = ParamTable(
            [
                Param("COM_OF_LOSS_T", 1.0, minimum=0.0, maximum=60.0),
                Param(
                    "MIS_TAKEOFF_ALT",
                    st.takeoff_alt_m,
                    minimum=0.0,
                    maximum=100.0,
                    on_set=self._set_tko_alt,
                ),
                Param(
                    "MPC_TKO_SPEED",
                    st.takeoff_speed_mps,
                    minimum=0.1,
                    maximum=5.0,
                    on_set=self._set_tko_speed,
                ),
                Param(
                    "MPC_LAND_SPEED",
                    st.land_speed_mps,
                    minimum=0.1,
                    maximum=3.0,
                    on_set=self._set_land_speed,
                ),
                Param(
                    "COM_DISARM_LAND",
                    st.disarm_after_land_s,
                    minimum=-1.0,
                    maximum=20.0,
                    on_set=self._set_disarm_land,
                ),
                Param(
                    "COM_DISARM_PRFLT",
                    st.disarm_preflight_s,
                    minimum=-1.0,
                    maximum=60.0,
                    on_set=self._set_disarm_prflt,
                ),
                Param("EKF2_EV_CTRL", 15.0 if st.require_external_vision else 0.0, is_int=True),
                Param("MAV_SYS_ID", 1.0, is_int=True, minimum=1, maximum=255),
                Param(
                    "MPC_XY_VEL_MAX", core.controller.limits.max_xy_mps, minimum=0.0, maximum=20.0
                ),
            ],
            int_bytewise=True,
        )
        core.listeners.append(self._on_core_event)
        self._pending_text: list[str] = []

    # ----------------------------------------------------------------- parameters
    def _set_tko_alt(self, v: float) -> None:
        self.core.settings.takeoff_alt_m = v

    def _set_tko_speed(self, v: float) -> None:
        self.core.settings.takeoff_speed_mps = v

    def _set_land_speed(self, v: float) -> None:
        self.core.settings.land_speed_mps = v

    def _set_disarm_land(self, v: float) -> None:
        self.core.settings.disarm_after_land_s = v if v >= 0 else math.inf

    def _set_disarm_prflt(self, v: float) -> None:
        self.core.settings.disarm_preflight_s = v if v >= 0 else math.inf

    # ----------------------------------------------------------------- modes
    def heartbeat_modes(self) -> tuple[int, int]:
        base = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | mavlink.MAV_MODE_FLAG_STABILIZE_ENABLED
        if self.mode[0] in (MAIN_AUTO, MAIN_OFFBOARD, MAIN_POSCTL):
            base |= mavlink.MAV_MODE_FLAG_GUIDED_ENABLED
        if self.mode[0] == MAIN_AUTO:
            base |= mavlink.MAV_MODE_FLAG_AUTO_ENABLED
        if self.core.armed:
            base |= mavlink.MAV_MODE_FLAG_SAFETY_ARMED
        return base, custom_mode(*self.mode)

    def mode_name(self) -> str:
        return MODE_NAMES.get(self.mode, f"main {self.mode[0]} sub {self.mode[1]}")

    def _offboard_alive(self, now_s: float) -> bool:
        return (
            self.last_setpoint_s is not None
            and now_s - self.last_setpoint_s <= self.params.value("COM_OF_LOSS_T")
        )

    def _enter(self, mode: tuple[int, int], now_s: float) -> Result:
        core = self.core
        if mode not in MODE_NAMES:
            return mavlink.MAV_RESULT_UNSUPPORTED, f"Mode main {mode[0]} sub {mode[1]} not emulated"
        if not core.position_valid():
            return (
                mavlink.MAV_RESULT_TEMPORARILY_REJECTED,
                "Mode change denied: no position estimate",
            )
        if mode == (MAIN_OFFBOARD, 0):
            if not self._offboard_alive(now_s):
                return (
                    mavlink.MAV_RESULT_TEMPORARILY_REJECTED,
                    "Switching to Offboard denied: no offboard signal",
                )
            core.follow_external()
        elif mode == (MAIN_AUTO, SUB_TAKEOFF):
            if not core.armed:
                return mavlink.MAV_RESULT_TEMPORARILY_REJECTED, "Takeoff denied: disarmed"
            if not core.in_air:
                core.takeoff(self.params.value("MIS_TAKEOFF_ALT"))
            else:
                core.hold()
                mode = (MAIN_AUTO, SUB_LOITER)
        elif mode == (MAIN_AUTO, SUB_LAND):
            core.land()
        else:  # LOITER, POSCTL
            core.hold()
        self.mode = mode
        return mavlink.MAV_RESULT_ACCEPTED, None

    def handle_set_mode(self, base_mode: int, custom_mode_value: int, now_s: float) -> Result:
        if not base_mode & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            return mavlink.MAV_RESULT_UNSUPPORTED, "Only custom modes are supported"
        return self._enter(decode_custom_mode(custom_mode_value), now_s)

    # ----------------------------------------------------------------- commands
    def handle_command(self, command: int, p: tuple[float, ...], now_s: float) -> Result | None:
        core = self.core
        if command == mavlink.MAV_CMD_COMPONENT_ARM_DISARM:
            force = param_int(p[1]) == FORCE_MAGIC
            try:
                if param_int(p[0]) == 1:
                    core.arm()
                else:
                    core.disarm(force=force)
            except ArmRefused as exc:
                return mavlink.MAV_RESULT_TEMPORARILY_REJECTED, str(exc)
            return mavlink.MAV_RESULT_ACCEPTED, None
        if command == mavlink.MAV_CMD_NAV_TAKEOFF:
            if not core.armed:
                return mavlink.MAV_RESULT_TEMPORARILY_REJECTED, "Takeoff denied: disarmed"
            if core.in_air:
                return mavlink.MAV_RESULT_TEMPORARILY_REJECTED, "Takeoff denied: already flying"
            if not core.position_valid():
                return (
                    mavlink.MAV_RESULT_TEMPORARILY_REJECTED,
                    "Takeoff denied: no position estimate",
                )
            height = (
                self.params.value("MIS_TAKEOFF_ALT")
                if math.isnan(p[6])
                else p[6] - self.home_alt_amsl_m
            )
            if height < 0.2:
                return (
                    mavlink.MAV_RESULT_DENIED,
                    f"Takeoff denied: altitude {p[6]:.1f} m AMSL is below home + 0.2 m",
                )
            core.takeoff(height)
            self.mode = (MAIN_AUTO, SUB_TAKEOFF)
            return mavlink.MAV_RESULT_ACCEPTED, None
        if command == mavlink.MAV_CMD_NAV_LAND:
            core.land()
            self.mode = (MAIN_AUTO, SUB_LAND)
            return mavlink.MAV_RESULT_ACCEPTED, None
        if command == mavlink.MAV_CMD_DO_SET_MODE:
            return self.handle_set_mode(
                param_int(p[0]), custom_mode(param_int(p[1]) & 0xFF, param_int(p[2]) & 0xFF), now_s
            )
        if command == mavlink.MAV_CMD_NAV_LOITER_UNLIM:
            return self._enter((MAIN_AUTO, SUB_LOITER), now_s)
        return None

    # ----------------------------------------------------------------- set points
    def handle_setpoint(self, msg: Any, now_s: float) -> None:
        frame = int(msg.coordinate_frame)
        if frame not in (mavlink.MAV_FRAME_LOCAL_NED, mavlink.MAV_FRAME_BODY_NED):
            log.debug("px4: ignoring set point in frame %d", frame)
            return
        self.last_setpoint_s = now_s
        target = setpoint_to_target(
            msg,
            self.frame,
            self.core.yaw_enu_rad(),
            self.core.vehicle.state.pos_enu_m,
            body=frame == mavlink.MAV_FRAME_BODY_NED,
            offset=False,
        )
        self.core.set_external_target(target)

    def update(self, now_s: float) -> list[str]:
        if self.mode == (MAIN_OFFBOARD, 0) and not self._offboard_alive(now_s):
            self.mode = (MAIN_AUTO, SUB_LOITER)
            self.core.hold()
            self._pending_text.append("Failsafe: offboard signal lost, holding")
            log.warning(
                "px4: offboard loss after %.1f s, holding", self.params.value("COM_OF_LOSS_T")
            )
        if self.core.behaviour is Behaviour.HOLD and self.mode == (MAIN_AUTO, SUB_TAKEOFF):
            self.mode = (MAIN_AUTO, SUB_LOITER)
        out, self._pending_text = self._pending_text, []
        return out

    def _on_core_event(self, event: str, reason: str) -> None:
        if event == "takeoff_complete" and self.mode == (MAIN_AUTO, SUB_TAKEOFF):
            self.mode = (MAIN_AUTO, SUB_LOITER)
        elif event == "failsafe_land":
            self.mode = (MAIN_AUTO, SUB_LAND)
            self._pending_text.append(f"Failsafe: {reason}, landing")
        elif event == "disarmed" and reason != "command":
            self._pending_text.append(f"Disarmed: {reason}")
