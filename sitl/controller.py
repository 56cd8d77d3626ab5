"""The full control cascade, from a flight target to rotor thrust commands.

``FlightTarget`` says, per ENU axis, whether the position (with an optional velocity
feed-forward) or only the velocity is controlled, plus the heading. :class:`CascadeController`
runs position P → velocity PI → feedback-linearised thrust and attitude (the outer loop, at
a fifth of the physics rate: 50 Hz, as PX4's position controller) → attitude P → rate PID →
mixer (the inner loop, every physics step; :mod:`sitl.position_control`,
:mod:`sitl.attitude_control`). The controller reads the true state: the emulated estimator is perfect while valid
(the SITL's point is the protocol and the closed loop, not estimator errors).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from rhtl.frames import quat_to_euler, wrap_pi
from sitl.attitude_control import AttitudeController, AttitudeGains, Mixer, RateController
from sitl.position_control import (
    PositionController,
    PositionGains,
    VelocityController,
    collective_thrust_n,
    limit_velocity_enu_mps,
    thrust_and_attitude,
)
from sitl.vehicle import VehicleParams, VehicleState, body_z_enu

_NAN3 = (math.nan, math.nan, math.nan)


@dataclass(frozen=True)
class FlightTarget:
    """What the outer loop tracks. NaN components are not controlled: an axis with a
    position tracks it (velocity as feed-forward), an axis with only a velocity tracks the
    velocity, an axis with neither is braked to zero velocity. ``yaw_enu_rad`` NaN keeps the
    current heading; ``yaw_rate_radps`` is used when the yaw is NaN."""

    pos_enu_m: tuple[float, float, float] = _NAN3
    vel_enu_mps: tuple[float, float, float] = _NAN3
    accel_ff_enu_mps2: tuple[float, float, float] = _NAN3
    yaw_enu_rad: float = math.nan
    yaw_rate_radps: float = 0.0


@dataclass(frozen=True)
class SpeedLimits:
    max_xy_mps: float = 5.0
    max_up_mps: float = 3.0
    max_down_mps: float = 1.5


@dataclass
class ControllerTelemetry:
    """Internal set points, kept for tests and MAVLink telemetry."""

    vel_sp_enu_mps: np.ndarray = field(default_factory=lambda: np.zeros(3))
    accel_sp_enu_mps2: np.ndarray = field(default_factory=lambda: np.zeros(3))
    thrust_n: float = 0.0
    q_sp_enu_flu_wxyz: np.ndarray = field(default_factory=lambda: np.array([1.0, 0.0, 0.0, 0.0]))


class CascadeController:
    def __init__(
        self,
        params: VehicleParams,
        position_gains: PositionGains | None = None,
        attitude_gains: AttitudeGains | None = None,
        limits: SpeedLimits | None = None,
        outer_every: int = 5,
    ) -> None:
        self.params = params
        self.position_gains = position_gains or PositionGains()
        att = attitude_gains or AttitudeGains()
        self.limits = limits or SpeedLimits()
        self._pos = PositionController(
            self.position_gains,
            self.limits.max_xy_mps,
            self.limits.max_up_mps,
            self.limits.max_down_mps,
        )
        self._vel = VelocityController(self.position_gains)
        self._att = AttitudeController(att)
        self._rate = RateController(att, params)
        self._mixer = Mixer(params)
        self._yaw_hold: float | None = None
        self.telemetry = ControllerTelemetry()
        self.outer_every = max(1, int(outer_every))
        self._outer_countdown = 0
        self._f_enu_n = np.array([0.0, 0.0, params.hover_thrust_n])
        self._q_sp = np.array([1.0, 0.0, 0.0, 0.0])
        self._yaw_rate_ff = 0.0

    def reset(self) -> None:
        self._vel.reset()
        self._rate.reset()
        self._yaw_hold = None
        self._outer_countdown = 0

    def rotor_commands_n(
        self, state: VehicleState, target: FlightTarget, dt_s: float, integrate: bool = True
    ) -> np.ndarray:
        """One control step of ``dt_s``: the outer loop (position, velocity, thrust vector and
        attitude set point) runs every ``outer_every`` calls, the inner loop every call."""
        if self._outer_countdown <= 0:
            self._outer_countdown = self.outer_every
            self._outer(state, target, dt_s * self.outer_every, integrate)
        self._outer_countdown -= 1
        thrust_n = collective_thrust_n(
            self._f_enu_n, body_z_enu(state.q_enu_flu_wxyz), self.params, self.position_gains
        )
        rate_sp = self._att.rate_setpoint_flu_radps(
            state.q_enu_flu_wxyz, self._q_sp, self._yaw_rate_ff
        )
        torque = self._rate.torque_flu_nm(rate_sp, state.rate_flu_radps, dt_s, integrate)
        self.telemetry.thrust_n = thrust_n
        return self._mixer.rotor_thrust_n(thrust_n, torque)

    def _outer(
        self, state: VehicleState, target: FlightTarget, dt_s: float, integrate: bool
    ) -> None:
        pos = state.pos_enu_m
        vel_sp = np.zeros(3)
        need_pos = False
        for i in range(3):
            if not math.isnan(target.pos_enu_m[i]):
                need_pos = True
        vel_from_pos = (
            self._pos.velocity_setpoint_enu_mps(
                np.array([0.0 if math.isnan(p) else p for p in target.pos_enu_m]), pos
            )
            if need_pos
            else vel_sp
        )
        for i in range(3):
            v_ff = target.vel_enu_mps[i]
            v_ff = 0.0 if math.isnan(v_ff) else v_ff
            vel_sp[i] = vel_from_pos[i] + v_ff if not math.isnan(target.pos_enu_m[i]) else v_ff
        lim = self.limits
        vel_sp = limit_velocity_enu_mps(vel_sp, lim.max_xy_mps, lim.max_up_mps, lim.max_down_mps)
        acc_ff = np.array([0.0 if math.isnan(a) else a for a in target.accel_ff_enu_mps2])
        acc_sp = self._vel.accel_setpoint_enu_mps2(
            vel_sp, state.vel_enu_mps, dt_s, acc_ff, integrate
        )

        if not math.isnan(target.yaw_enu_rad):
            yaw_sp = target.yaw_enu_rad
            self._yaw_hold = None
            self._yaw_rate_ff = 0.0
        else:
            if self._yaw_hold is None:
                self._yaw_hold = quat_to_euler(tuple(state.q_enu_flu_wxyz))[2]
            self._yaw_hold = wrap_pi(self._yaw_hold + target.yaw_rate_radps * dt_s)
            yaw_sp = self._yaw_hold
            self._yaw_rate_ff = target.yaw_rate_radps
        self._f_enu_n, self._q_sp = thrust_and_attitude(
            acc_sp, yaw_sp, state.vel_enu_mps, self.params, self.position_gains
        )
        t = self.telemetry
        t.vel_sp_enu_mps, t.accel_sp_enu_mps2, t.q_sp_enu_flu_wxyz = vel_sp, acc_sp, self._q_sp
