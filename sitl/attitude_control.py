"""Inner loops of the emulated autopilot: attitude P → body-rate PID → mixer.

Design decisions:

* The attitude error is the quaternion ``q_err = q^-1 * q_des`` in the body frame; the rate
  set point is ``2 K_att sign(w) (x, y, z)`` of it. As PX4's ``AttitudeControl`` does, the
  thrust axis is given priority over the heading (reduced attitude plus a weighted yaw).
* The rate loop outputs an angular acceleration (``K_p e + K_i ∫e - K_d w'``, in 1/s² units),
  multiplied by the inertia plus the gyroscopic term ``w × I w`` to give a torque, so the
  gains are independent of the vehicle's size.
* The mixer inverts the rotor allocation of :class:`sitl.vehicle.VehicleParams`. On
  saturation it gives up yaw first, then scales roll/pitch down so the collective thrust
  (and the height) is kept, then clips.

Everything is in the FLU body frame; quaternions are (w, x, y, z).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from rhtl.frames import quat_conjugate, quat_multiply
from sitl.vehicle import VehicleParams


@dataclass(frozen=True)
class AttitudeGains:
    attitude_p_per_s: tuple[float, float, float] = (
        6.5,
        6.5,
        2.8,
    )  # PX4 MC_ROLL_P, MC_PITCH_P, MC_YAW_P
    max_rate_radps: tuple[float, float, float] = (
        3.8,
        3.8,
        1.6,
    )  # ~220 deg/s roll/pitch, ~90 deg/s yaw
    rate_p_per_s: tuple[float, float, float] = (18.0, 18.0, 8.0)
    rate_i_per_s2: tuple[float, float, float] = (10.0, 10.0, 5.0)
    rate_d: tuple[float, float, float] = (0.15, 0.15, 0.0)
    rate_i_limit_radps2: float = 5.0


class AttitudeController:
    """Attitude P: desired attitude → body rate set point [rad/s].

    Tilt first, as PX4's AttitudeControl: the desired attitude is split into the shortest
    rotation that aligns the thrust axis ("reduced" attitude) and the remaining yaw, of which
    only the fraction ``yaw_w = K_yaw / K_roll`` is asked for at once; the error is then
    tracked with the roll gain on all axes."""

    def __init__(self, gains: AttitudeGains) -> None:
        kp = gains.attitude_p_per_s
        self._yaw_w = min(max(kp[2] / kp[0], 0.0), 1.0)
        self._kp = (kp[0], kp[1], kp[0])
        self._max = tuple(gains.max_rate_radps)

    def rate_setpoint_flu_radps(
        self,
        q_enu_flu_wxyz: np.ndarray,
        q_des_enu_flu_wxyz: np.ndarray,
        yaw_rate_ff_radps: float = 0.0,
    ) -> np.ndarray:
        # plain floats: this runs every physics step and numpy is slow on 3-vectors
        q = (
            float(q_enu_flu_wxyz[0]),
            float(q_enu_flu_wxyz[1]),
            float(q_enu_flu_wxyz[2]),
            float(q_enu_flu_wxyz[3]),
        )
        qd = (
            float(q_des_enu_flu_wxyz[0]),
            float(q_des_enu_flu_wxyz[1]),
            float(q_des_enu_flu_wxyz[2]),
            float(q_des_enu_flu_wxyz[3]),
        )
        ax, ay, az = _body_z(q)
        bx, by, bz = _body_z(qd)
        cx, cy, cz = ay * bz - az * by, az * bx - ax * bz, ax * by - ay * bx
        tw = 1.0 + ax * bx + ay * by + az * bz
        n = math.sqrt(tw * tw + cx * cx + cy * cy + cz * cz)
        if n < 1e-6:  # thrust axes opposite: no reduced attitude, go for the full one
            qd_full = qd
        else:
            qd_red = quat_multiply((tw / n, cx / n, cy / n, cz / n), q)
            mw, _, _, mz = quat_multiply(quat_conjugate(qd_red), qd)
            if mw < 0:
                mw, mz = -mw, -mz
            mw = min(max(mw, -1.0), 1.0)
            mz = min(max(mz, -1.0), 1.0)
            yaw_part = (
                math.cos(self._yaw_w * math.acos(mw)),
                0.0,
                0.0,
                math.sin(self._yaw_w * math.asin(mz)),
            )
            qd_full = quat_multiply(qd_red, yaw_part)
        ew, ex, ey, ez = quat_multiply(quat_conjugate(q), qd_full)
        k = 2.0 if ew >= 0.0 else -2.0
        kp, mx = self._kp, self._max
        r0 = k * kp[0] * ex
        r1 = k * kp[1] * ey
        r2 = k * kp[2] * ez + yaw_rate_ff_radps
        return np.array(
            [min(max(r0, -mx[0]), mx[0]), min(max(r1, -mx[1]), mx[1]), min(max(r2, -mx[2]), mx[2])]
        )


def _body_z(q: tuple[float, float, float, float]) -> tuple[float, float, float]:
    w, x, y, z = q
    return (2 * (x * z + w * y), 2 * (y * z - w * x), 1 - 2 * (x * x + y * y))


class RateController:
    """Body-rate PID → torque [N·m] (FLU). Plain floats: it runs every physics step."""

    def __init__(self, gains: AttitudeGains, params: VehicleParams) -> None:
        self._kp = tuple(gains.rate_p_per_s)
        self._ki = tuple(gains.rate_i_per_s2)
        self._kd = tuple(gains.rate_d)
        self._i_lim = gains.rate_i_limit_radps2
        self._inertia = tuple(params.inertia_kgm2)
        self._integral = [0.0, 0.0, 0.0]
        self._prev_rate: tuple[float, float, float] | None = None

    def reset(self) -> None:
        self._integral = [0.0, 0.0, 0.0]
        self._prev_rate = None

    def torque_flu_nm(
        self,
        rate_sp_flu_radps: np.ndarray,
        rate_flu_radps: np.ndarray,
        dt_s: float,
        integrate: bool = True,
    ) -> np.ndarray:
        w = (float(rate_flu_radps[0]), float(rate_flu_radps[1]), float(rate_flu_radps[2]))
        prev = self._prev_rate
        self._prev_rate = w
        lim = self._i_lim
        acc = [0.0, 0.0, 0.0]
        for i in range(3):
            err = float(rate_sp_flu_radps[i]) - w[i]
            if integrate:
                self._integral[i] = min(
                    max(self._integral[i] + self._ki[i] * err * dt_s, -lim), lim
                )
            d_rate = 0.0 if prev is None else (w[i] - prev[i]) / dt_s
            acc[i] = self._kp[i] * err + self._integral[i] - self._kd[i] * d_rate
        ix, iy, iz = self._inertia
        # tau = I a + w x (I w)
        hx, hy, hz = ix * w[0], iy * w[1], iz * w[2]
        return np.array(
            [
                ix * acc[0] + w[1] * hz - w[2] * hy,
                iy * acc[1] + w[2] * hx - w[0] * hz,
                iz * acc[2] + w[0] * hy - w[1] * hx,
            ]
        )


class Mixer:
    """Collective thrust [N] and torques [N·m] → per-rotor thrust commands [N]."""

    def __init__(self, params: VehicleParams) -> None:
        self._alloc_inv = np.linalg.inv(params.allocation_matrix())
        self._max = params.max_thrust_per_rotor_n

    def rotor_thrust_n(self, thrust_n: float, torque_flu_nm: np.ndarray) -> np.ndarray:
        wrench = np.array([thrust_n, torque_flu_nm[0], torque_flu_nm[1], torque_flu_nm[2]])
        out = self._alloc_inv @ wrench
        if out.min() >= 0.0 and out.max() <= self._max:
            return out
        # saturated: scale yaw down first, then roll/pitch, so the collective thrust (and
        # with it the height) is kept; clip what still does not fit
        base = self._alloc_inv @ np.array([thrust_n, 0.0, 0.0, 0.0])
        rp = self._alloc_inv @ np.array([0.0, torque_flu_nm[0], torque_flu_nm[1], 0.0])
        yaw = out - base - rp
        k_rp = self._fit(base, rp)
        if k_rp < 1.0:
            return np.clip(base + k_rp * rp, 0.0, self._max)
        k_yaw = self._fit(base + rp, yaw)
        return np.clip(base + rp + k_yaw * yaw, 0.0, self._max)

    def _fit(self, base: np.ndarray, delta: np.ndarray) -> float:
        """The largest k in [0, 1] with base + k delta inside [0, max] for every rotor."""
        k = 1.0
        for b, d in zip(base, delta, strict=True):
            if d > 0 and b + d > self._max:
                k = min(k, max(0.0, (self._max - b) / d))
            elif d < 0 and b + d < 0.0:
                k = min(k, max(0.0, -b / d))
        return k
