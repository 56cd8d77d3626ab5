"""The vision process over real zenoh sessions: frames from the SITL renderer and poses
from a test publisher, observations checked against the floor's truth."""

from __future__ import annotations

import queue
from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np
import pytest
import zenoh

from rhtl import keys
from rhtl.messages import CameraFrame, MocapPose, Observation
from rhtl.mission import Mission
from rhtl.processes import free_tcp_port
from rhtl.zenoh_config import open_session
from sitl.camera import FloorRenderer
from sitl.floor import Floor
from vision.process import VisionProcess, VisionSettings
from vision.testing import cell_flight, paper_like_mission

TIMEOUT_S = 10.0


@dataclass
class Rig:
    mission: Mission
    pub: zenoh.Session
    endpoint: str
    observations: queue.Queue[Observation]
    frame_pub: zenoh.Publisher
    pose_pub: zenoh.Publisher


@pytest.fixture
def rig() -> Iterator[Rig]:
    mission = paper_like_mission()
    endpoint = f"tcp/127.0.0.1:{free_tcp_port()}"
    pub = open_session(listen=[endpoint])
    obs: queue.Queue[Observation] = queue.Queue()
    sub = pub.declare_subscriber(
        keys.vision_observation(), lambda s: obs.put(Observation.from_bytes(s.payload.to_bytes()))
    )
    r = Rig(
        mission,
        pub,
        endpoint,
        obs,
        # this test expects an observation for every frame it sends: never drop one
        pub.declare_publisher(
            keys.camera_frame(), congestion_control=zenoh.CongestionControl.BLOCK
        ),
        pub.declare_publisher(keys.mocap_pose(), express=True),
    )
    try:
        yield r
    finally:
        sub.undeclare()
        pub.close()


def wait_for_seq(rig: Rig, seq: int) -> Observation:
    while True:
        o = rig.observations.get(timeout=TIMEOUT_S)
        if o.frame_seq == seq:
            return o


def connect(rig: Rig, renderer: FloorRenderer) -> None:
    """Publish frames until the vision process answers (no blind sleeps), then wait for
    the answer to the last one sent, so no warm-up frame is still in flight."""
    img = renderer.render({}, (1.0, 1.0, 1.0), (1, 0, 0, 0), np.random.default_rng(0))
    for k in range(int(TIMEOUT_S / 0.1)):
        rig.frame_pub.put(
            CameraFrame(-10.0 + 1e-3 * k, 10**6 + k, renderer.intrinsics, img).to_bytes()
        )
        try:
            got = rig.observations.get(timeout=0.1).frame_seq
            break
        except queue.Empty:
            continue
    else:
        pytest.fail("vision process never answered")
    if got != 10**6 + k:
        wait_for_seq(rig, 10**6 + k)


@pytest.mark.slow  # long: out of the fast lane
def test_process_publishes_one_fused_observation_per_frame(rig: Rig) -> None:
    m = rig.mission
    session = open_session(connect=[rig.endpoint])
    proc = VisionProcess(session, m)
    try:
        renderer = FloorRenderer(m, seed=4)
        connect(rig, renderer)
        floor = Floor(m)
        rng = np.random.default_rng(9)
        path = [(3, 1), (3, 2), (3, 3), (4, 3), (4, 4), (4, 5), (4, 6), (5, 6)]
        n = correct = 0
        prev = None
        for seq, s in enumerate(cell_flight(m, path, rate_hz=30.0)):
            t = 1.0 + s.t_s
            floor.update(t, s.pos_enu_m)
            # motion capture at 120 Hz: four captures per frame, the last one at the frame time
            p1 = np.asarray(s.pos_enu_m)
            p0 = p1 if prev is None else np.asarray(prev.pos_enu_m)
            for k in range(3, -1, -1):
                p = tuple(p1 + (p0 - p1) * k / 4)
                rig.pose_pub.put(MocapPose(t - k / 120, p, s.quat_enu_flu_wxyz, seq).to_bytes())
            prev = s
            img = renderer.render(floor.labels(), s.pos_enu_m, s.quat_enu_flu_wxyz, rng)
            rig.frame_pub.put(CameraFrame(t, seq, renderer.intrinsics, img).to_bytes())
            try:
                o = wait_for_seq(rig, seq)
            except queue.Empty:
                pytest.fail(f"no observation of frame {seq}: {proc.stats}")
            assert o.t_s == t
            true_cell = m.grid.cell_at_enu_m(s.pos_enu_m[0], s.pos_enu_m[1])
            if o.vehicle_cell != true_cell:  # the frame overtook its poses: extrapolated
                x, y = s.pos_enu_m[0] / m.grid.cell_m, s.pos_enu_m[1] / m.grid.cell_m
                near_border_m = min(abs(x - round(x)), abs(y - round(y))) * m.grid.cell_m
                assert near_border_m < 0.01, (seq, o.vehicle_cell, true_cell, proc.stats)
            assert [c.cell for c in o.cells] == list(
                m.grid.window(o.vehicle_cell, m.vehicle.sensing)
            )
            truth = floor.labels()
            for c in o.cells:
                want = truth.get(c.cell, "free")
                assert not (want in m.spec.avoid and c.label == "free")
                if c.label != "unknown":
                    n += 1
                    correct += c.label == want
        assert n > 2000 and correct / n >= 0.995
        assert proc.stats.frames_bad == 0
    finally:
        proc.close()
        session.close()


def test_frames_without_pose_and_bad_messages(rig: Rig) -> None:
    m = rig.mission
    session = open_session(connect=[rig.endpoint])
    proc = VisionProcess(session, m)
    try:
        renderer = FloorRenderer(m)
        connect(rig, renderer)
        img = renderer.render({}, (1.0, 1.0, 1.0), (1, 0, 0, 0), np.random.default_rng(0))
        # frames with no pose at all (no capture yet): at once, without cells
        rig.frame_pub.put(CameraFrame(1.0, 1, renderer.intrinsics, img).to_bytes())
        o = wait_for_seq(rig, 1)
        assert o.t_s == 1.0 and o.vehicle_cell is None and o.cells == ()
        # captures lagging far behind (last at 2 s): the frame at 5 s is held until the
        # next frame comes, then goes out without cells (never with a wrong pose)
        rig.pose_pub.put(MocapPose(2.0, (1.0, 1.0, 1.0), (1, 0, 0, 0)).to_bytes())
        assert proc.wait_for(lambda st: st.poses_in == 1, TIMEOUT_S)
        rig.frame_pub.put(CameraFrame(5.0, 2, renderer.intrinsics, img).to_bytes())
        assert proc.wait_for(lambda st: st.frames_held_for_pose == 1, TIMEOUT_S)
        rig.frame_pub.put(CameraFrame(5.5, 3, renderer.intrinsics, img).to_bytes())
        assert proc.wait_for(lambda st: st.frames_held_for_pose == 2, TIMEOUT_S), proc.stats
        o = wait_for_seq(rig, 2)
        assert o.t_s == 5.0 and o.vehicle_cell is None and o.cells == ()
        # the frame at 5.5 s waits for its capture; it comes, with a gap from 2 s to 5.6 s
        # too long to interpolate across: no cells either
        rig.pose_pub.put(MocapPose(5.6, (1.0, 1.0, 1.0), (1, 0, 0, 0)).to_bytes())
        o = wait_for_seq(rig, 3)
        assert o.t_s == 5.5 and o.vehicle_cell is None and o.cells == ()
        # garbage on both keys is counted and ignored; the process keeps working
        handled = proc.stats.frames_handled
        rig.frame_pub.put(b"not a frame")
        assert proc.wait_for(lambda st: st.frames_handled > handled, TIMEOUT_S)
        poses = proc.stats.poses_in
        rig.pose_pub.put(b"nope")
        rig.pose_pub.put(MocapPose(5.9, (1.0, 1.0, 1.0), (1, 0, 0, 0)).to_bytes())
        rig.pose_pub.put(MocapPose(6.0, (1.0, 1.0, 1.0), (1, 0, 0, 0)).to_bytes())
        # >=: the count of the 5.6 s pose may land after `poses` was read (its observation
        # can go out first); failed twice in CI with ==
        assert proc.wait_for(lambda st: st.poses_in >= poses + 2 and st.poses_bad == 1, TIMEOUT_S)
        rig.frame_pub.put(CameraFrame(6.0, 4, renderer.intrinsics, img).to_bytes())
        o = wait_for_seq(rig, 4)
        assert o.vehicle_cell == (1, 1) and len(o.cells) == 16  # window clipped at the grid edge
        assert proc.stats.frames_bad == 1 and proc.stats.poses_bad == 1
        assert proc.stats.frames_without_pose >= 4
    finally:
        proc.close()
        session.close()


class _EagerSession:
    """A session whose subscriptions deliver a sample the moment they are declared, as
    zenoh may (its callback thread runs while the constructor is still going)."""

    def __init__(self, payload_for: dict[str, bytes]) -> None:
        self.payload_for = payload_for
        self.errors: list[BaseException] = []

    def declare_publisher(self, key: str, **_kw: object) -> object:
        class _Pub:
            def put(self, *_a: object, **_k: object) -> None: ...

            def undeclare(self) -> None: ...

        return _Pub()

    def declare_subscriber(self, key: str, callback) -> object:  # type: ignore[no-untyped-def]
        data = self.payload_for.get(str(key))
        if data is not None:

            class _Sample:
                payload = zenoh.ZBytes(data)
                key_expr = key
                source_info = None

            try:
                callback(_Sample())
            except BaseException as exc:  # what zenoh's thread would have logged
                self.errors.append(exc)

        class _Sub:
            def undeclare(self) -> None: ...

        return _Sub()


@pytest.mark.parametrize("lockstep", [False, True])
def test_a_pose_arriving_while_the_process_starts_is_taken(lockstep: bool) -> None:
    """An outside tester saw `AttributeError: 'VisionProcess' object has no attribute
    '_pose_seq_in'` in a vision log: the pose subscription was declared before the state
    its callback updates."""
    pose = MocapPose(1.0, (1.0, 1.0, 1.2), (1.0, 0.0, 0.0, 0.0), seq=7).to_bytes()
    session = _EagerSession({keys.mocap_pose(keys.DEFAULT_VEHICLE): pose})
    proc = VisionProcess(session, paper_like_mission(), VisionSettings(lockstep=lockstep))  # type: ignore[arg-type]
    try:
        assert session.errors == []
        assert proc.stats.poses_in == 1
    finally:
        proc.close()
