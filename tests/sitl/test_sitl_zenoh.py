"""The SITL's zenoh side with real sessions: the simulated clock (>= 200 Hz), motion
capture at 120 Hz of simulated time with its latency and noise, remote fault injection
(a mocap dropout window), floor truth, and camera frames checked against the ground truth."""

from __future__ import annotations

import math
import threading
import time

import numpy as np
import pytest
from sitl_mav_client import LOITER, OUTDOOR_PX4, MavClient
from tests_paths import PAPER_MISSION

from rhtl import keys
from rhtl.frames import R_FLU_FROM_CAM, quat_to_matrix
from rhtl.messages import CameraFrame, ClockTick, FloorTruth, MocapPose
from rhtl.mission import load_mission
from rhtl.zenoh_config import open_session

SPEED = 4.0


class Collector:
    def __init__(self, session, key, decode):
        self.items: list = []
        self._cond = threading.Condition()
        self._decode = decode
        self.sub = session.declare_subscriber(key, self._on)

    def _on(self, sample):
        item = self._decode(sample.payload.to_bytes())
        with self._cond:
            self.items.append(item)
            self._cond.notify_all()

    def wait(self, predicate, timeout_s, what):
        deadline = time.monotonic() + timeout_s
        with self._cond:
            while not predicate(self.items):
                left = deadline - time.monotonic()
                if left <= 0:
                    raise TimeoutError(f"timed out waiting for {what} ({len(self.items)} received)")
                self._cond.wait(min(left, 0.05))
            return list(self.items)


@pytest.fixture
def zsession(sitl):
    s = open_session(connect=[sitl.zenoh_endpoint])
    yield s
    s.close()


@pytest.mark.parametrize("sitl", [{"speed": SPEED}], indirect=True)
def test_clock_and_mocap_rates(sitl, zsession):
    clock = Collector(zsession, keys.sim_clock(), ClockTick.from_bytes)
    mocap = Collector(zsession, keys.mocap_pose(), MocapPose.from_bytes)
    w0 = time.monotonic()
    first = clock.wait(lambda xs: len(xs) >= 1, 10.0, "a clock tick")[0]
    ticks = clock.wait(
        lambda xs: len(xs) > 2 and xs[-1].t_s - xs[0].t_s >= 2.0 * SPEED, 10.0, "2 s of clock"
    )
    # --speed is kept: simulated time per wall time (first-tick latency aside); a loaded
    # machine may make it slower (the pacer slows down rather than bursting), never faster
    assert 0.5 * SPEED < (ticks[-1].t_s - first.t_s) / (time.monotonic() - w0) < 1.1 * SPEED
    poses = mocap.wait(
        lambda xs: len(xs) > 2 and xs[-1].t_s - xs[0].t_s >= 2.0, 10.0, "2 s of mocap"
    )
    t_ticks = np.array([t.t_s for t in ticks])
    assert np.all(np.diff(t_ticks) > 0)
    assert len(t_ticks) / (t_ticks[-1] - t_ticks[0]) >= 200.0  # ClockTick at >= 200 Hz of sim time
    assert ticks[-1].speed == SPEED
    # none lost on loopback once the subscription is established: zenoh may not deliver
    # what is published while a new subscriber's declaration is still reaching the
    # publisher (seen once on a loaded machine: seqs 5-10 of the first dozen missing, then
    # none), so the first 0.25 s of samples are not counted
    settled = [p for p in poses if p.t_s >= poses[0].t_s + 0.25]
    t = np.array([p.t_s for p in settled])
    seq = np.array([p.seq for p in settled])
    assert np.all(np.diff(seq) == 1)
    assert np.allclose(np.diff(t), 1.0 / 120.0, atol=1e-6)  # 120 Hz capture times
    truth = sitl.truth()
    pos = np.array([p.pos_enu_m for p in poses])
    assert np.allclose(pos.mean(axis=0), truth["start_enu_m"], atol=0.002)  # on the start cell
    assert 0.0001 < pos[:, 0].std() < 0.002  # 0.5 mm noise
    q = np.array(poses[-1].quat_enu_flu_wxyz)
    assert abs(np.linalg.norm(q) - 1.0) < 1e-9 and q[0] > 0.99  # level, heading east (ENU yaw 0)


@pytest.mark.parametrize("sitl", [{"speed": SPEED}], indirect=True)
def test_mocap_dropout_window_from_the_control_api(sitl, zsession):
    mocap = Collector(zsession, keys.mocap_pose(), MocapPose.from_bytes)
    first = mocap.wait(lambda xs: len(xs) > 5, 10.0, "mocap")
    t0 = first[-1].t_s + 0.5
    answer = sitl.set_faults(session=zsession, mocap_dropout_windows_s=[[t0, t0 + 1.0]])
    assert answer["faults"]["mocap_dropout_windows_s"] == [[t0, t0 + 1.0]]
    poses = mocap.wait(lambda xs: xs[-1].t_s > t0 + 1.5, 10.0, "mocap after the window")
    t = np.array([p.t_s for p in poses])
    gaps = np.diff(t)
    i = int(np.argmax(gaps))
    assert gaps[i] == pytest.approx(
        1.0 + 1.0 / 120.0, abs=0.01
    )  # the window, one sample period wide
    assert t[i] < t0 <= t[i + 1] - 1.0 + 1e-6
    assert sitl.control({"op": "stats"}, session=zsession)["faults"]["mocap_dropped"] >= 119


@pytest.mark.parametrize(
    "sitl", [{"speed": 2.0, "camera": True, "extra_args": OUTDOOR_PX4}], indirect=True
)
def test_camera_frames_match_the_ground_truth(sitl, zsession):
    floor = Collector(zsession, keys.sim_floor(), FloorTruth.from_bytes)
    frames = Collector(zsession, keys.camera_frame(), CameraFrame.from_bytes)
    truth_msg = floor.wait(lambda xs: len(xs) >= 1, 10.0, "floor truth")[0]
    labels = dict(truth_msg.labels)
    assert (
        labels[(3, 1)] == "photo" and labels[(5, 10)] == "upload"
    )  # static requests of the paper mission
    c = MavClient(sitl.pymavlink_url)
    try:
        c.heartbeat(10.0)
        c.ready_outdoors()
        assert c.command(400, 1) == 0
        assert c.command(22, 0, 0, 0, math.nan, math.nan, math.nan, math.nan) == 0
        c.wait(lambda: c.px4_mode == LOITER and c.altitude_m() > 1.15, 20.0, "hover at 1.2 m")
        c.wait_sim_time(c.sim_time_s + 1.0, 5.0)
    finally:
        c.close()
    n0 = len(frames.items)
    got = frames.wait(lambda xs: len(xs) >= n0 + 10, 10.0, "10 frames in hover")[n0:]
    t = np.array([f.t_s for f in got])
    assert np.allclose(
        np.diff(t), 1.0 / 30.0, atol=0.0045
    )  # 30 Hz of sim time (on the 4 ms step grid)
    f = got[-1]
    k = f.intrinsics
    assert f.image_bgr.shape == (240, 320, 3) and (k.width, k.height) == (320, 240)
    truth = sitl.truth()
    pos = np.array(truth["pos_enu_m"])
    r_enu_cam = quat_to_matrix(truth["quat_enu_flu_wxyz"]) @ R_FLU_FROM_CAM
    grid = load_mission(PAPER_MISSION).grid

    def pixel_of(east_m, north_m):
        p_cam = r_enu_cam.T @ (np.array([east_m, north_m, 0.0]) - pos)
        return k.fx * p_cam[0] / p_cam[2] + k.cx, k.fy * p_cam[1] / p_cam[2] + k.cy

    def patch(cell):
        u, v = pixel_of(*grid.center_enu_m(cell))
        assert 5 <= u < k.width - 5 and 5 <= v < k.height - 5, (cell, u, v)
        return (
            f.image_bgr[int(v) - 4 : int(v) + 5, int(u) - 4 : int(u) + 5]
            .reshape(-1, 3)
            .mean(axis=0)
        )

    b, g, r = patch((3, 1))  # photo: green
    assert g > 100 and g > 2 * b and g > 2 * r
    for free_cell in ((4, 1), (3, 2), (2, 1)):  # east, north, west neighbours are free
        b, g, r = patch(free_cell)
        assert min(b, g, r) > 120 and max(b, g, r) - min(b, g, r) < 40, free_cell
    # the image's top is the body's front (east): the east neighbour is above the centre
    assert pixel_of(*grid.center_enu_m((4, 1)))[1] < k.cy


@pytest.mark.parametrize(
    "sitl",
    [{"speed": SPEED, "camera": True, "extra_args": ["--camera-drop-rate", "0.3"]}],
    indirect=True,
)
def test_camera_frame_drops(sitl, zsession):
    frames = Collector(zsession, keys.camera_frame(), CameraFrame.from_bytes)
    got = frames.wait(lambda xs: len(xs) >= 40, 20.0, "40 frames")
    seq = np.array([f.seq for f in got])
    assert np.all(np.diff(seq) >= 1)
    missing = int((np.diff(seq) - 1).sum())
    # about 30 % never sent (zenoh may drop a few more stale frames on a loaded machine)
    assert 0.15 < missing / (seq[-1] - seq[0]) < 0.6
    stats = sitl.control({"op": "stats"}, session=zsession)
    assert (
        0.2
        < stats["faults"]["camera_dropped"]
        / (stats["frames_rendered"] + stats["faults"]["camera_dropped"])
        < 0.4
    )
