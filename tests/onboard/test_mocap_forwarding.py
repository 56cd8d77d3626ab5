"""Mocap forwarding (pure parts and a real zenoh session): velocity estimate, ENU→NED
conversion of the vision estimate, event-driven rate limiting. (The motion-capture bridges'
axis maps are tested in tests/mocap.)"""

from __future__ import annotations

import math
import threading

import numpy as np
import pytest

from onboard.backend import VisionPose
from onboard.mocap_forwarder import (
    MocapForwarder,
    MocapSubscriber,
    VelocityEstimator,
    vision_pose_from_mocap,
)
from rhtl import keys
from rhtl.clock import ManualClock
from rhtl.frames import quat_from_euler, quat_to_euler
from rhtl.messages import MocapPose
from sitl.testing import free_tcp_port


def test_velocity_estimate_is_the_least_squares_slope() -> None:
    est = VelocityEstimator(window_s=0.06)
    rng = np.random.default_rng(1)
    v_true = np.array([0.4, -0.2, 0.1])
    for k in range(60):
        t = k / 120.0
        est.add(
            MocapPose(
                t,
                tuple(np.array([1.0, 2.0, 1.0]) + v_true * t + rng.normal(0, 0.0005, 3)),
                (1, 0, 0, 0),
                k,
            )
        )
    v = est.velocity_enu_mps()
    assert v is not None and np.allclose(v, v_true, atol=0.03)
    assert VelocityEstimator().velocity_enu_mps() is None


def test_vision_pose_is_ned_frd() -> None:
    yaw_enu = 0.3  # 0.3 rad counter-clockwise from east
    q = quat_from_euler(0.0, 0.0, yaw_enu)
    vp = vision_pose_from_mocap(MocapPose(2.5, (1.0, 2.0, 1.2), q, 7), np.array([0.5, 0.0, -0.1]))
    assert vp.pos_ned_m == (2.0, 1.0, -1.2)
    assert vp.vel_ned_mps == (0.0, 0.5, 0.1)
    assert vp.t_usec == 2_500_000
    roll, pitch, yaw_ned = quat_to_euler(vp.quat_ned_frd_wxyz)
    assert abs(roll) < 1e-9 and abs(pitch) < 1e-9
    assert yaw_ned == pytest.approx(math.pi / 2 - yaw_enu)


class RecordingBackend:
    def __init__(self) -> None:
        self.poses: list[VisionPose] = []

    def send_vision_pose(self, pose: VisionPose) -> None:
        self.poses.append(pose)


def test_forwarder_rate_limits_real_zenoh_poses_to_40_hz() -> None:
    from rhtl.zenoh_config import open_session

    ep = f"tcp/127.0.0.1:{free_tcp_port()}"
    a = open_session(listen=[ep])
    b = open_session(connect=[ep])
    try:
        clock = ManualClock()
        sub = MocapSubscriber(b, clock)
        backend = RecordingBackend()
        fwd = MocapForwarder(backend, sub, clock, rate_hz=40.0).start()
        got = threading.Event()
        sub.add_listener(lambda p: got.set() if p.seq == 239 else None)
        pub = a.declare_publisher(keys.mocap_pose())
        # wait until the peers have met: publish until the subscriber sees something
        for _ in range(200):
            pub.put(MocapPose(0.0, (0, 0, 0), (1, 0, 0, 0), 0).to_bytes())
            if sub.wait_first(0.02) is not None:
                break
        assert sub.latest() is not None
        for k in range(1, 240):  # 2 s of 120 Hz capture
            pub.put(MocapPose(k / 120.0, (k / 240.0, 0.0, 1.0), (1, 0, 0, 0), k).to_bytes())
        assert got.wait(5.0)
        fwd.stop()
        ts = [p.t_usec / 1e6 for p in backend.poses]
        assert 75 <= len(ts) <= 83  # 40 Hz over 2 s
        assert min(np.diff(ts)) >= 0.95 / 40.0 - 1e-9
        assert backend.poses[-1].vel_ned_mps == pytest.approx((0.0, 0.5, 0.0), abs=0.01)
        pose, t_clock, _ = sub.latest_sample()
        assert pose is not None and pose.seq == 239 and t_clock == 0.0
    finally:
        b.close()
        a.close()
