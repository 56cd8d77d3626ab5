"""The autopilot core both MAVLink dialects drive: arming, behaviours, estimator, timers.

A dialect (:mod:`sitl.px4_dialect`, :mod:`sitl.ardupilot_dialect`) turns MAVLink modes and
commands into calls here, and reads back the behaviour to report its own mode. The core
knows no MAVLink. Behaviours:

* ``IDLE``: on the ground, disarmed, or armed with the rotors idling.
* ``TAKEOFF``: climb vertically at ``takeoff_speed_mps`` to the target height, then ``HOLD``.
* ``HOLD``: hold the position where the hold began (brake, then stay).
* ``EXTERNAL``: follow the latest external set point (OFFBOARD / GUIDED).
* ``LAND``: descend at ``land_speed_mps`` above the take-off point's floor; once on the
  floor the land detector waits ``disarm_after_land_s`` and disarms.
* ``RTL``: climb (never descend) to the return altitude above home, fly to home at it, then
  land there — PX4's ``RTL_RETURN_ALT`` / ArduPilot's ``RTL_ALT`` behaviour (PX4
  ``RtlDirect::on_active`` climb → return → descend → land; ArduCopter ``ModeRTL`` climb →
  return → final descent → land).

Timers run on the simulated time passed to :meth:`AutopilotCore.step` (never the wall clock).

Whether a position estimate exists is the :class:`sitl.estimator.Estimator`'s business
(``position_valid``); the failsafes that follow from losing it are the dialects'.
"""

from __future__ import annotations

import enum
import logging
import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from rhtl.frames import quat_to_euler
from sitl.controller import CascadeController, FlightTarget
from sitl.errors import SitlError
from sitl.estimator import Estimator
from sitl.vehicle import Quadrotor

log = logging.getLogger(__name__)


class Behaviour(enum.Enum):
    IDLE = "idle"
    TAKEOFF = "takeoff"
    HOLD = "hold"
    EXTERNAL = "external"
    LAND = "land"
    RTL = "rtl"


class ArmRefused(SitlError):
    """Arming or disarming refused; ``str()`` says why (sent as STATUSTEXT)."""


@dataclass
class AutopilotSettings:
    """Tunable behaviour (the dialects expose these as parameters)."""

    takeoff_speed_mps: float = 1.5
    land_speed_mps: float = 0.7
    disarm_after_land_s: float = 2.0
    disarm_preflight_s: float = 10.0  # armed on the ground without taking off


class AutopilotCore:
    def __init__(
        self,
        vehicle: Quadrotor,
        controller: CascadeController,
        settings: AutopilotSettings,
        estimator: Estimator,
    ) -> None:
        self.vehicle = vehicle
        self.controller = controller
        self.settings = settings
        self.estimator = estimator
        self.armed = False
        self.behaviour = Behaviour.IDLE
        self.external_target = FlightTarget()
        self._hold_pos: np.ndarray = vehicle.state.pos_enu_m.copy()
        self._takeoff_target_z = 0.0
        self._armed_at_s = 0.0
        self._touchdown_at_s: float | None = None
        self._now_s = 0.0
        self._rtl_alt_z = 0.0
        self._rtl_home_xy = (0.0, 0.0)
        self._rtl_climbed = False
        self.listeners: list[Callable[[str, str], None]] = []  # (event, reason)
        self.ground_z_m = 0.0

    # ------------------------------------------------------------------ queries
    @property
    def in_air(self) -> bool:
        return not self.vehicle.state.on_ground

    def position_valid(self) -> bool:
        return self.estimator.local_xy_valid

    def yaw_enu_rad(self) -> float:
        return quat_to_euler(tuple(self.vehicle.state.q_enu_flu_wxyz))[2]

    # ------------------------------------------------------------------ commands
    def arm(self) -> None:
        """Arm; the dialect has run its pre-arm checks."""
        if self.armed:
            return
        self.armed = True
        self._armed_at_s = self._now_s
        self.controller.reset()
        if self.behaviour is not Behaviour.EXTERNAL:
            self.behaviour = Behaviour.IDLE if not self.in_air else Behaviour.HOLD
        self._emit("armed", "command")

    def disarm(self, force: bool = False, reason: str = "command") -> None:
        if not self.armed:
            return
        if self.in_air and not force:
            raise ArmRefused("Disarming denied: not landed")
        self.armed = False
        self.behaviour = Behaviour.IDLE
        self._touchdown_at_s = None
        self._emit("disarmed", reason)

    def takeoff(self, height_m: float) -> None:
        if not self.armed:
            raise ArmRefused("Takeoff denied: not armed")
        self._hold_pos = self.vehicle.state.pos_enu_m.copy()
        self._takeoff_target_z = self.ground_z_m + height_m
        self.behaviour = Behaviour.TAKEOFF
        self._touchdown_at_s = None

    def hold(self) -> None:
        self._hold_pos = self.vehicle.state.pos_enu_m.copy()
        if self.armed and (self.in_air or self.behaviour is not Behaviour.IDLE):
            self.behaviour = Behaviour.HOLD if self.in_air else Behaviour.IDLE

    def land(self) -> None:
        self._hold_pos = self.vehicle.state.pos_enu_m.copy()
        self.behaviour = Behaviour.LAND if self.armed else Behaviour.IDLE
        self._touchdown_at_s = None

    def follow_external(self, target: FlightTarget | None = None) -> None:
        if target is not None:
            self.external_target = target
        self.behaviour = Behaviour.EXTERNAL

    def set_external_target(self, target: FlightTarget) -> None:
        self.external_target = target

    def rtl(self, home_enu_m: tuple[float, float, float], return_alt_m: float) -> None:
        """Return to ``home_enu_m`` at ``return_alt_m`` above it (never lower than now)."""
        z = self.vehicle.state.pos_enu_m[2]
        self._rtl_alt_z = max(float(z), home_enu_m[2] + return_alt_m)
        self._rtl_home_xy = (home_enu_m[0], home_enu_m[1])
        self._hold_pos = self.vehicle.state.pos_enu_m.copy()
        self._rtl_climbed = False
        self._touchdown_at_s = None
        self.behaviour = Behaviour.RTL if self.armed and self.in_air else self.behaviour
        if self.armed and not self.in_air:
            self.land()

    def terminate(self, reason: str) -> None:
        """Flight termination: motors off wherever the vehicle is."""
        if self.armed:
            self.armed = False
            self.behaviour = Behaviour.IDLE
            self._emit("disarmed", reason)

    # ------------------------------------------------------------------ the loop
    def step(self, now_s: float, dt_s: float) -> None:
        self._now_s = now_s
        s = self.vehicle.state
        if not self.armed:
            self.vehicle.set_rotor_commands(np.zeros(4))
            self.controller.reset()
            return

        target = self._target()
        if self.behaviour is Behaviour.IDLE and not self.in_air:
            # armed on the ground: rotors at idle, waiting for a take-off
            self.vehicle.set_rotor_commands(
                np.full(4, 0.05 * self.vehicle.params.max_thrust_per_rotor_n)
            )
            self.controller.reset()
            if now_s - self._armed_at_s > self.settings.disarm_preflight_s:
                self.disarm(reason="auto-disarm: no take-off")
            return

        cmd = self.controller.rotor_commands_n(s, target, dt_s, integrate=self.in_air)
        self.vehicle.set_rotor_commands(cmd)

        if self.behaviour is Behaviour.TAKEOFF and s.pos_enu_m[2] >= self._takeoff_target_z - 0.05:
            self._hold_pos = np.array(
                [self._hold_pos[0], self._hold_pos[1], self._takeoff_target_z]
            )
            self.behaviour = Behaviour.HOLD
            self._emit("takeoff_complete", "altitude reached")
        if self.behaviour is Behaviour.RTL:
            self._rtl_progress()
        if self.behaviour in (Behaviour.LAND, Behaviour.EXTERNAL) and not self.in_air:
            if self._touchdown_at_s is None:
                self._touchdown_at_s = now_s
            elif now_s - self._touchdown_at_s >= self.settings.disarm_after_land_s:
                self.disarm(reason="landed")
        elif self.in_air:
            self._touchdown_at_s = None

    def _rtl_progress(self) -> None:
        p = self.vehicle.state.pos_enu_m
        if not self._rtl_climbed and p[2] >= self._rtl_alt_z - 0.1:
            self._rtl_climbed = True
        hx, hy = self._rtl_home_xy
        if self._rtl_climbed and math.hypot(p[0] - hx, p[1] - hy) < 0.2:
            self._hold_pos = np.array([hx, hy, p[2]])
            self.behaviour = Behaviour.LAND
            self._emit("rtl_landing", "home reached")

    def _target(self) -> FlightTarget:
        s = self.vehicle.state
        hp = self._hold_pos
        nan = math.nan
        if self.behaviour is Behaviour.RTL:
            if not self._rtl_climbed:
                return FlightTarget(pos_enu_m=(hp[0], hp[1], self._rtl_alt_z))
            hx, hy = self._rtl_home_xy
            return FlightTarget(pos_enu_m=(hx, hy, self._rtl_alt_z))
        if self.behaviour is Behaviour.TAKEOFF:
            dz = self._takeoff_target_z - s.pos_enu_m[2]
            vz = min(
                self.settings.takeoff_speed_mps, max(-self.settings.takeoff_speed_mps, 1.5 * dz)
            )
            return FlightTarget(pos_enu_m=(hp[0], hp[1], nan), vel_enu_mps=(nan, nan, vz))
        if self.behaviour is Behaviour.LAND:
            height = s.pos_enu_m[2] - self.ground_z_m
            vz = (
                -self.settings.land_speed_mps
                if height > 0.3
                else -0.5 * self.settings.land_speed_mps
            )
            return FlightTarget(pos_enu_m=(hp[0], hp[1], nan), vel_enu_mps=(nan, nan, vz))
        if self.behaviour is Behaviour.EXTERNAL:
            return self.external_target
        return FlightTarget(pos_enu_m=(hp[0], hp[1], hp[2]))

    def _emit(self, event: str, reason: str) -> None:
        log.info("autopilot: %s (%s)", event, reason)
        for fn in self.listeners:
            fn(event, reason)
