"""Reading a run's MCAP file back, including the file of a run that crashed.

Design decisions:

* Sequential reading with ``mcap``'s :class:`~mcap.stream_reader.StreamReader` (chunk CRCs
  checked), never the index: a run killed with ``kill -9`` leaves no summary section, no
  footer and often half a chunk; the stream reader returns every record up to the last
  complete one, and this module stops there and says so (:attr:`Recording.complete`,
  :attr:`Recording.messages`, :attr:`Recording.unread_bytes`). A record length beyond the
  file's size is damage, not a reason to allocate it.
* Foxglove's well-known messages are decoded with the schema the file carries
  (``mcap_protobuf``'s decoder: protobuf's dynamic messages built from the recorded
  FileDescriptorSet), rhtl's own channels as JSON through :mod:`rhtl.messages`.
* Recordings made before (the ``mcap`` JSON writer: no ``time`` metadata, JSON poses on
  ``rhtl/quad/mocap/pose``, topics without the leading ``/``) are still read, so no
  earlier flight is lost to the format change.
* Poses come back from ``/tf`` (``enu`` → ``base_link``); their mission time is recovered
  from the UTC stamp with the recording's ``time`` metadata. A decision names the pose it
  used by mission time; :meth:`Recording.pose_at` looks it up through the same integer
  nanoseconds the writer stamped, so no float comparison is involved.
"""

from __future__ import annotations

import json
import os
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from mcap.exceptions import McapError
from mcap.records import Attachment, Channel, Footer, Message, Metadata, Schema
from mcap.stream_reader import StreamReader

from ground_station.errors import GroundStationError
from ground_station.foxglove_scene import VEHICLE_FRAME, TimeBase
from ground_station.recording import (
    CAMERA_TOPIC,
    DECISION_TOPIC,
    FLOOR_TOPIC,
    MISSION_ATTACHMENT,
    OBSERVATION_TOPIC,
    RECORDING_NAME,
    RUN_TOPIC,
    SETPOINT_TOPIC,
    STATUS_TOPIC,
    TF_TOPIC,
    TIME_METADATA,
)
from rhtl.messages import FloorTruth, MessageError, MocapPose, Observation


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
    messages: int = 0  # messages read
    complete: bool = True  # the file ended with its footer
    unread_bytes: int = 0  # bytes after the last complete record (a crashed run)
    damage: str = ""  # what stopped the reading, when not complete
    timebase: TimeBase | None = None
    _pose_by_ns: dict[int, MocapPose] = field(default_factory=dict, repr=False)

    @property
    def mission_text(self) -> str | None:
        data = self.attachments.get(MISSION_ATTACHMENT)
        return data.decode("utf-8") if data is not None else None

    def pose_at(self, t_s: float) -> MocapPose | None:
        """The recorded pose stamped at mission time ``t_s`` (as a decision names it)."""
        if self.timebase is None:
            return None
        return self._pose_by_ns.get(self.timebase.ns(t_s))

    def recovery_note(self) -> str:
        """One line for a file that was cut short (empty for a complete one)."""
        if self.complete:
            return ""
        return (
            f"{self.path}: the recording was cut short ({self.damage}); recovered "
            f"{self.messages} messages up to the last complete chunk, "
            f"{self.unread_bytes} bytes after it unreadable"
        )


@dataclass
class RawMessage:
    topic: str
    schema: Schema | None
    encoding: str
    log_time: int
    data: bytes


MCAP_MAGIC = b"\x89MCAP0\r\n"  # opens and closes every MCAP file (the MCAP specification)


def _records(path: Path, rec: Recording) -> Iterator[Any]:
    size = os.path.getsize(path)
    with open(path, "rb") as f:
        reader = StreamReader(f, validate_crcs=True, record_size_limit=max(size, 1))
        it = reader.records
        good_end = 0
        while True:
            try:
                record = next(it)
            except StopIteration:
                return
            except Exception as exc:
                # whatever a damaged file makes the reader or its decompressor raise
                # (McapError, EOFError, struct.error, and zstandard.ZstdError, which derives
                # from Exception only: a file cut short and padded with zeros, as a power
                # loss leaves it) ends the readable part
                rec.complete = False
                rec.damage = type(exc).__name__ + (f": {exc}" if str(exc) else "")
                # the size now: a file still being written has grown since it was opened
                rec.unread_bytes = max(0, os.fstat(f.fileno()).st_size - good_end)
                return
            good_end = f.tell()  # records inside a chunk come after the whole chunk was read
            yield record
            if isinstance(record, Footer):
                tail = f.read(len(MCAP_MAGIC) + 1)
                if tail != MCAP_MAGIC:  # the closing magic is the last thing a writer writes
                    rec.complete = False
                    rec.damage = f"no closing magic after the footer ({len(tail)} bytes)"
                    rec.unread_bytes = len(tail)
                return


def _raw_messages(path: Path, rec: Recording) -> list[RawMessage]:
    schemas: dict[int, Schema] = {}
    channels: dict[int, Channel] = {}
    out: list[RawMessage] = []
    saw_footer = False
    for r in _records(path, rec):
        if isinstance(r, Schema):
            schemas[r.id] = r
        elif isinstance(r, Channel):
            channels[r.id] = r
        elif isinstance(r, Message):
            ch = channels.get(r.channel_id)
            if ch is None:
                continue
            out.append(
                RawMessage(
                    ch.topic, schemas.get(ch.schema_id), ch.message_encoding, r.log_time, r.data
                )
            )
        elif isinstance(r, Attachment):
            rec.attachments[r.name] = bytes(r.data)
        elif isinstance(r, Metadata):
            rec.metadata[r.name] = dict(r.metadata)
        elif isinstance(r, Footer):
            saw_footer = True
    if rec.complete and not saw_footer:
        rec.complete, rec.damage = False, "no footer"
    out.sort(key=lambda m: m.log_time)  # stable: write order within one log time
    return out


def read_recording(path: Path) -> Recording:
    """Decode a run's MCAP file, as much of it as is complete. Raises
    :class:`RecordingError` naming the file when nothing can be read."""
    from mcap_protobuf.decoder import DecoderFactory

    if path.is_dir():
        path = path / RECORDING_NAME
    if not path.is_file():
        raise RecordingError(f"{path}: no such recording (expected the {RECORDING_NAME} of a run)")
    rec = Recording(path=path)
    try:
        raw = _raw_messages(path, rec)
    except (McapError, EOFError, ValueError, OSError) as exc:  # e.g. no MCAP magic
        raise RecordingError(
            f"{path}: not a readable MCAP file ({type(exc).__name__}: {exc})"
        ) from None
    if not rec.complete and not rec.metadata and not raw:
        raise RecordingError(f"{path}: not a readable MCAP file ({rec.damage})")
    time_meta = rec.metadata.get(TIME_METADATA)
    raw = [_from_legacy(m) for m in raw]  # rhtl's channels were the bare zenoh keys
    if time_meta is None and any(m.topic == _LEGACY_POSE_TOPIC for m in raw):
        # a recording from before foxglove-sdk: mission seconds as log time, JSON poses
        rec.timebase = TimeBase(0)
    else:
        try:
            rec.timebase = TimeBase(int((time_meta or {})["utc_at_zero_ns"]))
        except (KeyError, ValueError):
            raise RecordingError(
                f"{path}: no '{TIME_METADATA}' metadata (not a recording of rhtl run?)"
            ) from None
    decoders = DecoderFactory()
    tb = rec.timebase
    for m in raw:
        rec.messages += 1
        try:
            _decode(rec, m, decoders, tb)
        except (MessageError, KeyError, TypeError, ValueError, json.JSONDecodeError) as exc:
            raise RecordingError(f"{path}: malformed message on {m.topic} ({exc})") from None
    return rec


# the topics of recordings made with the mcap JSON writer (before foxglove-sdk)
_LEGACY_POSE_TOPIC = "rhtl/quad/mocap/pose"
_LEGACY_TOPICS = {
    _LEGACY_POSE_TOPIC: _LEGACY_POSE_TOPIC,
    "rhtl/quad/vision/observation": OBSERVATION_TOPIC,
    "rhtl/quad/planner/decision": DECISION_TOPIC,
    "rhtl/quad/flight/setpoint": SETPOINT_TOPIC,
    "rhtl/quad/flight/status": STATUS_TOPIC,
    "rhtl/sim/floor": FLOOR_TOPIC,
    "rhtl/run/event": RUN_TOPIC,
    "rhtl/quad/camera/frame": CAMERA_TOPIC,
}


def _from_legacy(m: RawMessage) -> RawMessage:
    return RawMessage(
        _LEGACY_TOPICS.get(m.topic, m.topic), m.schema, m.encoding, m.log_time, m.data
    )


def _legacy_pose(rec: Recording, data: bytes, tb: TimeBase) -> None:
    """A ``foxglove.PoseInFrame``-like JSON pose with its exact ``t_s`` (old recordings)."""
    doc = json.loads(data)
    pos, q = doc["pose"]["position"], doc["pose"]["orientation"]
    pose = MocapPose(
        t_s=float(doc["t_s"]),
        pos_enu_m=(pos["x"], pos["y"], pos["z"]),
        quat_enu_flu_wxyz=(q["w"], q["x"], q["y"], q["z"]),
        seq=int(doc.get("seq", 0)),
    )
    rec.poses.append(pose)
    rec._pose_by_ns[tb.ns(pose.t_s)] = pose


def _decode(rec: Recording, m: RawMessage, decoders: Any, tb: TimeBase) -> None:
    rec.topics[m.topic] = rec.topics.get(m.topic, 0) + 1
    if m.topic == _LEGACY_POSE_TOPIC:
        _legacy_pose(rec, m.data, tb)
    elif m.topic == TF_TOPIC:
        decode = decoders.decoder_for(m.encoding, m.schema)
        tf = decode(m.data)
        if tf.child_frame_id != VEHICLE_FRAME:
            return
        ns = tf.timestamp.seconds * 1_000_000_000 + tf.timestamp.nanos
        t, q = tf.translation, tf.rotation
        pose = MocapPose(
            t_s=tb.t_s(ns),
            pos_enu_m=(t.x, t.y, t.z),
            quat_enu_flu_wxyz=(q.w, q.x, q.y, q.z),
            seq=len(rec.poses),
        )
        rec.poses.append(pose)
        rec._pose_by_ns[ns] = pose
    elif m.topic == OBSERVATION_TOPIC:
        rec.observations.append(Observation.from_bytes(m.data))
    elif m.topic == DECISION_TOPIC:
        rec.decisions.append(json.loads(m.data))
    elif m.topic == SETPOINT_TOPIC:
        rec.setpoints.append(json.loads(m.data))
    elif m.topic == STATUS_TOPIC:
        rec.statuses.append(json.loads(m.data))
    elif m.topic == FLOOR_TOPIC:
        rec.floor.append(FloorTruth.from_bytes(m.data))
    elif m.topic == RUN_TOPIC:
        rec.events.append(json.loads(m.data))
    elif m.topic == CAMERA_TOPIC:
        rec.frame_count += 1


def raw_messages(path: Path) -> list[RawMessage]:
    """Every complete message undecoded (topic, schema, encoding, log time, bytes), in
    log-time order."""
    return _raw_messages(path, Recording(path=path))
