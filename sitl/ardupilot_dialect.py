"""ArduPilot (Copter) flavour: modes, commands, GUIDED set-point rules and parameters.

Facts taken from ArduPilot Copter (mode numbers, "Copter Commands in Guided Mode",
mode_guided.cpp):

* ``custom_mode`` is the Copter mode number: STABILIZE 0, GUIDED 4, LOITER 5, LAND 9,
  BRAKE 17 are emulated (STABILIZE only on the ground: there is no pilot); others are
  answered UNSUPPORTED. The vehicle boots in STABILIZE.
* MAV_CMD_NAV_TAKEOFF works only armed in GUIDED; param7 is the height above home in
  metres (NaN takes ``PILOT_TKOFF_ALT``, which defaults to the mission altitude). After the
  climb the vehicle holds in GUIDED.
* SET_POSITION_TARGET_LOCAL_NED is obeyed only in GUIDED, in frames LOCAL_NED (1),
  LOCAL_OFFSET_NED (7), BODY_NED (8) and BODY_OFFSET_NED (9); body frames are rotated by the
  heading. A velocity or acceleration target older than ``GUID_TIMEOUT`` (3 s) makes the
  vehicle stop and hold, still in GUIDED (position targets do not time out).
* Entering GUIDED needs no set-point stream. LAND descends and disarms on the floor.
* Refused commands are answered FAILED (ArduPilot's usual result for a failed check).
"""

from __future__ import annotations

import logging
import math
from typing import Any

from pymavlink.dialects.v20 import common as mavlink

from sitl.autopilot import ArmRefused, AutopilotCore
from sitl.dialect import LocalFrame, Param, ParamTable, Result, param_int, setpoint_to_target

log = logging.getLogger(__name__)

STABILIZE, GUIDED, LOITER, LAND, BRAKE = 0, 4, 5, 9, 17
MODE_NAMES = {
    STABILIZE: "STABILIZE",
    GUIDED: "GUIDED",
    LOITER: "LOITER",
    LAND: "LAND",
    BRAKE: "BRAKE",
}
MAV_AUTOPILOT_ARDUPILOTMEGA = 3
FORCE_MAGIC = 21196
_VELOCITY_FRAMES = (
    mavlink.MAV_FRAME_LOCAL_NED,
    mavlink.MAV_FRAME_LOCAL_OFFSET_NED,
    mavlink.MAV_FRAME_BODY_NED,
    mavlink.MAV_FRAME_BODY_OFFSET_NED,
)


class ArduPilotDialect:
    name = "ardupilot"
    mav_autopilot = MAV_AUTOPILOT_ARDUPILOTMEGA

    def __init__(self, core: AutopilotCore, frame: LocalFrame, home_alt_amsl_m: float) -> None:
        self.core = core
        self.frame = frame
        self.home_alt_amsl_m = home_alt_amsl_m
        self.mode = STABILIZE
        self.last_velocity_target_s: float | None = None
        self._stopped = False
        st = core.settings
        self.params = ParamTable(
            [
                Param("GUID_TIMEOUT", 3.0, minimum=0.1, maximum=5.0),
                Param(
                    "PILOT_TKOFF_ALT",
                    st.takeoff_alt_m * 100.0,
                    minimum=0.0,
                    maximum=1000.0,
                    on_set=self._set_tko_alt_cm,
                ),
                Param(
                    "WPNAV_SPEED_UP",
                    st.takeoff_speed_mps * 100.0,
                    minimum=10.0,
                    maximum=1000.0,
                    on_set=self._set_up_cms,
                ),
                Param("LAND_SPEED", 50.0, minimum=30.0, maximum=200.0, on_set=self._set_land_cms),
                Param(
                    "DISARM_DELAY",
                    st.disarm_preflight_s,
                    is_int=True,
                    minimum=0,
                    maximum=127,
                    on_set=self._set_disarm,
                ),
                Param("SYSID_THISMAV", 1.0, is_int=True, minimum=1, maximum=255),
            ],
            int_bytewise=False,
        )
        st.land_speed_mps = 0.5
        core.listeners.append(self._on_core_event)
        self._pending_text: list[str] = []

    def _set_tko_alt_cm(self, v: float) -> None:
        self.core.settings.takeoff_alt_m = v / 100.0

    def _set_up_cms(self, v: float) -> None:
        self.core.settings.takeoff_speed_mps = v / 100.0

    def _set_land_cms(self, v: float) -> None:
        self.core.settings.land_speed_mps = v / 100.0

    def _set_disarm(self, v: float) -> None:
        self.core.settings.disarm_preflight_s = v if v > 0 else math.inf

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
        core = self.core
        if mode not in MODE_NAMES:
            return mavlink.MAV_RESULT_UNSUPPORTED, f"Mode {mode} not emulated"
        if mode != STABILIZE and mode != LAND and not core.position_valid():
            return mavlink.MAV_RESULT_FAILED, "Mode change failed: requires position"
        if mode == STABILIZE:
            if core.in_air:
                return mavlink.MAV_RESULT_FAILED, "STABILIZE needs a pilot: refused in flight"
            core.hold()
        elif mode == LAND:
            core.land()
        else:  # GUIDED, LOITER, BRAKE: hold where we are
            core.hold()
            self.last_velocity_target_s = None
        self.mode = mode
        return mavlink.MAV_RESULT_ACCEPTED, None

    def handle_set_mode(self, base_mode: int, custom_mode_value: int, now_s: float) -> Result:
        if not base_mode & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            return mavlink.MAV_RESULT_UNSUPPORTED, "Only custom modes are supported"
        return self._enter(int(custom_mode_value), now_s)

    # ----------------------------------------------------------------- commands
    def handle_command(self, command: int, p: tuple[float, ...], now_s: float) -> Result | None:
        core = self.core
        if command == mavlink.MAV_CMD_COMPONENT_ARM_DISARM:
            try:
                if param_int(p[0]) == 1:
                    core.arm()
                else:
                    core.disarm(force=param_int(p[1]) == FORCE_MAGIC)
            except ArmRefused as exc:
                return mavlink.MAV_RESULT_FAILED, str(exc)
            return mavlink.MAV_RESULT_ACCEPTED, None
        if command == mavlink.MAV_CMD_NAV_TAKEOFF:
            if self.mode != GUIDED or not core.armed or core.in_air:
                return mavlink.MAV_RESULT_FAILED, "Takeoff needs GUIDED, armed and landed"
            height = self.params.value("PILOT_TKOFF_ALT") / 100.0 if math.isnan(p[6]) else p[6]
            if height < 0.2:
                return mavlink.MAV_RESULT_FAILED, f"Takeoff height {height:.2f} m too low"
            core.takeoff(height)
            return mavlink.MAV_RESULT_ACCEPTED, None
        if command == mavlink.MAV_CMD_NAV_LAND:
            return self._enter(LAND, now_s)
        if command == mavlink.MAV_CMD_DO_SET_MODE:
            return self.handle_set_mode(param_int(p[0]), param_int(p[1]), now_s)
        return None

    # ----------------------------------------------------------------- set points
    def handle_setpoint(self, msg: Any, now_s: float) -> None:
        frame = int(msg.coordinate_frame)
        if self.mode != GUIDED or frame not in _VELOCITY_FRAMES:
            return
        target = setpoint_to_target(
            msg,
            self.frame,
            self.core.yaw_enu_rad(),
            self.core.vehicle.state.pos_enu_m,
            body=frame in (mavlink.MAV_FRAME_BODY_NED, mavlink.MAV_FRAME_BODY_OFFSET_NED),
            offset=frame == mavlink.MAV_FRAME_LOCAL_OFFSET_NED,
        )
        position_given = any(not math.isnan(x) for x in target.pos_enu_m)
        self.last_velocity_target_s = None if position_given else now_s
        self._stopped = False
        if self.core.armed and (
            self.core.in_air or any(not math.isnan(x) for x in target.vel_enu_mps)
        ):
            self.core.follow_external(target)
        else:
            self.core.set_external_target(target)

    def update(self, now_s: float) -> list[str]:
        t = self.last_velocity_target_s
        if (
            self.mode == GUIDED
            and t is not None
            and not self._stopped
            and now_s - t > self.params.value("GUID_TIMEOUT")
        ):
            self._stopped = True
            self.core.hold()
            log.warning(
                "ardupilot: no GUIDED velocity for %.1f s, stopping",
                self.params.value("GUID_TIMEOUT"),
            )
            self._pending_text.append("Guided: velocity target timed out, stopping")
        out, self._pending_text = self._pending_text, []
        return out

    def _on_core_event(self, event: str, reason: str) -> None:
        if event == "failsafe_land":
            self.mode = LAND
            self._pending_text.append(f"EKF failsafe: {reason}, landing")
        elif event == "disarmed" and reason != "command":
            self._pending_text.append(f"Disarmed: {reason}")
