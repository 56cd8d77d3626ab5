"""ENU <-> NED and quaternion conventions: round trips and known rotations."""

import math

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st

from rhtl import frames

finite = st.floats(-1e3, 1e3, allow_nan=False)
angle = st.floats(-math.pi, math.pi, allow_nan=False)


@given(finite, finite, finite)
def test_vector_round_trip(x, y, z):
    v = (x, y, z)
    assert frames.ned_to_enu(frames.enu_to_ned(v)) == pytest.approx(v)


def test_vector_axes():
    # east in ENU is y (east) in NED; up is -down
    assert frames.enu_to_ned((1.0, 0.0, 0.0)) == (0.0, 1.0, -0.0)
    assert frames.enu_to_ned((0.0, 2.0, 3.0)) == (2.0, 0.0, -3.0)


def test_yaw_conversions():
    # facing east: ENU yaw 0, NED yaw +pi/2; facing north: ENU pi/2, NED 0
    assert frames.yaw_enu_to_ned(0.0) == pytest.approx(math.pi / 2)
    assert frames.yaw_enu_to_ned(math.pi / 2) == pytest.approx(0.0)
    for a in np.linspace(-3, 3, 13):
        assert frames.yaw_ned_to_enu(frames.yaw_enu_to_ned(a)) == pytest.approx(frames.wrap_pi(a))


def _same_angle(a: float, b: float, atol: float = 1e-9) -> bool:
    """Equal as angles: pi and -pi are one heading."""
    return abs(frames.wrap_pi(a - b)) <= atol


@settings(max_examples=200)
@given(angle, st.floats(-1.4, 1.4), angle)
@example(-0.9753476383630422, 1.052293263181388, -math.pi)  # yaw comes back as +pi
@example(math.pi, 0.3, -math.pi)
def test_quaternion_round_trips(roll, pitch, yaw):
    q = frames.quat_from_euler(roll, pitch, yaw)
    back_euler = frames.quat_to_euler(q)
    assert all(
        _same_angle(a, b) for a, b in zip(back_euler, (roll, pitch, yaw), strict=True)
    ) or abs(abs(pitch) - math.pi / 2) < 1e-3
    r = frames.quat_to_matrix(q)
    q2 = frames.matrix_to_quat(r)
    assert np.allclose(frames.quat_to_matrix(q2), r, atol=1e-12)
    q_ned = frames.quat_enu_flu_to_ned_frd(q)
    back = frames.quat_ned_frd_to_enu_flu(q_ned)
    assert np.allclose(frames.quat_to_matrix(back), r, atol=1e-12)


def test_attitude_conversion_known_headings():
    # Body facing east, level: ENU yaw 0 -> NED yaw +90 deg, no roll/pitch.
    q_ned = frames.quat_enu_flu_to_ned_frd(frames.quat_from_euler(0, 0, 0))
    roll, pitch, yaw = frames.quat_to_euler(q_ned)
    assert (roll, pitch) == pytest.approx((0.0, 0.0), abs=1e-12)
    assert yaw == pytest.approx(math.pi / 2)
    # Nose-up pitch stays nose-up (sign flips with the axis conventions).
    q_ned = frames.quat_enu_flu_to_ned_frd(
        frames.quat_from_euler(0.0, -0.2, 0.0)
    )  # FLU: -pitch about y-left = nose up
    _, pitch_ned, _ = frames.quat_to_euler(q_ned)
    assert pitch_ned == pytest.approx(0.2)


def test_quaternion_multiply_matches_matrices():
    a = frames.quat_from_euler(0.1, 0.2, 0.3)
    b = frames.quat_from_euler(-0.4, 0.5, 1.0)
    ab = frames.quat_multiply(a, b)
    assert np.allclose(
        frames.quat_to_matrix(ab), frames.quat_to_matrix(a) @ frames.quat_to_matrix(b)
    )


def test_quaternion_conjugate_is_the_inverse_rotation():
    q = frames.quat_from_euler(0.3, -0.2, 2.0)
    assert frames.quat_multiply(q, frames.quat_conjugate(q)) == pytest.approx((1.0, 0.0, 0.0, 0.0))
    assert np.allclose(frames.quat_to_matrix(frames.quat_conjugate(q)), frames.quat_to_matrix(q).T)


def test_camera_mount_is_a_rotation_looking_down():
    r = frames.R_FLU_FROM_CAM
    assert np.allclose(r @ r.T, np.eye(3)) and np.linalg.det(r) == pytest.approx(1.0)
    assert np.allclose(r @ [0, 0, 1], [0, 0, -1])  # optical axis points down
    assert np.allclose(r @ [0, -1, 0], [1, 0, 0])  # image up is body forward
