"""Quadrotor rigid-body dynamics: the "truth" the rest of the SITL measures and controls.

Design decisions:

* World frame ENU (x east, y north, z up, metres) with the floor at ``z = 0``; body frame
  FLU (x forward, y left, z up). The attitude is the unit quaternion ``q_enu_flu`` ordered
  **(w, x, y, z)** that rotates body vectors into ENU (see :mod:`rhtl.frames`).
* Four rotors in an X, numbered as PX4's quad-X: 1 front-right (CCW), 2 back-left (CCW),
  3 front-left (CW), 4 back-right (CW). Each produces thrust along body +z and a reaction
  torque about body z proportional to its thrust (``yaw_moment_per_thrust_m``).
* First-order motor lag on each rotor's thrust (``motor_tau_s``), thrust clamped to
  ``[0, max_thrust_per_rotor_n]``; linear translational and rotational drag; gravity.
* Ground contact: the floor is rigid. While the vehicle rests on it (at or below ``z = 0``
  and not climbing) it sits level at ``z = 0``, horizontal motion stops (friction) and only
  a take-off thrust larger than the weight lifts it off.
* Fixed-step semi-implicit Euler integration (``step(dt_s)``); the quaternion is advanced
  with the exact exponential of the body rate over the step and renormalised. There is no
  randomness in the dynamics, so a run is deterministic given its inputs.

Parameters are close to PX4 SIH's defaults (about 1 kg, inertia 0.025/0.025/0.03 kg·m²,
5 N per rotor, motor time constant 0.05 s).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from rhtl.frames import quat_from_euler, quat_to_euler

GRAVITY_MPS2 = 9.80665


@dataclass(frozen=True)
class VehicleParams:
    """Physical parameters of the quadrotor (SI units, names carry them)."""

    mass_kg: float = 1.0
    inertia_kgm2: tuple[float, float, float] = (0.025, 0.025, 0.03)  # about body x, y, z
    arm_length_m: float = 0.2  # centre to rotor
    max_thrust_per_rotor_n: float = 5.0
    motor_tau_s: float = 0.05  # first-order thrust lag
    yaw_moment_per_thrust_m: float = 0.0125  # reaction torque [N·m] per newton of thrust
    linear_drag_ns_per_m: float = 0.1  # F_drag = -c v  [N / (m/s)]
    angular_drag_nms_per_rad: float = 0.003  # tau_drag = -c w  [N·m / (rad/s)]
    gravity_mps2: float = GRAVITY_MPS2

    @property
    def hover_thrust_n(self) -> float:
        return self.mass_kg * self.gravity_mps2

    @property
    def max_total_thrust_n(self) -> float:
        return 4.0 * self.max_thrust_per_rotor_n

    def rotor_positions_flu_m(self) -> np.ndarray:
        """(4, 2) rotor (x, y) positions in FLU, in PX4 quad-X order."""
        d = self.arm_length_m / math.sqrt(2.0)
        return np.array([[d, -d], [-d, d], [d, d], [-d, -d]])

    def rotor_yaw_signs(self) -> np.ndarray:
        """+1 where a rotor's reaction torque is about +z_FLU (CW rotors), -1 for CCW."""
        return np.array([-1.0, -1.0, 1.0, 1.0])

    def allocation_matrix(self) -> np.ndarray:
        """A with [T_total, tau_x, tau_y, tau_z]_FLU = A @ rotor_thrusts_n."""
        xy = self.rotor_positions_flu_m()
        return np.vstack(
            [
                np.ones(4),
                xy[:, 1],  # roll torque: y * F
                -xy[:, 0],  # pitch torque: -x * F
                self.rotor_yaw_signs() * self.yaw_moment_per_thrust_m,
            ]
        )


@dataclass
class VehicleState:
    """Mutable true state of the vehicle (ENU world, FLU body)."""

    pos_enu_m: np.ndarray = field(default_factory=lambda: np.zeros(3))
    vel_enu_mps: np.ndarray = field(default_factory=lambda: np.zeros(3))
    q_enu_flu_wxyz: np.ndarray = field(default_factory=lambda: np.array([1.0, 0.0, 0.0, 0.0]))
    rate_flu_radps: np.ndarray = field(default_factory=lambda: np.zeros(3))
    rotor_thrust_n: np.ndarray = field(default_factory=lambda: np.zeros(4))
    accel_enu_mps2: np.ndarray = field(default_factory=lambda: np.zeros(3))
    on_ground: bool = True


def cross3(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Cross product of two 3-vectors (np.cross is ~50x slower on tiny arrays)."""
    a0, a1, a2 = float(a[0]), float(a[1]), float(a[2])
    b0, b1, b2 = float(b[0]), float(b[1]), float(b[2])
    return np.array([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0])


def norm3(a: np.ndarray) -> float:
    return math.sqrt(float(a[0]) ** 2 + float(a[1]) ** 2 + float(a[2]) ** 2)


def body_z_enu(q_wxyz: np.ndarray) -> np.ndarray:
    """The body z axis (thrust direction) in ENU: the third column of the rotation."""
    w, x, y, z = float(q_wxyz[0]), float(q_wxyz[1]), float(q_wxyz[2]), float(q_wxyz[3])
    return np.array([2 * (x * z + w * y), 2 * (y * z - w * x), 1 - 2 * (x * x + y * y)])


def rotation_enu_from_flu(q_wxyz: np.ndarray) -> np.ndarray:
    w, x, y, z = q_wxyz
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


class Quadrotor:
    """The rigid body. Feed rotor thrust commands with :meth:`set_rotor_commands` and
    advance time with :meth:`step`."""

    def __init__(self, params: VehicleParams, pos_enu_m=(0.0, 0.0, 0.0), yaw_enu_rad: float = 0.0):
        self.params = params
        self.state = VehicleState()
        self.state.pos_enu_m = np.array(pos_enu_m, dtype=float)
        self.state.q_enu_flu_wxyz = np.array(quat_from_euler(0.0, 0.0, yaw_enu_rad))
        self.state.on_ground = self.state.pos_enu_m[2] <= 0.0
        self._cmd_n = np.zeros(4)
        self._alloc = params.allocation_matrix()
        self._inertia_t = tuple(float(x) for x in params.inertia_kgm2)

    def set_rotor_commands(self, thrust_n: np.ndarray) -> None:
        """Commanded thrust per rotor [N], clamped to the motor range."""
        self._cmd_n = np.clip(
            np.asarray(thrust_n, dtype=float), 0.0, self.params.max_thrust_per_rotor_n
        )

    def step(self, dt_s: float) -> None:
        p = self.params
        s = self.state
        # motor lag (exact discretisation of the first-order lag)
        alpha = 1.0 - math.exp(-dt_s / p.motor_tau_s)
        s.rotor_thrust_n = s.rotor_thrust_n + alpha * (self._cmd_n - s.rotor_thrust_n)
        thrust_n, tx, ty, tz = (float(x) for x in self._alloc @ s.rotor_thrust_n)

        # translational dynamics (plain floats: numpy is slow on 3-vectors)
        bx, by, bz = body_z_enu(s.q_enu_flu_wxyz)
        vx, vy, vz = (float(x) for x in s.vel_enu_mps)
        c, m = p.linear_drag_ns_per_m, p.mass_kg
        ax = (bx * thrust_n - c * vx) / m
        ay = (by * thrust_n - c * vy) / m
        az = (bz * thrust_n - c * vz) / m - p.gravity_mps2

        if s.on_ground and az <= 0.0:
            # resting on the floor: the normal force and friction cancel everything
            s.vel_enu_mps = np.zeros(3)
            s.accel_enu_mps2 = np.zeros(3)
            s.rate_flu_radps = np.zeros(3)
            s.pos_enu_m[2] = 0.0
            _, _, yaw = quat_to_euler(tuple(s.q_enu_flu_wxyz))
            s.q_enu_flu_wxyz = np.array(quat_from_euler(0.0, 0.0, yaw))
            return

        # rotational dynamics: I w' = tau - w x I w - c w
        ix, iy, iz = self._inertia_t
        wx, wy, wz = (float(x) for x in s.rate_flu_radps)
        hx, hy, hz = ix * wx, iy * wy, iz * wz
        cw = p.angular_drag_nms_per_rad
        wx_n = wx + dt_s * (tx - (wy * hz - wz * hy) - cw * wx) / ix
        wy_n = wy + dt_s * (ty - (wz * hx - wx * hz) - cw * wy) / iy
        wz_n = wz + dt_s * (tz - (wx * hy - wy * hx) - cw * wz) / iz

        s.on_ground = False
        vx, vy, vz = vx + ax * dt_s, vy + ay * dt_s, vz + az * dt_s
        s.vel_enu_mps = np.array([vx, vy, vz])
        s.pos_enu_m = s.pos_enu_m + s.vel_enu_mps * dt_s
        s.accel_enu_mps2 = np.array([ax, ay, az])
        s.rate_flu_radps = np.array([wx_n, wy_n, wz_n])
        s.q_enu_flu_wxyz = _integrate_quat(s.q_enu_flu_wxyz, s.rate_flu_radps, dt_s)
        if s.pos_enu_m[2] <= 0.0 and vz <= 0.0:
            # touchdown: the floor stops the vertical motion
            s.pos_enu_m[2] = 0.0
            s.vel_enu_mps = np.zeros(3)
            s.on_ground = True


def _integrate_quat(q: np.ndarray, w_body: np.ndarray, dt_s: float) -> np.ndarray:
    """q * exp(w dt / 2), renormalised."""
    rate = norm3(w_body)
    angle = rate * dt_s
    if angle < 1e-12:
        return q
    axis = w_body / rate
    half = 0.5 * angle
    dq = np.array([math.cos(half), *(math.sin(half) * axis)])
    qw, qx, qy, qz = q
    dw, dx, dy, dz = dq
    out = np.array(
        [
            qw * dw - qx * dx - qy * dy - qz * dz,
            qw * dx + qx * dw + qy * dz - qz * dy,
            qw * dy - qx * dz + qy * dw + qz * dx,
            qw * dz + qx * dy - qy * dx + qz * dw,
        ]
    )
    return out / math.sqrt(float(out @ out))
