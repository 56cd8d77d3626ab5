"""The recorder's live sink: a Foxglove WebSocket client written from the protocol spec
(:mod:`foxglove_ws_client`, a plain socket) connects, sees every channel advertised with its
schema, subscribes, receives and decodes what the MCAP file gets. Also ``rhtl replay --live``
streaming a recording as recorded."""

from __future__ import annotations

import json
import threading
import time
from pathlib import Path

import pytest
from foxglove_ws_client import FoxgloveWsClient, HandshakeRefused, protobuf_decoder

from ground_station import recording as rec
from ground_station import recording_reader as reader
from rhtl.clock import ManualClock
from rhtl.messages import MocapPose
from rhtl.mission import parse_mission

REPO = Path(__file__).resolve().parents[2]
PAPER = parse_mission((REPO / "missions" / "paper.toml").read_text(), source="paper.toml")
# what Foxglove itself offers; foxglove-sdk 0.30 selects the first
SUBPROTOCOLS = "foxglove.sdk.v1, foxglove.websocket.v1"


def _connect(port: int) -> FoxgloveWsClient:
    c = FoxgloveWsClient("127.0.0.1", port, subprotocol=SUBPROTOCOLS)
    c.connect()
    return c


def test_a_client_receives_and_decodes_the_live_scene(tmp_path: Path) -> None:
    clock = ManualClock(t0_s=2.0)
    recorder = rec.RunRecorder(tmp_path / rec.RECORDING_NAME, clock, mission=PAPER, live_port=0)
    assert recorder.live_port
    client = _connect(recorder.live_port)
    try:
        assert client.selected_subprotocol == "foxglove.sdk.v1"
        stop = threading.Event()

        def fly() -> None:
            i = 0
            while not stop.is_set():
                clock.advance(0.01)
                recorder.write_pose(
                    MocapPose(clock.now_s(), (2.1 + 0.001 * i, 0.9, 1.2), (1.0, 0, 0, 0), i)
                )
                if i % 50 == 0:
                    recorder.write_decision(
                        {"step": i // 50, "t_s": clock.now_s(), "input_cell": [3, 1],
                         "next_cell": [3, 2], "status": "ok", "serviced": [],
                         "sensed": [[2, 2, "unsafe"]], "local_plan": [[3, 1], [3, 2]],
                         "plan_ms": 1.5}
                    )  # fmt: skip
                i += 1
                time.sleep(0.01)  # 100 poses a second, as a motion-capture system

        t = threading.Thread(target=fly, daemon=True)
        t.start()
        wanted = {rec.TF_TOPIC, rec.GRID_TOPIC, rec.PLAN_TOPIC, rec.DECISION_TOPIC}
        client.pump(lambda _: wanted <= {c.topic for c in client.channels.values()}, 15)
        by_topic = {c.topic: c for c in client.channels.values()}
        assert by_topic[rec.TF_TOPIC].schema_name == "foxglove.FrameTransform"
        assert by_topic[rec.TF_TOPIC].encoding == "protobuf"
        assert by_topic[rec.GRID_TOPIC].schema_name == "foxglove.SceneUpdate"
        assert by_topic[rec.DECISION_TOPIC].encoding == "json"
        ids = [by_topic[t].id for t in wanted]
        client.subscribe(ids)
        seen: list = []

        def all_seen(g: list) -> bool:
            seen[:] = sorted({client.channels[c].topic for c, _, _ in g})
            return {cid for cid, _, _ in g} >= set(ids)

        try:
            got = client.pump(all_seen, 20)
        except TimeoutError as exc:
            raise AssertionError(
                f"saw only {seen} of {sorted(wanted)}; written {recorder.counts}, "
                f"errors {recorder.errors}"
            ) from exc
        stop.set()
        t.join()
    finally:
        client.close()
        recorder.close()
    zero = recorder.timebase.utc_at_zero_ns
    for cid, log_ns, payload in got:
        ch = client.channels[cid]
        if ch.topic == rec.TF_TOPIC:
            tf = protobuf_decoder(ch)(payload)
            assert (tf.parent_frame_id, tf.child_frame_id) == ("enu", "base_link")
            assert tf.translation.x >= 2.1 and tf.translation.z == pytest.approx(1.2)
            stamp = tf.timestamp.seconds * 10**9 + tf.timestamp.nanos
            assert abs(stamp - log_ns) < 10**9
        elif ch.topic == rec.GRID_TOPIC:
            scene = protobuf_decoder(ch)(payload)
            assert len(scene.entities[0].cubes) == 11 * 12
        elif ch.topic == rec.PLAN_TOPIC:
            scene = protobuf_decoder(ch)(payload)
            assert len(scene.entities[0].lines[0].points) == 2
        elif ch.topic == rec.DECISION_TOPIC:
            assert json.loads(payload)["next_cell"] == [3, 2]
        # log time in UTC: the recorder's wall-clock start plus mission time
        assert zero + 2_000_000_000 <= log_ns < zero + 2_000_000_000 + 600 * 10**9


def test_the_sdk_refuses_a_client_offering_only_the_old_subprotocol(tmp_path: Path) -> None:
    """foxglove-sdk 0.30 speaks ``foxglove.sdk.v1``; a client offering only
    ``foxglove.websocket.v1`` gets HTTP 400 (the README says so). If a later SDK accepts
    it, this test says so and the README should change."""
    recorder = rec.RunRecorder(tmp_path / rec.RECORDING_NAME, ManualClock(), live_port=0)
    try:
        c = FoxgloveWsClient(
            "127.0.0.1", recorder.live_port or 0, subprotocol="foxglove.websocket.v1"
        )
        with pytest.raises(HandshakeRefused, match="400"):
            c.connect()
    finally:
        recorder.close()


def test_replay_live_streams_the_recording_as_recorded(tmp_path: Path) -> None:
    from test_run_loop_replay import MISSION, _fly

    from ground_station.replay_live import serve_recording

    mission = parse_mission(MISSION, source="corridor.toml")
    _fly(tmp_path, mission, duration_s=10.0, scene=True)
    recording = reader.read_recording(tmp_path)
    raw = reader.raw_messages(recording.path)
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    sent: list[int] = []
    th = threading.Thread(
        target=lambda: sent.append(
            serve_recording(recording, mission, port, speed=50.0, wait_client_s=20.0)
        ),
        daemon=True,
    )
    th.start()
    deadline = time.monotonic() + 10
    while True:
        try:
            client = _connect(port)
            break
        except (ConnectionRefusedError, HandshakeRefused):
            assert time.monotonic() < deadline
            time.sleep(0.05)
    try:
        topics = {m.topic for m in raw}
        client.pump(lambda _: topics <= {c.topic for c in client.channels.values()}, 10)
        client.subscribe(list(client.channels))
        want = len(raw)
        got = client.pump(lambda g: len(g) >= want, 30)
    finally:
        client.close()
        th.join(10)
    assert sent == [len(raw)]
    # every message as recorded, in order, with its log time
    assert [(client.channels[c].topic, t, p) for c, t, p in got] == [
        (m.topic, m.log_time, m.data) for m in raw
    ]
