"""Recording a run to MCAP, and reading it back for replay.

Design decisions:

* One MCAP file per run (``DIR/run.mcap``), written with the ``mcap`` package, zstd chunks.
  Every channel uses JSON message encoding with a JSON Schema, so Foxglove shows every field
  without plugins; mocap poses use the ``foxglove.PoseInFrame`` layout (plus ``seq``) and
  camera frames ``foxglove.CompressedImage`` (JPEG, base64 as Foxglove's JSON encoding of
  bytes expects), so the 3D and image panels work out of the box.
* Topics are the zenoh key expressions of :mod:`rhtl.keys`, so a reader knows where a
  message came from. ``log_time`` is the mission clock (the SITL's simulated clock, or the
  wall clock on a real flight) when the message reached the recorder; ``publish_time`` is the
  message's own time stamp (capture, exposure or decision time) where it has one.
* The recorder subscribes on the session the caller opened (zenoh callbacks only enqueue;
  one writer thread encodes and writes, so a slow disk never stalls zenoh). Camera frames are
  downsampled (every ``frame_every``-th) before anything is copied or encoded.
* Things the process itself produces (planner decisions, run metadata, the mission file)
  are written directly with :meth:`RunRecorder.write_json` / attachments, not round-tripped
  through zenoh, so replay never depends on delivery of a local publication.
"""

from __future__ import annotations

import base64
import contextlib
import json
import logging
import queue
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from mcap.reader import make_reader
from mcap.writer import CompressionType, Writer

from ground_station.errors import GroundStationError
from rhtl import keys
from rhtl.clock import Clock
from rhtl.messages import CameraFrame, FloorTruth, MessageError, MocapPose, Observation

log = logging.getLogger(__name__)

RECORDING_NAME = "run.mcap"
JPEG_QUALITY = 85  # camera frames: the SITL's sensor noise makes PNG ~100 kB a frame, JPEG ~15 kB
MISSION_ATTACHMENT = "mission.toml"

_TIME = {
    "type": "object",
    "properties": {"sec": {"type": "integer"}, "nsec": {"type": "integer"}},
}
_VEC3 = {"type": "object", "properties": {k: {"type": "number"} for k in "xyz"}}
_QUAT = {"type": "object", "properties": {k: {"type": "number"} for k in "xyzw"}}
_CELL = {"type": ["array", "null"], "items": {"type": "integer"}, "minItems": 2, "maxItems": 2}

SCHEMAS: dict[str, dict[str, Any]] = {
    "foxglove.PoseInFrame": {
        "title": "foxglove.PoseInFrame",
        "description": "Motion-capture rigid-body pose in the ENU frame (rhtl.messages.MocapPose)",
        "type": "object",
        "properties": {
            "timestamp": _TIME,
            "frame_id": {"type": "string"},
            "pose": {"type": "object", "properties": {"position": _VEC3, "orientation": _QUAT}},
            "seq": {"type": "integer"},
            "t_s": {"type": "number", "description": "capture time, mission clock, exact"},
        },
    },
    "foxglove.CompressedImage": {
        "title": "foxglove.CompressedImage",
        "description": "Downward camera frame (downsampled), JPEG",
        "type": "object",
        "properties": {
            "timestamp": _TIME,
            "frame_id": {"type": "string"},
            "data": {"type": "string", "contentEncoding": "base64"},
            "format": {"type": "string"},
            "seq": {"type": "integer"},
        },
    },
    "rhtl.Observation": {
        "title": "rhtl.Observation",
        "description": "Cells labelled by the vision process in one frame; cells are [x, y, label, confidence]",
        "type": "object",
        "properties": {
            "t_s": {"type": "number"},
            "frame_seq": {"type": "integer"},
            "vehicle_cell": _CELL,
            "cells": {"type": "array", "items": {"type": "array"}},
        },
    },
    "rhtl.FloorTruth": {
        "title": "rhtl.FloorTruth",
        "description": "SITL ground truth: [x, y, request] of every non-free floor cell",
        "type": "object",
        "properties": {
            "t_s": {"type": "number"},
            "labels": {"type": "array", "items": {"type": "array"}},
        },
    },
    "rhtl.Decision": {
        "title": "rhtl.Decision",
        "description": "One planner decision with the inputs it was taken from",
        "type": "object",
        "properties": {
            "step": {"type": "integer"},
            "t_s": {"type": "number"},
            "cell": _CELL,
            "next_cell": _CELL,
            "target_cell": _CELL,
            "d_star": {"type": ["number", "null"]},
            "status": {"type": "string"},
            "reason": {"type": "string"},
            "serviced": {"type": "array", "items": {"type": "string"}},
            "plan_ms": {"type": "number"},
            "arrival_t_s": {"type": "number"},
            "observation_seq": {"type": ["integer", "null"]},
            "sensed": {"type": "array", "items": {"type": "array"}},
        },
    },
    "rhtl.Json": {"title": "rhtl.Json", "description": "Free-form JSON", "type": "object"},
}

# topic -> schema name, for the channels recorded from zenoh
MOCAP_TOPIC = keys.mocap_pose()
OBSERVATION_TOPIC = keys.vision_observation()
DECISION_TOPIC = keys.planner_decision()
SETPOINT_TOPIC = keys.flight_setpoint()
STATUS_TOPIC = keys.flight_status()
FLOOR_TOPIC = keys.sim_floor()
CAMERA_TOPIC = keys.camera_frame()
RUN_TOPIC = "rhtl/run/event"


def _ns(t_s: float) -> int:
    return max(0, round(t_s * 1e9))


def _stamp(t_s: float) -> dict[str, int]:
    ns = _ns(t_s)
    return {"sec": ns // 1_000_000_000, "nsec": ns % 1_000_000_000}


def pose_to_json(p: MocapPose) -> dict[str, Any]:
    w, x, y, z = p.quat_enu_flu_wxyz
    return {
        "timestamp": _stamp(p.t_s),
        "frame_id": "enu",
        "pose": {
            "position": dict(zip("xyz", p.pos_enu_m, strict=True)),
            "orientation": {"x": x, "y": y, "z": z, "w": w},
        },
        "seq": p.seq,
        "t_s": p.t_s,
    }


def pose_json_bytes(p: MocapPose) -> bytes:
    """:func:`pose_to_json` serialised, written out by hand: the recorder does this 120 times
    a simulated second, and ``json.dumps`` of the nested dict costs five times more."""
    ns = _ns(p.t_s)
    (x, y, z), (qw, qx, qy, qz) = p.pos_enu_m, p.quat_enu_flu_wxyz
    return (
        f'{{"timestamp":{{"sec":{ns // 1_000_000_000},"nsec":{ns % 1_000_000_000}}},"frame_id":"enu",'
        f'"pose":{{"position":{{"x":{x!r},"y":{y!r},"z":{z!r}}},'
        f'"orientation":{{"x":{qx!r},"y":{qy!r},"z":{qz!r},"w":{qw!r}}}}},"seq":{p.seq},"t_s":{p.t_s!r}}}'
    ).encode()


def pose_from_json(doc: dict[str, Any]) -> MocapPose:
    ts, pos, q = doc["timestamp"], doc["pose"]["position"], doc["pose"]["orientation"]
    return MocapPose(
        t_s=float(doc["t_s"]) if "t_s" in doc else ts["sec"] + ts["nsec"] * 1e-9,
        pos_enu_m=(pos["x"], pos["y"], pos["z"]),
        quat_enu_flu_wxyz=(q["w"], q["x"], q["y"], q["z"]),
        seq=int(doc.get("seq", 0)),
    )


def frame_to_json(f: CameraFrame) -> dict[str, Any]:
    import cv2  # only a recording with camera frames needs OpenCV

    ok, jpeg = cv2.imencode(".jpg", f.image_bgr, [cv2.IMWRITE_JPEG_QUALITY, JPEG_QUALITY])
    if not ok:
        raise MessageError("JPEG encoding failed")
    return {
        "timestamp": _stamp(f.t_s),
        "frame_id": "camera",
        "data": base64.b64encode(jpeg.tobytes()).decode("ascii"),
        "format": "jpeg",
        "seq": f.seq,
    }


@dataclass
class _Channel:
    topic: str
    schema: str
    id: int = -1


class RunRecorder:
    """Writes one MCAP file; thread-safe. Use as a context manager or call :meth:`close`."""

    def __init__(self, path: Path, clock: Clock, *, frame_every: int = 10) -> None:
        if frame_every < 1:
            raise ValueError("frame_every must be >= 1")
        self.path = path
        self.clock = clock
        self.frame_every = frame_every
        self.batch = 200  # messages written before the writer pauses
        self.batch_pause_s = 0.01
        self.counts: dict[str, int] = {}
        self._file = open(path, "wb")  # noqa: SIM115 - closed in close()
        self._writer = Writer(self._file, compression=CompressionType.ZSTD)
        self._writer.start(profile="", library="rhtl")
        self._schema_ids: dict[str, int] = {}
        self._channels: dict[str, _Channel] = {}
        self._queue: queue.SimpleQueue[
            tuple[str, str, bytes | Callable[[], bytes], float, float] | None
        ] = queue.SimpleQueue()
        self._subscribers: list[Any] = []
        self._frames_seen = 0
        self._lock = threading.Lock()
        self._written = threading.Condition()
        self._attachments: list[tuple[str, str, bytes, int]] = []
        self._metadata: list[tuple[str, dict[str, str]]] = []
        self._closed = False
        self._thread = threading.Thread(target=self._write_loop, name="mcap-writer", daemon=True)
        self._thread.start()

    # -- channels
    def _channel_id(self, topic: str, schema: str) -> int:
        ch = self._channels.get(topic)
        if ch is None:
            sid = self._schema_ids.get(schema)
            if sid is None:
                data = json.dumps(SCHEMAS[schema]).encode()
                sid = self._writer.register_schema(name=schema, encoding="jsonschema", data=data)
                self._schema_ids[schema] = sid
            cid = self._writer.register_channel(topic=topic, message_encoding="json", schema_id=sid)
            ch = self._channels[topic] = _Channel(topic, schema, cid)
        return ch.id

    def _write_loop(self) -> None:
        # Work in batches with a pause between them: a thread that never waits takes the
        # GIL for whole switch intervals from the threads that must answer in milliseconds
        # (setpoints, motion capture), which then fall behind at high SITL speeds.
        while True:
            item = self._queue.get()
            if item is None:
                return
            self._write_item(item)
            n = 1
            while n < self.batch:
                try:
                    item = self._queue.get_nowait()
                except queue.Empty:
                    break
                if item is None:
                    return
                self._write_item(item)
                n += 1
            time.sleep(self.batch_pause_s)

    def _write_item(self, item: tuple[str, str, bytes | Callable[[], bytes], float, float]) -> None:
        topic, schema, data, log_t, pub_t = item
        try:
            payload = data() if callable(data) else data
        except (MessageError, ValueError) as exc:
            log.warning("dropping a message on %s: %s", topic, exc)
            return
        cid = self._channel_id(topic, schema)
        n = self.counts.get(topic, 0)
        self._writer.add_message(
            cid, log_time=_ns(log_t), data=payload, publish_time=_ns(pub_t), sequence=n
        )
        with self._written:
            self.counts[topic] = n + 1
            self._written.notify_all()

    def wait_for_count(self, topic: str, n: int, timeout_wall_s: float) -> bool:
        """Wait (wall time) until ``n`` messages on ``topic`` are written; True if they were."""
        with self._written:
            return self._written.wait_for(lambda: self.counts.get(topic, 0) >= n, timeout_wall_s)

    def _enqueue(
        self, topic: str, schema: str, data: bytes | Callable[[], bytes], pub_t_s: float | None
    ) -> None:
        if self._closed:
            return
        now = self.clock.now_s()
        self._queue.put((topic, schema, data, now, now if pub_t_s is None else pub_t_s))

    # -- direct writes
    def write_json(
        self,
        topic: str,
        doc: dict[str, Any],
        *,
        schema: str = "rhtl.Json",
        t_s: float | None = None,
    ) -> None:
        """Record a JSON document produced by this process."""
        self._enqueue(topic, schema, json.dumps(doc, separators=(",", ":")).encode(), t_s)

    def write_pose(self, pose: MocapPose) -> None:
        self._enqueue(MOCAP_TOPIC, "foxglove.PoseInFrame", lambda: pose_json_bytes(pose), pose.t_s)

    def write_observation(self, obs: Observation) -> None:
        self._enqueue(OBSERVATION_TOPIC, "rhtl.Observation", obs.to_bytes, obs.t_s)

    def write_decision(self, doc: dict[str, Any]) -> None:
        self.write_json(DECISION_TOPIC, doc, schema="rhtl.Decision", t_s=doc.get("t_s"))

    def attach(self, name: str, data: bytes, media_type: str = "text/plain") -> None:
        """Attach a file (e.g. the mission TOML), written when the recording closes."""
        with self._lock:
            self._attachments.append((name, media_type, data, _ns(self.clock.now_s())))

    def add_metadata(self, name: str, data: dict[str, str]) -> None:
        """A metadata record (string map), written when the recording closes."""
        with self._lock:
            self._metadata.append((name, dict(data)))

    # -- zenoh
    def subscribe(
        self,
        session: Any,
        vehicle: str = keys.DEFAULT_VEHICLE,
        *,
        mocap: bool = True,
        observations: bool = True,
        frames: bool = True,
        frame_every: int | None = None,
    ) -> None:
        """Record mocap, observations, setpoints, flight status, floor truth and camera
        frames from ``session`` (callbacks run on zenoh's threads and only enqueue). With
        ``mocap=False`` (``observations=False``) the caller feeds :meth:`write_pose`
        (:meth:`write_observation`) from a subscription it already has, e.g. to record what
        the runner used after re-stamping; ``frame_every`` overrides the constructor's (1 when
        zenoh already downsamples)."""
        if frame_every is not None:
            self.frame_every = frame_every

        def raw(topic: str, schema: str) -> Callable[[Any], None]:
            def cb(sample: Any) -> None:
                self._enqueue(topic, schema, sample.payload.to_bytes(), None)

            return cb

        def pose_cb(sample: Any) -> None:
            try:
                self.write_pose(MocapPose.from_bytes(sample.payload.to_bytes()))
            except MessageError as exc:
                log.debug("bad pose: %s", exc)

        def observation_cb(sample: Any) -> None:
            data = sample.payload.to_bytes()
            try:
                obs = Observation.from_bytes(data)  # validated, then recorded as received
            except MessageError as exc:
                log.debug("bad observation: %s", exc)
                return
            self._enqueue(OBSERVATION_TOPIC, "rhtl.Observation", data, obs.t_s)

        def floor_cb(sample: Any) -> None:
            data = sample.payload.to_bytes()
            try:
                truth = FloorTruth.from_bytes(data)
            except MessageError:
                return
            self._enqueue(FLOOR_TOPIC, "rhtl.FloorTruth", data, truth.t_s)

        def frame_cb(sample: Any) -> None:
            self._frames_seen += 1
            if (self._frames_seen - 1) % self.frame_every:
                return  # downsampled away before any copy
            data = sample.payload.to_bytes()

            def encode() -> bytes:
                return json.dumps(frame_to_json(CameraFrame.from_bytes(data))).encode()

            try:
                t = CameraFrame.from_bytes(data).t_s
            except MessageError:
                return
            self._enqueue(CAMERA_TOPIC, "foxglove.CompressedImage", encode, t)

        subs = [
            *([(keys.mocap_pose(vehicle), pose_cb)] if mocap else []),
            *([(keys.vision_observation(vehicle), observation_cb)] if observations else []),
            (keys.flight_setpoint(vehicle), raw(SETPOINT_TOPIC, "rhtl.Json")),
            (keys.flight_status(vehicle), raw(STATUS_TOPIC, "rhtl.Json")),
            (keys.sim_floor(), floor_cb),
            *([(keys.camera_frame(vehicle), frame_cb)] if frames else []),
        ]
        for key, cb in subs:
            self._subscribers.append(session.declare_subscriber(key, cb))

    def close(self) -> Path:
        """Stop subscribing, write what is queued, finish the file."""
        if self._closed:
            return self.path
        for sub in self._subscribers:
            with contextlib.suppress(Exception):
                sub.undeclare()
        self._subscribers.clear()
        self._closed = True
        self._queue.put(None)
        self._thread.join()
        with self._lock:
            for name, media_type, data, t in self._attachments:
                self._writer.add_attachment(
                    create_time=t, log_time=t, name=name, media_type=media_type, data=data
                )
            for name, meta in self._metadata:
                self._writer.add_metadata(name, meta)
        self._writer.finish()
        self._file.close()
        return self.path

    def __enter__(self) -> RunRecorder:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


# ----------------------------------------------------------------------------- reading


class RecordingError(GroundStationError, ValueError):
    """A recording that cannot be read; ``str()`` is a one-line message."""


@dataclass
class Recording:
    """Everything a run recorded, decoded, in log-time order per channel."""

    path: Path
    poses: list[MocapPose] = field(default_factory=list)
    observations: list[Observation] = field(default_factory=list)
    decisions: list[dict[str, Any]] = field(default_factory=list)
    setpoints: list[dict[str, Any]] = field(default_factory=list)
    statuses: list[dict[str, Any]] = field(default_factory=list)
    floor: list[FloorTruth] = field(default_factory=list)
    events: list[dict[str, Any]] = field(default_factory=list)
    frame_count: int = 0
    attachments: dict[str, bytes] = field(default_factory=dict)
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)
    topics: dict[str, int] = field(default_factory=dict)

    @property
    def mission_text(self) -> str | None:
        data = self.attachments.get(MISSION_ATTACHMENT)
        return data.decode("utf-8") if data is not None else None


def iter_messages(path: Path) -> Iterator[tuple[str, str, int, bytes]]:
    """(topic, schema name, log_time ns, data) of every message, in log-time order."""
    with open(path, "rb") as f:
        reader = make_reader(f)
        for schema, channel, message in reader.iter_messages(log_time_order=True):
            yield channel.topic, schema.name if schema else "", message.log_time, message.data


def read_recording(path: Path) -> Recording:
    """Decode a run's MCAP file. Raises :class:`RecordingError` naming the file."""
    if path.is_dir():
        path = path / RECORDING_NAME
    if not path.is_file():
        raise RecordingError(f"{path}: no such recording (expected the {RECORDING_NAME} of a run)")
    rec = Recording(path=path)
    try:
        for topic, _schema, _t, data in iter_messages(path):
            rec.topics[topic] = rec.topics.get(topic, 0) + 1
            if topic == MOCAP_TOPIC:
                rec.poses.append(pose_from_json(json.loads(data)))
            elif topic == OBSERVATION_TOPIC:
                rec.observations.append(Observation.from_bytes(data))
            elif topic == DECISION_TOPIC:
                rec.decisions.append(json.loads(data))
            elif topic == SETPOINT_TOPIC:
                rec.setpoints.append(json.loads(data))
            elif topic == STATUS_TOPIC:
                rec.statuses.append(json.loads(data))
            elif topic == FLOOR_TOPIC:
                rec.floor.append(FloorTruth.from_bytes(data))
            elif topic == RUN_TOPIC:
                rec.events.append(json.loads(data))
            elif topic == CAMERA_TOPIC:
                rec.frame_count += 1
        with open(path, "rb") as f:
            reader = make_reader(f)
            for att in reader.iter_attachments():
                rec.attachments[att.name] = bytes(att.data)
            for meta in reader.iter_metadata():
                rec.metadata[meta.name] = dict(meta.metadata)
    except (MessageError, KeyError, TypeError, json.JSONDecodeError) as exc:
        raise RecordingError(f"{path}: malformed message ({exc})") from None
    except Exception as exc:  # the mcap reader raises its own assorted errors on bad files
        raise RecordingError(
            f"{path}: not a readable MCAP file ({type(exc).__name__}: {exc})"
        ) from None
    return rec
