"""Pose plausibility, pure: each fault from hand-made streams, and none on a real one."""

from __future__ import annotations

import math

import pytest

from onboard.pose_plausibility import PosePlausibility
from rhtl.messages import MocapPose

Q = (1.0, 0.0, 0.0, 0.0)


def _stream(n: int = 50, speed_mps: float = 1.0, hz: float = 120.0) -> list[MocapPose]:
    return [MocapPose(k / hz, (speed_mps * k / hz, 0.0, 1.0), Q, k) for k in range(n)]


def test_a_plausible_stream_has_no_fault() -> None:
    p = PosePlausibility()
    for pose in _stream(speed_mps=3.0):
        assert p.check_pose(pose) is None
        assert p.check_estimate(pose.t_s, pose, (pose.pos_enu_m[0] + 0.2, 0.1, 1.0)) is None


@pytest.mark.parametrize(
    ("bad", "kind"),
    [
        (MocapPose(0.1, (0.4, 0.0, 1.0), Q, 60), "time_backwards"),
        (MocapPose(0.43, (0.4, 0.0, 1.0), Q, 3), "seq_backwards"),
        (MocapPose(0.43, (1.0, 0.0, 1.0), Q, 60), "too_fast"),
        (MocapPose(49 / 120, (0.8, 0.0, 1.0), Q, 60), "too_fast"),  # same time, moved 0.4 m
        (MocapPose(9.0, (0.4, 0.0, 1.0), Q, 60), "time_jump"),
    ],
)
def test_each_fault(bad: MocapPose, kind: str) -> None:
    p = PosePlausibility()
    for pose in _stream():
        assert p.check_pose(pose) is None
    f = p.check_pose(bad)
    assert f is not None and f.kind == kind, f


def test_estimate_disagreement_must_last() -> None:
    p = PosePlausibility()
    poses = _stream(200)
    for pose in poses[:20]:  # baseline: the autopilot's frame is offset by (5, -2)
        assert p.check_estimate(pose.t_s, pose, (pose.pos_enu_m[0] + 5, -2.0, 1.0)) is None
    t_bad = poses[20].t_s
    faults = [
        (pose.t_s, p.check_estimate(pose.t_s, pose, (pose.pos_enu_m[0] + 5.6, -2.0, 1.0)))
        for pose in poses[20:]
    ]
    first = next(t for t, f in faults if f is not None)
    assert math.isclose(first - t_bad, 0.3, abs_tol=0.02)
