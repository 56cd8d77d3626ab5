"""Outer loops of the emulated autopilot (the paper's Sec. V-B): position P → velocity PI
→ desired acceleration → thrust and attitude by inverting the translational dynamics.

Design decisions:

* All vectors are ENU world (metres, m/s, m/s²); yaw is ENU (counter-clockwise from east).
* Velocity PI with anti-windup (the integral grows only while the acceleration is not
  saturated and the velocity error is within ``vel_i_band_mps``) plus an acceleration
  feed-forward.
* Feedback linearisation: the model ``m a = R e_z T - m g e_z - c v`` is solved for the
  thrust vector ``f = m (a_des + g e_z) + c v``; the body z axis is ``f / |f|`` (tilt limited
  to ``max_tilt_rad``), the heading is the desired yaw, and the collective thrust is the one whose vertical
  component along the *current* body z axis is ``f_z``, so a vehicle whose attitude lags
  does not lose height.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from rhtl.frames import matrix_to_quat
from sitl.vehicle import VehicleParams, cross3, norm3


@dataclass(frozen=True)
class PositionGains:
    pos_p_per_s: tuple[float, float, float] = (1.0, 1.0, 1.2)
    vel_p_per_s: tuple[float, float, float] = (3.0, 3.0, 4.0)
    vel_i_per_s2: tuple[float, float, float] = (0.4, 0.4, 0.8)
    vel_i_limit_mps2: float = 2.0
    vel_i_band_mps: float = 0.15  # integrate only while |velocity error| is below this
    max_horizontal_accel_mps2: float = 5.0
    max_up_accel_mps2: float = 4.0
    max_down_accel_mps2: float = 4.0
    max_tilt_rad: float = math.radians(35.0)
    min_thrust_fraction: float = 0.08  # of the maximum, so the vehicle keeps attitude authority


class PositionController:
    """Position error → velocity set point, with speed limits."""

    def __init__(
        self, gains: PositionGains, max_xy_mps: float, max_up_mps: float, max_down_mps: float
    ):
        self._kp = np.array(gains.pos_p_per_s)
        self.max_xy_mps = max_xy_mps
        self.max_up_mps = max_up_mps
        self.max_down_mps = max_down_mps

    def velocity_setpoint_enu_mps(
        self, pos_sp_enu_m: np.ndarray, pos_enu_m: np.ndarray
    ) -> np.ndarray:
        v = self._kp * (pos_sp_enu_m - pos_enu_m)
        return limit_velocity_enu_mps(v, self.max_xy_mps, self.max_up_mps, self.max_down_mps)


def limit_velocity_enu_mps(
    v: np.ndarray, max_xy: float, max_up: float, max_down: float
) -> np.ndarray:
    out = np.array(v, dtype=float)
    xy = math.hypot(out[0], out[1])
    if xy > max_xy > 0:
        out[:2] *= max_xy / xy
    out[2] = min(max(out[2], -max_down), max_up)
    return out


class VelocityController:
    """Velocity PI → desired acceleration [m/s²] (ENU)."""

    def __init__(self, gains: PositionGains) -> None:
        self._g = gains
        self._kp = np.array(gains.vel_p_per_s)
        self._ki = np.array(gains.vel_i_per_s2)
        self._integral = np.zeros(3)

    def reset(self) -> None:
        self._integral = np.zeros(3)

    def accel_setpoint_enu_mps2(
        self,
        vel_sp_enu_mps: np.ndarray,
        vel_enu_mps: np.ndarray,
        dt_s: float,
        accel_ff_enu_mps2: np.ndarray | None = None,
        integrate: bool = True,
    ) -> np.ndarray:
        err = vel_sp_enu_mps - vel_enu_mps
        acc = self._kp * err + self._integral
        if accel_ff_enu_mps2 is not None:
            acc = acc + accel_ff_enu_mps2
        limited = self._limit(acc)
        if integrate:
            saturated = np.abs(limited - acc) > 1e-9
            # conditional integration: only near the set point (the dynamics are inverted
            # exactly, so the integral is for small model errors, not for transients)
            hold = (saturated & (np.sign(err) == np.sign(acc))) | (
                np.abs(err) > self._g.vel_i_band_mps
            )
            grow = np.where(hold, 0.0, self._ki * err * dt_s)
            lim = self._g.vel_i_limit_mps2
            self._integral = np.clip(self._integral + grow, -lim, lim)
        return limited

    def _limit(self, acc: np.ndarray) -> np.ndarray:
        g = self._g
        out = np.array(acc, dtype=float)
        xy = math.hypot(out[0], out[1])
        if xy > g.max_horizontal_accel_mps2:
            out[:2] *= g.max_horizontal_accel_mps2 / xy
        out[2] = min(max(out[2], -g.max_down_accel_mps2), g.max_up_accel_mps2)
        return out


def thrust_and_attitude(
    accel_sp_enu_mps2: np.ndarray,
    yaw_sp_enu_rad: float,
    vel_enu_mps: np.ndarray,
    params: VehicleParams,
    gains: PositionGains,
) -> tuple[np.ndarray, np.ndarray]:
    """Invert the translational dynamics: (thrust vector f [N] in ENU, desired q_enu_flu
    (w, x, y, z)). The collective thrust is ``f`` projected on the current body z axis
    (:func:`collective_thrust_n`)."""
    f = params.mass_kg * accel_sp_enu_mps2 + params.linear_drag_ns_per_m * vel_enu_mps
    f[2] += params.mass_kg * params.gravity_mps2
    min_up = gains.min_thrust_fraction * params.max_total_thrust_n
    if f[2] < min_up:
        f[2] = min_up
    # tilt limit: keep the vertical component, shorten the horizontal one
    xy = math.hypot(f[0], f[1])
    max_xy = f[2] * math.tan(gains.max_tilt_rad)
    if xy > max_xy:
        f[:2] *= max_xy / xy
    z_b = f / norm3(f)
    x_c = np.array([math.cos(yaw_sp_enu_rad), math.sin(yaw_sp_enu_rad), 0.0])
    y_b = cross3(z_b, x_c)
    y_b /= norm3(y_b)
    x_b = cross3(y_b, z_b)
    r_des = np.column_stack([x_b, y_b, z_b])
    return f, np.array(matrix_to_quat(r_des))


def collective_thrust_n(
    f_enu_n: np.ndarray, body_z_enu: np.ndarray, params: VehicleParams, gains: PositionGains
) -> float:
    """The thrust along the current body z axis whose vertical component is the desired
    one (height is kept while the attitude catches up), within the motor range."""
    thrust_n = float(f_enu_n[2]) / max(float(body_z_enu[2]), 0.5)
    return min(
        max(thrust_n, gains.min_thrust_fraction * params.max_total_thrust_n),
        params.max_total_thrust_n,
    )
