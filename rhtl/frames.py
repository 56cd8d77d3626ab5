"""Frames, units and the ENU <-> NED conversion, in one module.

World frames: **ENU** (x east, y north, z up) is the motion-capture and planner frame;
**NED** (x north, y east, z down) is MAVLink's LOCAL_NED. Body frames: **FLU** (x forward,
y left, z up) pairs with ENU, **FRD** (x forward, y right, z down) with NED, as in ROS/PX4.

Quaternions are always ordered **(w, x, y, z)**, Hamilton convention, and a quaternion
named ``q_a_b`` rotates vectors from frame b into frame a (``v_a = q_a_b * v_b``).

Camera: the optical frame CAM has x to the right of the image, y down the image and z along
the optical axis. It is mounted looking straight down with the top of the image towards the
body's front, so ``R_FLU_FROM_CAM`` maps CAM axes to FLU: x_cam = -y_flu, y_cam = -x_flu,
z_cam = -z_flu.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

Vec3 = tuple[float, float, float]
Quat = tuple[float, float, float, float]

# Rotation matrix taking ENU vectors to NED vectors (and back: it is its own inverse).
R_NED_FROM_ENU = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
# FLU -> FRD body (also its own inverse).
R_FRD_FROM_FLU = np.diag([1.0, -1.0, -1.0])
# Camera optical frame -> FLU body.
R_FLU_FROM_CAM = np.array([[0.0, -1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
# A motion-capture system's world axes -> ENU, by its up axis: Z-up systems (Vicon, QTM,
# Motive set to Z up) are ENU already; Y-up (Motive's default: x, y up, z = x cross y, i.e.
# south when x is east) maps (x, y, z) to (x, -z, y).
R_ENU_FROM_MOCAP = {
    "z": np.eye(3),
    "y": np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]]),
}


def enu_to_ned(v_enu: Sequence[float]) -> Vec3:
    """A position, velocity or acceleration vector from ENU to NED."""
    return (float(v_enu[1]), float(v_enu[0]), -float(v_enu[2]))


def ned_to_enu(v_ned: Sequence[float]) -> Vec3:
    """A position, velocity or acceleration vector from NED to ENU."""
    return (float(v_ned[1]), float(v_ned[0]), -float(v_ned[2]))


def yaw_enu_to_ned(yaw_enu_rad: float) -> float:
    """Heading from ENU (counter-clockwise from east) to NED (clockwise from north), in (-pi, pi]."""
    return wrap_pi(math.pi / 2.0 - yaw_enu_rad)


def yaw_ned_to_enu(yaw_ned_rad: float) -> float:
    return wrap_pi(math.pi / 2.0 - yaw_ned_rad)


def wrap_pi(angle_rad: float) -> float:
    """Wrap an angle to (-pi, pi]."""
    a = math.fmod(angle_rad + math.pi, 2.0 * math.pi)
    if a <= 0.0:
        a += 2.0 * math.pi
    return a - math.pi


# ----------------------------------------------------------------------------- quaternions


def quat_to_matrix(q_wxyz: Sequence[float]) -> np.ndarray:
    """Rotation matrix of a unit quaternion (w, x, y, z)."""
    w, x, y, z = (float(c) for c in q_wxyz)
    n = math.sqrt(w * w + x * x + y * y + z * z)
    if n == 0.0:
        raise ValueError("zero quaternion")
    w, x, y, z = w / n, x / n, y / n, z / n
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def matrix_to_quat(r: np.ndarray) -> Quat:
    """Unit quaternion (w, x, y, z) with w >= 0 of a rotation matrix (Shepperd's method)."""
    m = np.asarray(r, dtype=float)
    tr = m[0, 0] + m[1, 1] + m[2, 2]
    if tr > 0:
        s = math.sqrt(tr + 1.0) * 2
        w, x, y, z = (
            0.25 * s,
            (m[2, 1] - m[1, 2]) / s,
            (m[0, 2] - m[2, 0]) / s,
            (m[1, 0] - m[0, 1]) / s,
        )
    elif m[0, 0] > m[1, 1] and m[0, 0] > m[2, 2]:
        s = math.sqrt(1.0 + m[0, 0] - m[1, 1] - m[2, 2]) * 2
        w, x, y, z = (
            (m[2, 1] - m[1, 2]) / s,
            0.25 * s,
            (m[0, 1] + m[1, 0]) / s,
            (m[0, 2] + m[2, 0]) / s,
        )
    elif m[1, 1] > m[2, 2]:
        s = math.sqrt(1.0 + m[1, 1] - m[0, 0] - m[2, 2]) * 2
        w, x, y, z = (
            (m[0, 2] - m[2, 0]) / s,
            (m[0, 1] + m[1, 0]) / s,
            0.25 * s,
            (m[1, 2] + m[2, 1]) / s,
        )
    else:
        s = math.sqrt(1.0 + m[2, 2] - m[0, 0] - m[1, 1]) * 2
        w, x, y, z = (
            (m[1, 0] - m[0, 1]) / s,
            (m[0, 2] + m[2, 0]) / s,
            (m[1, 2] + m[2, 1]) / s,
            0.25 * s,
        )
    if w < 0:
        w, x, y, z = -w, -x, -y, -z
    n = math.sqrt(w * w + x * x + y * y + z * z)
    return (w / n, x / n, y / n, z / n)


def quat_multiply(a: Sequence[float], b: Sequence[float]) -> Quat:
    """Hamilton product a * b of (w, x, y, z) quaternions."""
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return (
        aw * bw - ax * bx - ay * by - az * bz,
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
    )


def quat_conjugate(q_wxyz: Sequence[float]) -> Quat:
    """Conjugate (w, -x, -y, -z): the inverse rotation of a unit quaternion."""
    return (q_wxyz[0], -q_wxyz[1], -q_wxyz[2], -q_wxyz[3])


def quat_from_euler(roll_rad: float, pitch_rad: float, yaw_rad: float) -> Quat:
    """(w, x, y, z) from intrinsic Z-Y-X (yaw, then pitch, then roll) Euler angles."""
    cr, sr = math.cos(roll_rad / 2), math.sin(roll_rad / 2)
    cp, sp = math.cos(pitch_rad / 2), math.sin(pitch_rad / 2)
    cy, sy = math.cos(yaw_rad / 2), math.sin(yaw_rad / 2)
    return (
        cr * cp * cy + sr * sp * sy,
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
    )


def quat_to_euler(q_wxyz: Sequence[float]) -> Vec3:
    """(roll, pitch, yaw) in radians, Z-Y-X convention, of a (w, x, y, z) quaternion."""
    w, x, y, z = q_wxyz
    roll = math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = math.asin(max(-1.0, min(1.0, 2 * (w * y - z * x))))
    yaw = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return (roll, pitch, yaw)


def mocap_pose_to_enu(
    pos_m: Sequence[float], q_world_body_wxyz: Sequence[float], up_axis: str
) -> tuple[Vec3, Quat]:
    """A motion-capture pose (position in the system's world axes, attitude of the rigid
    body in them) as (``pos_enu_m``, ``quat_enu_flu_wxyz``). The body's axes are taken to
    be the world's when the body was defined with the vehicle level and facing +x, so the
    same axis map ``M`` applies to both sides: ``R_enu_flu = M R M^T``."""
    m = R_ENU_FROM_MOCAP[up_axis]
    p = m @ np.asarray(pos_m, dtype=float)
    r = m @ quat_to_matrix(q_world_body_wxyz) @ m.T
    return (float(p[0]), float(p[1]), float(p[2])), matrix_to_quat(r)


def quat_enu_flu_to_ned_frd(q_enu_flu_wxyz: Sequence[float]) -> Quat:
    """Attitude of the body from (ENU world, FLU body) to (NED world, FRD body)."""
    r = R_NED_FROM_ENU @ quat_to_matrix(q_enu_flu_wxyz) @ R_FRD_FROM_FLU
    return matrix_to_quat(r)


def quat_ned_frd_to_enu_flu(q_ned_frd_wxyz: Sequence[float]) -> Quat:
    """Attitude of the body from (NED world, FRD body) to (ENU world, FLU body)."""
    r = R_NED_FROM_ENU @ quat_to_matrix(q_ned_frd_wxyz) @ R_FRD_FROM_FLU
    return matrix_to_quat(r)
