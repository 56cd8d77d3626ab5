"""MCAP recording round trip over real zenoh sessions: what a peer publishes comes back
from the file decoded, time-stamped with the mission clock, frames downsampled."""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader

from ground_station import recording as rec
from rhtl import keys
from rhtl.clock import ManualClock
from rhtl.messages import (
    CameraFrame,
    CameraIntrinsics,
    CellObservation,
    FloorTruth,
    MocapPose,
    Observation,
)
from rhtl.processes import free_tcp_port
from rhtl.zenoh_config import open_session


@pytest.fixture
def sessions():
    port = free_tcp_port()
    publisher = open_session(listen=[f"tcp/127.0.0.1:{port}"])
    recorder_side = open_session(connect=[f"tcp/127.0.0.1:{port}"])
    yield publisher, recorder_side
    recorder_side.close()
    publisher.close()


def _pose(i: int) -> MocapPose:
    return MocapPose(
        t_s=0.01 * i, pos_enu_m=(0.1 * i, 0.2, 1.2), quat_enu_flu_wxyz=(1.0, 0.0, 0.0, 0.0), seq=i
    )


def test_round_trip_over_zenoh(tmp_path: Path, sessions) -> None:
    pub, sub = sessions
    clock = ManualClock(t0_s=5.0)
    path = tmp_path / rec.RECORDING_NAME
    recorder = rec.RunRecorder(path, clock, frame_every=3)
    recorder.subscribe(sub)
    # wait until the subscription reached the publisher's side: publish until one lands
    deadline = time.monotonic() + 10
    while not recorder.wait_for_count(rec.MOCAP_TOPIC, 1, timeout_wall_s=0.05):
        assert time.monotonic() < deadline, "recorder never received a pose"
        pub.put(keys.mocap_pose(), _pose(0).to_bytes())
    base = recorder.counts[rec.MOCAP_TOPIC]
    for i in range(1, 21):
        pub.put(keys.mocap_pose(), _pose(i).to_bytes())
    obs = Observation(
        t_s=5.5,
        frame_seq=7,
        vehicle_cell=(3, 1),
        cells=(CellObservation((3, 2), "free", 0.99), CellObservation((4, 2), "unsafe", 0.8)),
    )
    pub.put(keys.vision_observation(), obs.to_bytes())
    pub.put(keys.sim_floor(), FloorTruth(t_s=5.0, labels=(((4, 2), "unsafe"),)).to_bytes())
    pub.put(keys.flight_setpoint(), json.dumps({"t_s": 5.1, "vel_ned_mps": [0.1, 0, 0]}).encode())
    k = CameraIntrinsics(32, 24, 30.0, 30.0, 16.0, 12.0)
    rng = np.random.default_rng(0)
    for i in range(9):
        img = rng.integers(0, 255, (24, 32, 3), dtype=np.uint8)
        pub.put(
            keys.camera_frame(),
            CameraFrame(t_s=5.0 + i / 30, seq=i, intrinsics=k, image_bgr=img).to_bytes(),
        )
    recorder.write_decision(
        {"step": 0, "t_s": 6.0, "cell": [3, 1], "next_cell": [3, 2], "status": "ok"}
    )
    recorder.attach(rec.MISSION_ATTACHMENT, b"name = 'x'\n")
    recorder.add_metadata("run", {"speed": "5"})
    assert recorder.wait_for_count(rec.MOCAP_TOPIC, base + 20, 10)
    assert recorder.wait_for_count(rec.OBSERVATION_TOPIC, 1, 10)
    assert recorder.wait_for_count(rec.FLOOR_TOPIC, 1, 10)
    assert recorder.wait_for_count(rec.SETPOINT_TOPIC, 1, 10)
    assert recorder.wait_for_count(rec.CAMERA_TOPIC, 3, 10)
    recorder.close()

    back = rec.read_recording(tmp_path)  # a run directory is accepted
    assert back.poses[-20:] == [_pose(i) for i in range(1, 21)]
    assert back.observations == [obs]
    assert back.floor[0].labels == (((4, 2), "unsafe"),)
    assert back.setpoints == [{"t_s": 5.1, "vel_ned_mps": [0.1, 0, 0]}]
    assert back.decisions[0]["next_cell"] == [3, 2]
    frames_seen = 9 + 0  # every 3rd of 9 frames
    assert back.frame_count == frames_seen // 3
    assert back.mission_text == "name = 'x'\n"
    assert back.metadata["run"] == {"speed": "5"}

    # schemas are JSON Schema, log times are the mission clock, images decode as JPEG
    import base64

    import cv2

    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        assert summary is not None
        assert {s.encoding for s in summary.schemas.values()} == {"jsonschema"}
        assert {c.message_encoding for c in summary.channels.values()} == {"json"}
        msgs = list(reader.iter_messages(topics=[rec.CAMERA_TOPIC]))
    assert all(m.log_time == 5_000_000_000 for _, _, m in msgs)
    doc = json.loads(msgs[0][2].data)
    img = cv2.imdecode(np.frombuffer(base64.b64decode(doc["data"]), np.uint8), cv2.IMREAD_COLOR)
    assert img.shape == (24, 32, 3)
    assert doc["format"] == "jpeg"


def test_unreadable_recording_is_a_clear_error(tmp_path: Path) -> None:
    with pytest.raises(rec.RecordingError, match="no such recording"):
        rec.read_recording(tmp_path)
    (tmp_path / rec.RECORDING_NAME).write_bytes(b"not an mcap file at all")
    with pytest.raises(rec.RecordingError, match="not a readable MCAP"):
        rec.read_recording(tmp_path)


def test_hand_written_pose_json_matches_the_schema_layout() -> None:
    p = MocapPose(
        t_s=12.345678901,
        pos_enu_m=(1.2345678, -0.000123, 1.19999),
        quat_enu_flu_wxyz=(0.99999, 0.001, -0.002, 0.7071),
        seq=42,
    )
    doc = json.loads(rec.pose_json_bytes(p))
    assert doc == rec.pose_to_json(p)
    assert rec.pose_from_json(doc) == p
