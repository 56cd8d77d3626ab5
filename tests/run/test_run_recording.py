"""MCAP recording through foxglove-sdk: round trip over real zenoh sessions, Foxglove's
well-known schemas, UTC log times, garbage from peers never recorded, and a file cut short
anywhere read back up to its last complete chunk (the oracle: ``mcap``'s indexed reader on
the complete file, which this code does not use)."""

from __future__ import annotations

import json
import random
import shutil
import time
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader

from ground_station import recording as rec
from ground_station import recording_reader as reader
from rhtl import keys
from rhtl.clock import ManualClock, WallClock
from rhtl.messages import (
    CameraFrame,
    CameraIntrinsics,
    CellObservation,
    FloorTruth,
    MocapPose,
    Observation,
)
from rhtl.mission import parse_mission
from rhtl.processes import free_tcp_port
from rhtl.zenoh_config import open_session

REPO = Path(__file__).resolve().parents[2]
PAPER = parse_mission((REPO / "missions" / "paper.toml").read_text(), source="paper.toml")


@pytest.fixture
def sessions():
    port = free_tcp_port()
    publisher = open_session(listen=[f"tcp/127.0.0.1:{port}"])
    recorder_side = open_session(connect=[f"tcp/127.0.0.1:{port}"])
    yield publisher, recorder_side
    recorder_side.close()
    publisher.close()


def _pose(i: int, t0: float = 0.0) -> MocapPose:
    return MocapPose(
        t_s=t0 + 0.01 * i,
        pos_enu_m=(0.1 * i, 0.2, 1.2),
        quat_enu_flu_wxyz=(1.0, 0.0, 0.0, 0.0),
        seq=i,
    )


def record_a_little(recorder: rec.RunRecorder, clock: ManualClock) -> None:
    """A pose, a decision with a plan, a camera frame, an event: every channel gets one."""
    k = CameraIntrinsics(32, 24, 30.0, 30.0, 16.0, 12.0)
    frame = CameraFrame(clock.now_s(), 0, k, np.zeros((24, 32, 3), np.uint8))
    recorder.write_pose(MocapPose(clock.now_s(), (2.1, 0.9, 1.2), (1.0, 0.0, 0.0, 0.0), 0))
    recorder._enqueue(rec.CAMERA_TOPIC, lambda: recorder._frame_messages(frame))
    recorder.write_decision(
        {"step": 0, "t_s": clock.now_s(), "input_cell": [3, 1], "next_cell": [3, 2],
         "status": "ok", "serviced": ["photo"], "sensed": [], "local_plan": [[3, 1], [3, 2]],
         "plan_ms": 1.0}
    )  # fmt: skip
    clock.advance(1.0)
    recorder.write_pose(MocapPose(clock.now_s(), (2.1, 1.5, 1.2), (1.0, 0.0, 0.0, 0.0), 1))
    assert recorder.wait_for_count(rec.PATH_TOPIC, 1, 10)


def _wait_subscribed(recorder: rec.RunRecorder, pub) -> int:
    deadline = time.monotonic() + 10
    while not recorder.wait_for_count(rec.TF_TOPIC, 1, timeout_wall_s=0.05):
        assert time.monotonic() < deadline, "recorder never received a pose"
        pub.put(keys.mocap_pose(), _pose(0).to_bytes())
    return recorder.counts[rec.TF_TOPIC]


def test_round_trip_over_zenoh(tmp_path: Path, sessions) -> None:
    pub, sub = sessions
    clock = ManualClock(t0_s=5.0)
    path = tmp_path / rec.RECORDING_NAME
    utc_before = time.time_ns()
    recorder = rec.RunRecorder(path, clock, mission=PAPER, frame_every=3)
    recorder.subscribe(sub)
    base = _wait_subscribed(recorder, pub)
    for i in range(1, 21):
        pub.put(keys.mocap_pose(), _pose(i, 5.0).to_bytes())
    obs = Observation(
        t_s=5.5,
        frame_seq=7,
        vehicle_cell=(3, 1),
        cells=(CellObservation((3, 2), "free", 0.99), CellObservation((4, 2), "unsafe", 0.8)),
    )
    pub.put(keys.vision_observation(), obs.to_bytes())
    pub.put(keys.sim_floor(), FloorTruth(t_s=5.0, labels=(((4, 2), "unsafe"),)).to_bytes())
    pub.put(keys.flight_setpoint(), json.dumps({"t_s": 5.1, "vel_ned_mps": [0.1, 0, 0]}).encode())
    status = {"transition": {"t_s": 5.2, "from": "arming", "to": "taking_off", "reason": "x"}}
    pub.put(keys.flight_status(), json.dumps(status).encode())
    k = CameraIntrinsics(32, 24, 30.0, 30.0, 16.0, 12.0)
    rng = np.random.default_rng(0)
    for i in range(9):
        img = rng.integers(0, 255, (24, 32, 3), dtype=np.uint8)
        pub.put(
            keys.camera_frame(),
            CameraFrame(t_s=5.0 + i / 30, seq=i, intrinsics=k, image_bgr=img).to_bytes(),
        )
    decision = {
        "step": 0,
        "t_s": 6.0,
        "input_cell": [3, 1],
        "cell": [3, 1],
        "next_cell": [3, 2],
        "status": "ok",
        "serviced": ["photo"],
        "sensed": [[4, 2, "unsafe"]],
        "local_plan": [[3, 2], [3, 3]],
    }
    recorder.write_decision(decision)
    recorder.attach(rec.MISSION_ATTACHMENT, b"name = 'x'\n")
    recorder.add_metadata("run", {"speed": "5"})
    assert recorder.wait_for_count(rec.TF_TOPIC, base + 20, 10)
    for topic in (rec.OBSERVATION_TOPIC, rec.FLOOR_TOPIC, rec.SETPOINT_TOPIC, rec.STATUS_TOPIC):
        assert recorder.wait_for_count(topic, 1, 10), topic
    assert recorder.wait_for_count(rec.CAMERA_TOPIC, 3, 10)
    assert recorder.wait_for_count(rec.DECISION_TOPIC, 1, 10)
    recorder.close()
    utc_after = time.time_ns()

    back = reader.read_recording(tmp_path)  # a run directory is accepted
    assert back.complete and back.unread_bytes == 0
    got = back.poses[-20:]
    for i, p in enumerate(got, start=1):
        assert p.pos_enu_m == _pose(i).pos_enu_m
        assert abs(p.t_s - _pose(i, 5.0).t_s) < 1e-9
        assert back.pose_at(_pose(i, 5.0).t_s) == p  # exact lookup, as replay does
    assert back.observations == [obs]
    assert back.floor[0].labels == (((4, 2), "unsafe"),)
    assert back.setpoints == [{"t_s": 5.1, "vel_ned_mps": [0.1, 0, 0]}]
    assert back.statuses == [status]
    assert back.decisions == [decision]
    assert back.frame_count == 3  # every 3rd of 9 frames
    assert back.mission_text == "name = 'x'\n"
    assert back.metadata["run"] == {"speed": "5"}
    # log time is UTC: the recorder's start on the wall clock + mission time
    zero = int(back.metadata[rec.TIME_METADATA]["utc_at_zero_ns"])
    assert utc_before - 5_000_000_000 <= zero <= utc_after - 5_000_000_000

    import cv2

    with open(path, "rb") as f:
        r = make_reader(f)
        summary = r.get_summary()
        assert summary is not None
        schemas = {c.topic: summary.schemas[c.schema_id] for c in summary.channels.values()}
        msgs = {
            topic: [m for _, _, m in r.iter_messages(topics=[topic])]
            for topic in (rec.CAMERA_TOPIC, rec.DECISION_TOPIC, rec.EVENTS_TOPIC)
        }
    want = {
        rec.TF_TOPIC: "foxglove.FrameTransform",
        rec.TF_STATIC_TOPIC: "foxglove.FrameTransform",
        rec.GRID_TOPIC: "foxglove.SceneUpdate",
        rec.REQUESTS_TOPIC: "foxglove.SceneUpdate",
        rec.WINDOW_TOPIC: "foxglove.SceneUpdate",
        rec.PLAN_TOPIC: "foxglove.SceneUpdate",
        rec.PATH_TOPIC: "foxglove.SceneUpdate",
        rec.CAMERA_TOPIC: "foxglove.CompressedImage",
        rec.CALIBRATION_TOPIC: "foxglove.CameraCalibration",
        rec.EVENTS_TOPIC: "foxglove.Log",
    }
    for topic, name in want.items():
        assert schemas[topic].name == name and schemas[topic].encoding == "protobuf", topic
    assert schemas[rec.DECISION_TOPIC].encoding == "jsonschema"
    assert msgs[rec.DECISION_TOPIC][0].log_time == zero + 6_000_000_000
    from mcap_protobuf.decoder import DecoderFactory

    def decode(topic: str, data: bytes):
        return DecoderFactory().decoder_for("protobuf", schemas[topic])(data)

    image = decode(rec.CAMERA_TOPIC, msgs[rec.CAMERA_TOPIC][0].data)
    assert image.format == "jpeg" and image.frame_id == "camera"
    img = cv2.imdecode(np.frombuffer(image.data, np.uint8), cv2.IMREAD_COLOR)
    assert img.shape == (24, 32, 3)
    texts = [decode(rec.EVENTS_TOPIC, m.data).message for m in msgs[rec.EVENTS_TOPIC]]
    assert "served photo at [3, 1]" in texts
    assert any("arming -> taking_off" in t for t in texts)


GARBAGE = [
    b"\xff\xfe not utf-8",
    b"not json",
    b"[1, 2, 3]",
    b'{"t_s": NaN, "vel_ned_mps": [0, 0, 0]}',
    b'{"t_s": 1e999}',
    b'{"vel_ned_mps": [0, 0, 0]}',
    b"[" * 100_000,
    b'{"t_s": 1.0, "x": "' + b"a" * 200_000 + b'"}',
]


def test_garbage_from_peers_is_counted_not_recorded(tmp_path: Path, sessions) -> None:
    pub, sub = sessions
    clock = ManualClock(t0_s=1.0)
    recorder = rec.RunRecorder(tmp_path / rec.RECORDING_NAME, clock)
    recorder.subscribe(sub)
    _wait_subscribed(recorder, pub)
    import zenoh

    block = zenoh.CongestionControl.BLOCK  # large samples must not be dropped on the way
    for g in GARBAGE:
        for key in (keys.flight_setpoint(), keys.flight_status(), keys.vision_observation()):
            pub.put(key, g, congestion_control=block)
        pub.put(keys.mocap_pose(), g, congestion_control=block)
    good = {"t_s": 1.5, "vel_ned_mps": [0.0, 0.0, 0.0]}
    pub.put(keys.flight_setpoint(), json.dumps(good).encode())
    assert recorder.wait_for_count(rec.SETPOINT_TOPIC, 1, 10)
    deadline = time.monotonic() + 10
    while sum(recorder.rejected.values()) < 4 * len(GARBAGE) and time.monotonic() < deadline:
        time.sleep(0.02)
    recorder.close()
    assert recorder.rejected[rec.SETPOINT_TOPIC] == len(GARBAGE)
    assert recorder.rejected[rec.STATUS_TOPIC] == len(GARBAGE)
    back = reader.read_recording(tmp_path)  # must not reject the file
    assert back.setpoints == [good]
    assert back.statuses == []
    assert json.loads(back.metadata["recorder"]["rejected"])[rec.SETPOINT_TOPIC] == len(GARBAGE)


def _flown_recording(tmp_path: Path) -> Path:
    """A recording with every kind of channel: the fake-world loop of the replay tests."""
    from test_run_loop_replay import MISSION, _fly

    mission = parse_mission(MISSION, source="corridor.toml")
    _fly(tmp_path, mission, duration_s=40.0, scene=True, batch=10)
    return tmp_path / rec.RECORDING_NAME


def _file_layout(path: Path) -> tuple[list[tuple[int, tuple]], dict[str, int]]:
    """Of the complete file, read with mcap's stream reader without breaking chunks up:
    every message (topic, log time, bytes) with the end offset of the chunk that holds it,
    and the end offset of each metadata and attachment record by name."""
    from mcap.records import Attachment, Channel, Chunk, Metadata
    from mcap.stream_reader import StreamReader, breakup_chunk

    msgs: list[tuple[int, tuple]] = []
    ends: dict[str, int] = {}
    topics: dict[int, str] = {}
    with open(path, "rb") as f:
        for r in StreamReader(f, emit_chunks=True).records:
            end = f.tell()
            if isinstance(r, Metadata | Attachment):
                ends.setdefault(r.name, end)
            elif isinstance(r, Chunk):
                for inner in breakup_chunk(r):
                    if isinstance(inner, Channel):
                        topics[inner.id] = inner.topic
                    elif hasattr(inner, "log_time") and hasattr(inner, "channel_id"):
                        msgs.append((end, (topics[inner.channel_id], inner.log_time, inner.data)))
    return msgs, ends


def test_a_file_cut_anywhere_reads_up_to_its_last_complete_chunk(tmp_path: Path) -> None:
    full = _flown_recording(tmp_path)
    data = full.read_bytes()
    layout, ends = _file_layout(full)
    assert len({e for e, _ in layout}) > 5, "expected many chunks"
    complete = reader.read_recording(full)
    assert complete.complete and complete.messages == len(layout)
    rng = random.Random(15)
    offsets = sorted({rng.randrange(16, len(data)) for _ in range(40)} | {ends["time"]})
    previous = 0
    cut = tmp_path / "cut"
    cut.mkdir()
    for off in offsets:
        (cut / rec.RECORDING_NAME).write_bytes(data[:off])
        if off < ends["time"]:  # not even the time base: refused in one line
            with pytest.raises(reader.RecordingError, match="recording"):
                reader.read_recording(cut)
            continue
        back = reader.read_recording(cut)
        assert not back.complete and back.unread_bytes >= 0
        assert back.messages >= previous  # a longer prefix never recovers less
        previous = back.messages
        want = sorted((m for e, m in layout if e <= off), key=lambda m: m[1])
        raw = reader.raw_messages(cut / rec.RECORDING_NAME)
        assert [(m.topic, m.log_time, m.data) for m in raw] == want, off
        assert back.messages == len(want)
        assert (back.mission_text is not None) == (off >= ends[rec.MISSION_ATTACHMENT])
        # cut and padded with zeros, as a power loss leaves a file whose length was
        # written before its data: the same messages (a zstd error was a traceback, 48 of
        # 200 random cuts, before the issue-13 review)
        (cut / rec.RECORDING_NAME).write_bytes(data[:off] + bytes(4096))
        padded = reader.read_recording(cut)
        assert not padded.complete and padded.messages == len(want), off
    # cut by its last byte: every message is there, but the file is not whole (an outside
    # tester saw it reported complete)
    (cut / rec.RECORDING_NAME).write_bytes(data[:-1])
    last = reader.read_recording(cut)
    assert not last.complete and last.messages == len(layout) and "magic" in last.damage


def test_kill_loses_at_most_the_flush_interval(tmp_path: Path) -> None:
    """What is on disk at any moment (what ``kill -9`` leaves) holds every message older
    than the flush interval plus the writer's batch pause."""
    clock = WallClock()
    path = tmp_path / rec.RECORDING_NAME
    recorder = rec.RunRecorder(path, clock, mission=PAPER)
    t_end = clock.now_s() + 3.0
    i = 0
    while clock.now_s() < t_end:
        recorder.write_pose(MocapPose(clock.now_s(), (1.0, 1.0, 1.0), (1.0, 0.0, 0.0, 0.0), i))
        i += 1
        time.sleep(1 / 120)
    snapshot = tmp_path / "snapshot"
    snapshot.mkdir()
    t_snap = clock.now_s()
    shutil.copy(path, snapshot / rec.RECORDING_NAME)
    recorder.close()
    back = reader.read_recording(snapshot)
    assert not back.complete
    lost_s = t_snap - back.poses[-1].t_s
    assert lost_s < 1.0, lost_s
