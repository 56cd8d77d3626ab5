"""Recording a run to MCAP (and serving it live) through Foxglove's SDK.

Design decisions:

* One writer, ``foxglove-sdk``: a :class:`foxglove.Context` per recorder with two sinks,
  the MCAP file (``DIR/run.mcap``) and, with ``live_port``, Foxglove's WebSocket server, so
  the file and the live view carry the same channels. Foxglove's well-known schemas
  (protobuf, written by the SDK, :mod:`ground_station.foxglove_scene`) for what Foxglove
  draws: ``/tf`` the vehicle (``FrameTransform`` enu → base_link, one a pose),
  ``/tf_static`` the camera mount, ``/scene/*`` the grid, requests, sensing window, local
  plan and flown path (``SceneUpdate``), ``/camera/image`` (``CompressedImage``, JPEG) and
  ``/camera/calibration``, ``/events`` (``Log``). rhtl's own channels (JSON, topics are
  ``/`` + the zenoh keys of :mod:`rhtl.keys`) keep what only rhtl reads: decisions, observations,
  setpoints, flight status, the SITL's floor truth, run events.
* ``log_time`` is UTC: the wall clock when the recorder started, minus the mission clock
  then, plus the mission clock (:class:`~ground_station.foxglove_scene.TimeBase`; the
  mapping is the ``time`` metadata record, written first). At ``--speed 1`` it is the wall
  clock, so the MCAP and the autopilot's ``.tlog`` line up.
* **A record that survives a crash** (``kill -9``): chunks are small and the writer thread
  finishes the current chunk (:meth:`MCAPWriter.flush`) every ``FLUSH_WALL_S`` of wall time
  or ``FLUSH_MISSION_S`` of mission time, whichever comes first, so at most that much plus
  the queue is lost; the mission file and run metadata are written at the start (they are
  data-section records), not at close. :mod:`ground_station.recording_reader` reads a
  truncated file up to its last complete chunk.
* **Only what decodes is recorded**: a message from zenoh is decoded (and validated) before
  it is queued; what does not decode is counted per topic (``rejected``, also in the
  ``recorder`` metadata at close) and never written, so a peer publishing garbage on
  ``flight/setpoint`` cannot make the file unreadable for replay.
* zenoh callbacks only enqueue; one writer thread encodes and logs (the SDK writes from
  it), pausing between batches so it never holds the GIL for long (the setpoint and
  motion-capture threads must answer in milliseconds). Camera frames are downsampled
  (every ``frame_every``-th) before anything is copied. An exception while writing one
  message is logged and counted (``errors``), never the end of the thread.
"""

from __future__ import annotations

import contextlib
import json
import logging
import math
import queue
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import foxglove
from foxglove import Channel, Context, Schema
from foxglove.channels import (
    CameraCalibrationChannel,
    CompressedImageChannel,
    FrameTransformChannel,
    LogChannel,
    SceneUpdateChannel,
)
from foxglove.mcap import MCAPCompression, MCAPWriteOptions

from ground_station import foxglove_scene as fx
from rhtl import keys
from rhtl.clock import Clock
from rhtl.grid import Cell
from rhtl.messages import (
    CameraFrame,
    FloorTruth,
    MessageError,
    MocapPose,
    Observation,
    json_object,
)
from rhtl.mission import Mission

log = logging.getLogger(__name__)

RECORDING_NAME = "run.mcap"
JPEG_QUALITY = 85  # camera frames: the SITL's sensor noise makes PNG ~100 kB a frame, JPEG ~15 kB
MISSION_ATTACHMENT = "mission.toml"
TIME_METADATA = "time"

CHUNK_BYTES = 256 * 1024  # target uncompressed chunk; a flush usually ends a chunk first
FLUSH_WALL_S = 0.25
FLUSH_MISSION_S = 0.5
STATIC_EVERY_WALL_S = 2.0  # the grid, static requests, mount: again for late live viewers
PATH_EVERY_MISSION_S = 1.0
MAX_FLIGHT_DOC_BYTES = 64 * 1024

# Foxglove's channels
TF_TOPIC = "/tf"
TF_STATIC_TOPIC = "/tf_static"
GRID_TOPIC = "/scene/grid"
REQUESTS_TOPIC = "/scene/requests"
WINDOW_TOPIC = "/scene/sensing_window"
PLAN_TOPIC = "/scene/local_plan"
PATH_TOPIC = "/scene/flown_path"
CAMERA_TOPIC = "/camera/image"
CALIBRATION_TOPIC = "/camera/calibration"
EVENTS_TOPIC = "/events"
# rhtl's channels (JSON): "/" + the zenoh key (Foxglove's message paths start with "/")
MOCAP_TOPIC = TF_TOPIC  # the vehicle's poses
OBSERVATION_TOPIC = "/" + keys.vision_observation()
DECISION_TOPIC = "/" + keys.planner_decision()
SETPOINT_TOPIC = "/" + keys.flight_setpoint()
STATUS_TOPIC = "/" + keys.flight_status()
FLOOR_TOPIC = "/" + keys.sim_floor()
RUN_TOPIC = "/rhtl/run/event"

_JSON_CHANNELS = {
    OBSERVATION_TOPIC: "rhtl.Observation",
    DECISION_TOPIC: "rhtl.Decision",
    SETPOINT_TOPIC: "rhtl.FlightSetpoint",
    STATUS_TOPIC: "rhtl.FlightStatus",
    FLOOR_TOPIC: "rhtl.FloorTruth",
    RUN_TOPIC: "rhtl.RunEvent",
}
_TYPED_CHANNELS: dict[str, Callable[..., Any]] = {
    TF_TOPIC: FrameTransformChannel,
    TF_STATIC_TOPIC: FrameTransformChannel,
    GRID_TOPIC: SceneUpdateChannel,
    REQUESTS_TOPIC: SceneUpdateChannel,
    WINDOW_TOPIC: SceneUpdateChannel,
    PLAN_TOPIC: SceneUpdateChannel,
    PATH_TOPIC: SceneUpdateChannel,
    CAMERA_TOPIC: CompressedImageChannel,
    CALIBRATION_TOPIC: CameraCalibrationChannel,
    EVENTS_TOPIC: LogChannel,
}


def decode_flight_doc(data: bytes, topic: str) -> dict[str, Any]:
    """A setpoint or flight-status message as the flight interface publishes it (a JSON
    object of finite values, a setpoint with its ``t_s``, a status with a ``transition``
    or ``failsafe`` object); raises :class:`MessageError` for anything else."""
    doc = json_object(data, topic, max_bytes=MAX_FLIGHT_DOC_BYTES, max_depth=8)
    if topic == SETPOINT_TOPIC:
        t = doc.get("t_s")
        if isinstance(t, bool) or not isinstance(t, int | float):
            raise MessageError(f"{topic}: expected a numeric t_s")
    elif not any(isinstance(doc.get(k), dict) for k in ("transition", "failsafe")):
        raise MessageError(f"{topic}: expected a 'transition' or 'failsafe' object")
    return doc


def frame_jpeg(f: CameraFrame) -> bytes:
    import cv2  # only a recording with camera frames needs OpenCV

    ok, jpeg = cv2.imencode(".jpg", f.image_bgr, [cv2.IMWRITE_JPEG_QUALITY, JPEG_QUALITY])
    if not ok:
        raise MessageError("JPEG encoding failed")
    return jpeg.tobytes()


_Item = tuple[str, Callable[[], Any], float]  # (topic, build the message, mission time)


class RunRecorder:
    """Writes one MCAP file (and serves it live with ``live_port``); thread-safe. Use as a
    context manager or call :meth:`close`. ``mission`` enables the 3D scene."""

    def __init__(
        self,
        path: Path,
        clock: Clock,
        *,
        mission: Mission | None = None,
        frame_every: int = 10,
        live_port: int | None = None,
        live_host: str = "127.0.0.1",
        flush_wall_s: float = FLUSH_WALL_S,
        flush_mission_s: float = FLUSH_MISSION_S,
    ) -> None:
        if frame_every < 1:
            raise ValueError("frame_every must be >= 1")
        self.path = path
        self.clock = clock
        self.mission = mission
        self.frame_every = frame_every
        self.flush_wall_s = flush_wall_s
        self.flush_mission_s = flush_mission_s
        self.batch = 200  # messages written before the writer pauses
        self.batch_pause_s = 0.01
        self.counts: dict[str, int] = {}
        self.rejected: dict[str, int] = {}
        self.errors = 0
        self.flushes = 0
        self.timebase = fx.TimeBase(time.time_ns() - round(clock.now_s() * 1e9))
        self._context = Context()
        self._mcap = foxglove.open_mcap(
            path,
            allow_overwrite=True,
            context=self._context,
            writer_options=MCAPWriteOptions(
                chunk_size=CHUNK_BYTES, compression=MCAPCompression.Zstd, profile=""
            ),
        )
        self._mcap.write_metadata(
            TIME_METADATA,
            {
                "utc_at_zero_ns": str(self.timebase.utc_at_zero_ns),
                "rule": "log_time_ns = utc_at_zero_ns + round(mission_t_s * 1e9)",
            },
        )
        self._channels: dict[str, Any] = {}
        self._queue: queue.SimpleQueue[_Item | None] = queue.SimpleQueue()
        self._subscribers: list[Any] = []
        self._frames_seen = 0
        self._lock = threading.Lock()
        self._written = threading.Condition()
        self._closed = False
        self._sensed: dict[Cell, str] = {}
        self._path_points: list[tuple[float, float, float]] = []
        self._last_pose: MocapPose | None = None
        self._calibrated: Any = None
        # every channel now, before a live client can connect: a channel created while a
        # client subscribes to the ones advertised just before can be refused by the server
        # ("subscribe to unknown channel"), so none is created lazily
        scene = {GRID_TOPIC, REQUESTS_TOPIC, WINDOW_TOPIC, PLAN_TOPIC, PATH_TOPIC, TF_STATIC_TOPIC}
        for topic in (*_TYPED_CHANNELS, *_JSON_CHANNELS):
            if mission is not None or topic not in scene:
                self._channel(topic)
        self._server = (
            foxglove.start_server(
                name="rhtl", host=live_host, port=live_port, context=self._context
            )
            if live_port is not None
            else None
        )
        self._thread = threading.Thread(target=self._write_loop, name="mcap-writer", daemon=True)
        self._thread.start()

    @property
    def live_port(self) -> int | None:
        return None if self._server is None else int(self._server.port)

    # -- channels
    def _channel(self, topic: str) -> Any:
        ch = self._channels.get(topic)
        if ch is None:
            if topic in _TYPED_CHANNELS:
                ch = _TYPED_CHANNELS[topic](topic, context=self._context)
            else:
                name = _JSON_CHANNELS.get(topic, "rhtl.Json")
                schema = Schema(
                    name=name,
                    encoding="jsonschema",
                    data=json.dumps({"title": name, "type": "object"}).encode(),
                )
                ch = Channel(topic, schema=schema, message_encoding="json", context=self._context)
            self._channels[topic] = ch
        return ch

    def _log(self, topic: str, msg: Any, t_s: float) -> None:
        self._channel(topic).log(msg, log_time=self.timebase.ns(t_s))
        with self._written:
            self.counts[topic] = self.counts.get(topic, 0) + 1
            self._written.notify_all()

    def wait_for_count(self, topic: str, n: int, timeout_wall_s: float) -> bool:
        """Wait (wall time) until ``n`` messages on ``topic`` are written; True if they were."""
        with self._written:
            return self._written.wait_for(lambda: self.counts.get(topic, 0) >= n, timeout_wall_s)

    def _reject(self, topic: str, exc: Exception) -> None:
        with self._lock:
            self.rejected[topic] = self.rejected.get(topic, 0) + 1
        log.debug("not recorded on %s: %s", topic, exc)

    # -- the writer thread
    def _write_loop(self) -> None:
        # Work in batches with a pause between them: a thread that never waits takes the
        # GIL for whole switch intervals from the threads that must answer in milliseconds
        # (setpoints, motion capture), which then fall behind at high SITL speeds.
        last_flush_wall = last_static_wall = -math.inf
        last_flush_t = last_path_t = -math.inf
        while True:
            if (
                self.mission is not None
                and time.monotonic() - last_static_wall >= STATIC_EVERY_WALL_S
            ):
                last_static_wall = time.monotonic()  # first thing: even a short file has its scene
                self._guard(self._write_static, self.clock.now_s())
            n = 0
            while n < self.batch:
                try:
                    item = self._queue.get(timeout=0.05) if n == 0 else self._queue.get_nowait()
                except queue.Empty:
                    break
                if item is None:
                    return
                self._write_item(item)
                n += 1
            wall, t = time.monotonic(), self.clock.now_s()
            if self._path_points and t - last_path_t >= PATH_EVERY_MISSION_S:
                last_path_t = t
                self._guard(self._write_path, t)
            if (
                wall - last_flush_wall >= self.flush_wall_s
                or t - last_flush_t >= self.flush_mission_s
            ):
                last_flush_wall, last_flush_t = wall, t
                self._guard(self._mcap.flush)
                self.flushes += 1
            if n:
                time.sleep(self.batch_pause_s)

    def _guard(self, fn: Callable[..., Any], *args: Any) -> None:
        try:
            fn(*args)
        except Exception as exc:  # one bad message must not end the recording
            self.errors += 1
            log.warning("recorder: %s: %s", getattr(fn, "__name__", fn), exc)

    def _write_item(self, item: _Item) -> None:
        topic, build, t_s = item
        try:
            msg = build()
        except (MessageError, ValueError) as exc:
            self._reject(topic, exc)
            return
        if msg is not None:
            self._guard(self._log, topic, msg, t_s)

    def _write_static(self, t_s: float) -> None:
        assert self.mission is not None
        stamp = self.timebase.stamp(t_s)
        self._log(GRID_TOPIC, fx.grid_scene(self.mission, stamp), t_s)
        self._log(REQUESTS_TOPIC, fx.requests_scene(self.mission, stamp, self._sensed), t_s)
        self._log(TF_STATIC_TOPIC, fx.camera_mount_transform(self.mission, stamp), t_s)

    def _write_path(self, t_s: float) -> None:
        self._log(PATH_TOPIC, fx.path_scene(self.timebase.stamp(t_s), self._path_points), t_s)

    def _enqueue(self, topic: str, build: Callable[[], Any], t_s: float | None = None) -> None:
        if self._closed:
            return
        self._queue.put((topic, build, self.clock.now_s() if t_s is None else t_s))

    # -- direct writes
    def write_json(self, topic: str, doc: dict[str, Any], *, t_s: float | None = None) -> None:
        """Record a JSON document produced by this process (at mission time ``t_s``, or
        now)."""
        data = json.dumps(doc, separators=(",", ":")).encode()
        self._enqueue(topic, lambda: data, t_s)

    def write_event(self, level: str, message: str, t_s: float | None = None) -> None:
        """A line for Foxglove's log panel (``/events``)."""
        t = self.clock.now_s() if t_s is None else t_s
        self._enqueue(
            EVENTS_TOPIC, lambda: fx.log_message(self.timebase.stamp(t), level, message), t
        )

    def write_pose(self, pose: MocapPose) -> None:
        def build() -> Any:
            p = pose.pos_enu_m
            if not self._path_points or math.dist(self._path_points[-1], p) >= fx.PATH_SPACING_M:
                self._path_points.append((p[0], p[1], p[2]))
            return fx.vehicle_transform(pose, self.timebase.stamp(pose.t_s))

        self._enqueue(TF_TOPIC, build)

    def write_observation(self, obs: Observation) -> None:
        self._enqueue(OBSERVATION_TOPIC, obs.to_bytes)

    def write_decision(self, doc: dict[str, Any]) -> None:
        """A planner decision (rhtl's channel) and what it changes in the scene: the
        sensing window, the local plan, the dynamic requests sensed, served requests."""
        t = float(doc.get("t_s", self.clock.now_s()))
        self.write_json(DECISION_TOPIC, doc, t_s=t)
        if self.mission is None:
            return
        mission = self.mission
        cell = doc.get("input_cell") or doc.get("cell")
        plan = [tuple(c) for c in doc.get("local_plan") or []]

        def scene() -> None:
            stamp = self.timebase.stamp(t)
            for x, y, lab in doc.get("sensed", []):
                if lab in mission.dynamic_requests:
                    self._sensed[(x, y)] = lab
                elif lab == "free":
                    self._sensed.pop((x, y), None)
            if cell is not None:
                self._log(WINDOW_TOPIC, fx.window_scene(mission, stamp, (cell[0], cell[1])), t)
            self._log(PLAN_TOPIC, fx.plan_scene(mission, stamp, plan), t)
            self._log(REQUESTS_TOPIC, fx.requests_scene(mission, stamp, self._sensed), t)
            for r in doc.get("serviced", []):
                self._log(EVENTS_TOPIC, fx.log_message(stamp, "info", f"served {r} at {cell}"), t)
            if doc.get("status", "ok") != "ok":
                text = f"planner {doc['status']}: {doc.get('reason', '')}"
                self._log(EVENTS_TOPIC, fx.log_message(stamp, "warning", text), t)

        self._enqueue(WINDOW_TOPIC, lambda: scene(), t)

    def attach(self, name: str, data: bytes, media_type: str = "text/plain") -> None:
        """Attach a file (e.g. the mission TOML), written at once (it survives a crash)."""
        ns = self.timebase.ns(self.clock.now_s())
        with self._lock:
            self._mcap.attach(
                log_time=ns, create_time=ns, name=name, media_type=media_type, data=data
            )

    def add_metadata(self, name: str, data: dict[str, str]) -> None:
        """A metadata record (string map), written at once."""
        with self._lock:
            self._mcap.write_metadata(name, {str(k): str(v) for k, v in data.items()})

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
        frames from ``session`` (callbacks run on zenoh's threads, decode, and enqueue). With
        ``mocap=False`` (``observations=False``) the caller feeds :meth:`write_pose`
        (:meth:`write_observation`) from a subscription it already has, e.g. to record what
        the runner used after re-stamping; ``frame_every`` overrides the constructor's (1 when
        zenoh already downsamples)."""
        if frame_every is not None:
            self.frame_every = frame_every

        def decoded(topic: str, decode: Callable[[bytes], Any], on: Callable[[Any], None]):
            def cb(sample: Any) -> None:
                try:
                    value = decode(sample.payload.to_bytes())
                except MessageError as exc:
                    self._reject(topic, exc)
                    return
                on(value)

            return cb

        def flight(topic: str) -> Callable[[Any], None]:
            def on(doc: dict[str, Any]) -> None:
                data = json.dumps(doc, separators=(",", ":")).encode()
                self._enqueue(topic, lambda: data)
                if topic == STATUS_TOPIC:
                    self._status_event(doc)

            return on

        def floor(truth: FloorTruth) -> None:
            self._enqueue(FLOOR_TOPIC, truth.to_bytes)

        def frame_cb(sample: Any) -> None:
            self._frames_seen += 1
            if (self._frames_seen - 1) % self.frame_every:
                return  # downsampled away before any copy
            data = sample.payload.to_bytes()
            try:
                frame = CameraFrame.from_bytes(data)
            except (MessageError, ValueError) as exc:
                self._reject(CAMERA_TOPIC, exc)
                return
            self._enqueue(CAMERA_TOPIC, lambda: self._frame_messages(frame))

        subs = [
            *(
                [
                    (
                        keys.mocap_pose(vehicle),
                        decoded(TF_TOPIC, MocapPose.from_bytes, self.write_pose),
                    )
                ]
                if mocap
                else []
            ),
            *(
                [
                    (
                        keys.vision_observation(vehicle),
                        decoded(OBSERVATION_TOPIC, Observation.from_bytes, self.write_observation),
                    )
                ]
                if observations
                else []
            ),
            (
                keys.flight_setpoint(vehicle),
                decoded(
                    SETPOINT_TOPIC,
                    lambda b: decode_flight_doc(b, SETPOINT_TOPIC),
                    flight(SETPOINT_TOPIC),
                ),
            ),
            (
                keys.flight_status(vehicle),
                decoded(
                    STATUS_TOPIC, lambda b: decode_flight_doc(b, STATUS_TOPIC), flight(STATUS_TOPIC)
                ),
            ),
            (keys.sim_floor(), decoded(FLOOR_TOPIC, FloorTruth.from_bytes, floor)),
            *([(keys.camera_frame(vehicle), frame_cb)] if frames else []),
        ]
        for key, cb in subs:
            self._subscribers.append(session.declare_subscriber(key, cb))

    def _status_event(self, doc: dict[str, Any]) -> None:
        if "transition" in doc:
            tr = doc["transition"]
            level, text = "info", f"{tr.get('from')} -> {tr.get('to')}: {tr.get('reason', '')}"
        else:
            level, text = "warning", f"failsafe: {json.dumps(doc['failsafe'])}"
        self.write_event(level, text)

    def _frame_messages(self, frame: CameraFrame) -> Any:
        stamp = self.timebase.stamp(frame.t_s)
        now = self.clock.now_s()
        if self.mission is not None and self._calibrated != frame.intrinsics:
            self._calibrated = frame.intrinsics
            cal = fx.camera_calibration(self.mission, frame.intrinsics, stamp)
            self._log(CALIBRATION_TOPIC, cal, now)
        return fx.jpeg_image(frame_jpeg(frame), stamp)

    def close(self) -> Path:
        """Stop subscribing, write what is queued, finish the file, stop the server."""
        if self._closed:
            return self.path
        for sub in self._subscribers:
            with contextlib.suppress(Exception):
                sub.undeclare()
        self._subscribers.clear()
        self._closed = True
        self._queue.put(None)
        self._thread.join()
        if self._path_points:
            self._guard(self._write_path, self.clock.now_s())
        with self._lock:
            self._mcap.write_metadata(
                "recorder",
                {
                    "counts": json.dumps(self.counts, sort_keys=True),
                    "rejected": json.dumps(self.rejected, sort_keys=True),
                    "errors": str(self.errors),
                    "flushes": str(self.flushes),
                },
            )
            self._mcap.close()
        if self._server is not None:
            self._server.stop()
        return self.path

    def __enter__(self) -> RunRecorder:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
