"""A second publisher on the pose key is refused and reported (issue 14.4), over real zenoh
sessions: the SITL-like publisher puts with source info, a forger publishes +0.6 m poses
from another session, and the ground station's pose tracker keeps only the first stream."""

from __future__ import annotations

import threading
import time

from rhtl import keys
from rhtl.messages import MocapPose
from rhtl.pose_stream import PoseStream
from rhtl.processes import free_tcp_port
from rhtl.publisher_lock import put_with_source
from rhtl.zenoh_config import open_session


def _pose(seq: int, x: float) -> bytes:
    return MocapPose(0.01 * seq, (x, 1.0, 1.0), (1.0, 0.0, 0.0, 0.0), seq).to_bytes()


def _wait(pred, timeout_s: float = 5.0) -> bool:
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if pred():
            return True
        time.sleep(0.01)
    return pred()


def test_poses_from_a_second_publisher_are_refused_and_reported() -> None:
    ep = f"tcp/127.0.0.1:{free_tcp_port()}"
    ground = open_session(listen=[ep], security=None)
    mocap = open_session(connect=[ep], security=None)
    forger = open_session(connect=[ep], security=None)
    try:
        tracker = PoseStream(keep=1000)
        reported: list[str] = []
        seen = threading.Event()
        tracker.publisher.on_second_publisher = lambda why: (reported.append(why), seen.set())
        sub = ground.declare_subscriber(keys.mocap_pose(), tracker.on_sample)
        real = mocap.declare_publisher(keys.mocap_pose())
        fake = forger.declare_publisher(keys.mocap_pose())
        k = 0
        assert _wait(lambda: (put_with_source(real, _pose(k, 1.0), k), tracker.latest())[1])
        for k in range(1, 40):
            put_with_source(real, _pose(k, 1.0), k)
            put_with_source(fake, _pose(k, 1.6), k)  # forged +0.6 m, with its own source
            fake.put(_pose(k, 1.6))  # and anonymously
            time.sleep(0.005)
        assert seen.wait(5.0)
        assert _wait(lambda: tracker.publisher.refused >= 60)
        assert all(p.pos_enu_m[0] == 1.0 for p in tracker.track)
        assert "second publisher" in reported[0] and len(reported) == 2  # two other sources
        sub.undeclare()
    finally:
        for s in (forger, mocap, ground):
            s.close()
