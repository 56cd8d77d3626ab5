"""Wire messages carried on zenoh between processes.

Each message is a frozen dataclass with ``to_bytes()`` and ``from_bytes()``. Small
high-rate messages (pose, clock) use a fixed little-endian ``struct`` layout preceded by
a 4-byte magic and a version byte; camera frames are a struct header followed by the raw
BGR pixels; low-rate messages (observations, floor truth) are UTF-8 JSON. A message that
does not decode raises :class:`MessageError`, never anything else.

Validation at the door (input from the network is hostile until validated): a binary
message must have exactly its length, its magic and its version byte (:data:`WIRE_VERSION`);
every number must be finite and within the bounds below (times within ±:data:`MAX_TIME_S`,
positions within :data:`MAX_POS_M`, unit quaternions to within :data:`QUAT_NORM_TOL`,
camera sizes up to :data:`MAX_IMAGE_SIDE`, cells within :data:`MAX_CELL_INDEX`, confidences
in [0, 1], at most :data:`MAX_JSON_CELLS` cells and :data:`MAX_JSON_BYTES` bytes of JSON).
The bounds are sanity bounds on the wire, not the mission's: the flight interface and the
runner still check poses against the grid and time against the clock.

Conventions: times are seconds on the mission clock (the SITL's simulated clock, or the
wall clock on a real flight) and named ``t_s``; positions are ENU metres in the motion-
capture frame (``pos_enu_m``); quaternions are **(w, x, y, z)** and rotate the body frame
FLU (x forward, y left, z up) into ENU (``quat_enu_flu_wxyz``).
"""

from __future__ import annotations

import json
import logging
import math
import struct
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any, TypeVar

import numpy as np

from rhtl.errors import RhtlError

Vec3 = tuple[float, float, float]
Quat = tuple[float, float, float, float]


class MessageError(RhtlError, ValueError):
    """Bytes that are not the expected message."""


T = TypeVar("T")


def decode_sample(
    sample: Any, from_bytes: Callable[[bytes], T], what: str, logger: logging.Logger
) -> T | None:
    """A zenoh sample's payload decoded by ``from_bytes``, or None (logged at warning,
    naming ``what``) for bytes that are not that message: input from the network is
    hostile, and a subscriber callback must never raise."""
    try:
        return from_bytes(sample.payload.to_bytes())
    except MessageError as exc:
        logger.warning("bad %s: %s", what, exc)
        return None


WIRE_VERSION = 1
MAX_TIME_S = 1e10  # an epoch second in 2286: anything beyond is not a time
MAX_POS_M = 1e4
QUAT_NORM_TOL = 0.05
MAX_SPEED_FACTOR = 1e4  # --speed above this is not a real-time factor
MAX_IMAGE_SIDE = 8192
MAX_CELL_INDEX = 100_000
MAX_JSON_CELLS = 100_000
MAX_JSON_BYTES = 4 << 20
MAX_LABEL_CHARS = 64
MAX_SEQ = 2**63


def unpack_message(
    fmt: struct.Struct, magic: bytes, data: bytes, what: str, exact: bool = True
) -> tuple[Any, ...]:
    """The fields of a binary message (``magic`` and version first), or :class:`MessageError`
    for the wrong length (``exact``: exactly ``fmt.size``; else at least), magic or version."""
    n = len(data)
    if n < fmt.size or (exact and n != fmt.size) or bytes(data[:4]) != magic:
        raise MessageError(f"not a {what} message ({n} bytes, expected {fmt.size})")
    fields = fmt.unpack_from(data)
    if fields[1] != WIRE_VERSION:
        raise MessageError(f"{what} message of version {fields[1]}, expected {WIRE_VERSION}")
    return fields


def _finite(x: float, what: str, bound: float) -> float:
    if not math.isfinite(x) or abs(x) > bound:
        raise MessageError(f"{what} = {x!r}: expected a finite number within ±{bound:g}")
    return x


def _time(x: float, what: str) -> float:
    return _finite(x, what, MAX_TIME_S)


# ----------------------------------------------------------------------------- pose

_POSE = struct.Struct("<4sBxxxQd3d4d")


@dataclass(frozen=True)
class MocapPose:
    """A motion-capture rigid-body pose at capture time ``t_s``."""

    t_s: float
    pos_enu_m: Vec3
    quat_enu_flu_wxyz: Quat
    seq: int = 0

    def to_bytes(self) -> bytes:
        return _POSE.pack(
            b"RPOS", WIRE_VERSION, self.seq, self.t_s, *self.pos_enu_m, *self.quat_enu_flu_wxyz
        )

    @classmethod
    def from_bytes(cls, data: bytes) -> MocapPose:
        _, _, seq, t, px, py, pz, qw, qx, qy, qz = unpack_message(_POSE, b"RPOS", data, "pose")
        _time(t, "pose t_s")
        for name, v in (("x", px), ("y", py), ("z", pz)):
            _finite(v, f"pose pos_enu_m.{name}", MAX_POS_M)
        for v in (qw, qx, qy, qz):
            _finite(v, "pose quaternion component", 1.0 + QUAT_NORM_TOL)
        norm = math.sqrt(qw * qw + qx * qx + qy * qy + qz * qz)
        if abs(norm - 1.0) > QUAT_NORM_TOL:
            raise MessageError(f"pose quaternion of norm {norm:.3f}: expected a unit quaternion")
        if seq >= MAX_SEQ:
            raise MessageError(f"pose seq {seq}: expected below 2^63")
        return cls(t_s=t, pos_enu_m=(px, py, pz), quat_enu_flu_wxyz=(qw, qx, qy, qz), seq=seq)


# ----------------------------------------------------------------------------- clock

_CLOCK = struct.Struct("<4sBxxxdd")


@dataclass(frozen=True)
class ClockTick:
    """The simulated time ``t_s`` and the real-time factor the simulator runs at
    (``speed`` 0.0 means as fast as possible)."""

    t_s: float
    speed: float = 1.0

    def to_bytes(self) -> bytes:
        return _CLOCK.pack(b"RCLK", WIRE_VERSION, self.t_s, self.speed)

    @classmethod
    def from_bytes(cls, data: bytes) -> ClockTick:
        _, _, t, speed = unpack_message(_CLOCK, b"RCLK", data, "clock")
        if not math.isfinite(t) or not 0.0 <= t <= MAX_TIME_S:
            raise MessageError(f"clock t_s = {t!r}: expected a finite time in [0, {MAX_TIME_S:g}]")
        if not math.isfinite(speed) or not 0.0 <= speed <= MAX_SPEED_FACTOR:
            raise MessageError(f"clock speed = {speed!r}: expected 0 (max) .. {MAX_SPEED_FACTOR:g}")
        return cls(t_s=t, speed=speed)


# ----------------------------------------------------------------------------- camera

_FRAME = struct.Struct("<4sBxxxQdIIdddd")


@dataclass(frozen=True)
class CameraIntrinsics:
    """Pinhole intrinsics in pixels for an image of ``width`` x ``height``."""

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float


@dataclass(frozen=True, eq=False)
class CameraFrame:
    """A BGR uint8 image of shape (height, width, 3) exposed at ``t_s``.

    The camera is mounted as :data:`rhtl.frames.R_FLU_FROM_CAM` says (looking down, the
    top of the image towards the body's front); ``t_s`` is the exposure time."""

    t_s: float
    seq: int
    intrinsics: CameraIntrinsics
    image_bgr: np.ndarray

    def to_bytes(self) -> bytes:
        k = self.intrinsics
        img = np.ascontiguousarray(self.image_bgr, dtype=np.uint8)
        if img.shape != (k.height, k.width, 3):
            raise MessageError(
                f"frame shape {img.shape} does not match intrinsics {k.width}x{k.height}"
            )
        head = _FRAME.pack(
            b"RFRM", WIRE_VERSION, self.seq, self.t_s, k.width, k.height, k.fx, k.fy, k.cx, k.cy
        )
        return head + img.tobytes()

    @classmethod
    def from_bytes(cls, data: bytes) -> CameraFrame:
        _, _, seq, t, w, h, fx, fy, cx, cy = unpack_message(
            _FRAME, b"RFRM", data, "camera frame", exact=False
        )
        _time(t, "camera frame t_s")
        if not (1 <= w <= MAX_IMAGE_SIDE and 1 <= h <= MAX_IMAGE_SIDE):
            raise MessageError(f"camera frame of {w}x{h}: expected 1..{MAX_IMAGE_SIDE} a side")
        for name, v, lim in (("fx", fx, 1e6), ("fy", fy, 1e6)):
            if not math.isfinite(v) or not 0.0 < v <= lim:
                raise MessageError(f"camera frame {name} = {v!r}: expected a positive focal length")
        for name, v in (("cx", cx), ("cy", cy)):
            _finite(v, f"camera frame {name}", 4.0 * MAX_IMAGE_SIDE)
        if seq >= MAX_SEQ:
            raise MessageError(f"camera frame seq {seq}: expected below 2^63")
        n = w * h * 3
        if len(data) != _FRAME.size + n:
            raise MessageError(
                f"camera frame of {w}x{h} needs {n} pixel bytes, got {len(data) - _FRAME.size}"
            )
        img = np.frombuffer(data, dtype=np.uint8, count=n, offset=_FRAME.size).reshape(h, w, 3)
        return cls(t_s=t, seq=seq, intrinsics=CameraIntrinsics(w, h, fx, fy, cx, cy), image_bgr=img)


# ----------------------------------------------------------------------------- JSON messages


MAX_JSON_INT_DIGITS = 20  # 2^64 has 20 digits; a longer literal is not a count or a seq


def _no_constant(name: str) -> Any:
    raise ValueError(f"{name} is not a number")


def _finite_float(text: str) -> float:
    x = float(text)
    if not math.isfinite(x):  # 1e400 parses as inf
        raise ValueError(f"{text[:40]} is beyond a double")
    return x


def _bounded_int(text: str) -> int:
    if len(text.lstrip("-")) > MAX_JSON_INT_DIGITS:  # before int(): no 4300-digit ValueError
        raise ValueError(f"an integer of {len(text)} digits")
    return int(text)


def _depth(value: Any) -> int:
    if isinstance(value, dict):
        return 1 + max((_depth(v) for v in value.values()), default=0)
    if isinstance(value, list):
        return 1 + max((_depth(v) for v in value), default=0)
    return 0


def _finite_or_none(value: Any) -> Any:
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: _finite_or_none(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_finite_or_none(v) for v in value]
    if hasattr(value, "item") and callable(value.item):  # a numpy scalar
        return _finite_or_none(value.item())
    return value


def json_bytes(doc: Mapping[str, Any]) -> bytes:
    """``doc`` as compact JSON that :func:`json_object` takes back: a non-finite float (a
    statistic of no samples, a clock that closed) becomes ``null`` instead of the ``NaN``
    that Python's ``json`` writes and the receiving side refuses with the whole message."""
    return json.dumps(_finite_or_none(doc), separators=(",", ":"), allow_nan=False).encode()


def json_object(
    data: bytes, what: str, max_bytes: int = MAX_JSON_BYTES, max_depth: int | None = None
) -> dict[str, Any]:
    """The JSON object in ``data``, every number in it finite: ``NaN``/``Infinity`` (which
    Python's ``json`` accepts), floats beyond a double and integers of more than
    :data:`MAX_JSON_INT_DIGITS` digits are refused while parsing, as are more than
    ``max_bytes`` bytes and (with ``max_depth``) deeper nesting. The one JSON door of every
    decoder of network input; raises only :class:`MessageError`."""
    if len(data) > max_bytes:
        raise MessageError(f"{what} message of {len(data)} bytes: at most {max_bytes}")
    try:
        doc = json.loads(
            bytes(data).decode("utf-8"),
            parse_constant=_no_constant,
            parse_float=_finite_float,
            parse_int=_bounded_int,
        )
    except (UnicodeDecodeError, RecursionError, ValueError) as exc:  # JSONDecodeError is one
        raise MessageError(f"not a {what} message: {type(exc).__name__}: {exc}") from None
    if not isinstance(doc, dict):
        raise MessageError(f"not a {what} message: expected a JSON object")
    if max_depth is not None and _depth(doc) > max_depth:
        raise MessageError(f"{what} message nested more than {max_depth} levels deep")
    return doc


def json_int(v: Any, what: str, lo: int, hi: int) -> int:
    """A JSON integer (not a bool, not a float) in [lo, hi]."""
    if isinstance(v, bool) or not isinstance(v, int) or not lo <= v <= hi:
        raise MessageError(f"{what} = {v!r}: expected an integer in [{lo}, {hi}]")
    return v


def json_number(v: Any, what: str, lo: float, hi: float) -> float:
    """A finite JSON number in [lo, hi] (NaN and Infinity, which Python's json accepts,
    are refused)."""
    if isinstance(v, bool) or not isinstance(v, int | float):
        raise MessageError(f"{what} = {v!r}: expected a number")
    if not lo <= v <= hi:  # compared before float(): an int beyond a double is refused
        raise MessageError(f"{what} = {v!r:.40}: expected a finite number in [{lo:g}, {hi:g}]")
    x = float(v)
    if not math.isfinite(x):
        raise MessageError(f"{what} = {v!r}: expected a finite number in [{lo:g}, {hi:g}]")
    return x


def _json_cell(v: Any, what: str) -> tuple[int, int]:
    if not isinstance(v, list) or len(v) != 2:
        raise MessageError(f"{what} = {v!r}: expected [x, y]")
    return (
        json_int(v[0], f"{what}[0]", -MAX_CELL_INDEX, MAX_CELL_INDEX),
        json_int(v[1], f"{what}[1]", -MAX_CELL_INDEX, MAX_CELL_INDEX),
    )


def _json_label(v: Any, what: str) -> str:
    if not isinstance(v, str) or not 0 < len(v) <= MAX_LABEL_CHARS:
        raise MessageError(f"{what} = {v!r}: expected a label of 1..{MAX_LABEL_CHARS} characters")
    return v


def _json_list(doc: dict[str, Any], key: str, what: str) -> list[Any]:
    v = doc.get(key)
    if not isinstance(v, list) or len(v) > MAX_JSON_CELLS:
        raise MessageError(f"{what}.{key}: expected a list of at most {MAX_JSON_CELLS} entries")
    return v


def _json_time(doc: dict[str, Any], what: str) -> float:
    if "t_s" not in doc:
        raise MessageError(f"{what}: missing t_s")
    return json_number(doc["t_s"], f"{what}.t_s", -MAX_TIME_S, MAX_TIME_S)


@dataclass(frozen=True)
class CellObservation:
    cell: tuple[int, int]
    label: str  # "free", a request name, or "unknown"
    confidence: float


@dataclass(frozen=True)
class Observation:
    """What the vision process sensed in one frame."""

    t_s: float
    frame_seq: int
    vehicle_cell: tuple[int, int] | None
    cells: tuple[CellObservation, ...]

    def to_bytes(self) -> bytes:
        doc = {
            "t_s": self.t_s,
            "frame_seq": self.frame_seq,
            "vehicle_cell": list(self.vehicle_cell) if self.vehicle_cell is not None else None,
            "cells": [[c.cell[0], c.cell[1], c.label, round(c.confidence, 4)] for c in self.cells],
        }
        return json_bytes(doc)

    @classmethod
    def from_bytes(cls, data: bytes) -> Observation:
        doc = json_object(data, "observation")
        t = _json_time(doc, "observation")
        seq = json_int(doc.get("frame_seq"), "observation.frame_seq", 0, MAX_SEQ - 1)
        if "vehicle_cell" not in doc:
            raise MessageError("observation: missing vehicle_cell")
        vc = doc["vehicle_cell"]
        vehicle = None if vc is None else _json_cell(vc, "observation.vehicle_cell")
        cells = []
        for i, entry in enumerate(_json_list(doc, "cells", "observation")):
            what = f"observation.cells[{i}]"
            if not isinstance(entry, list) or len(entry) != 4:
                raise MessageError(f"{what}: expected [x, y, label, confidence]")
            cells.append(
                CellObservation(
                    cell=_json_cell(entry[:2], what),
                    label=_json_label(entry[2], f"{what}.label"),
                    confidence=json_number(entry[3], f"{what}.confidence", 0.0, 1.0),
                )
            )
        return cls(t_s=t, frame_seq=seq, vehicle_cell=vehicle, cells=tuple(cells))


@dataclass(frozen=True)
class FloorTruth:
    """Ground truth of the floor: the request each non-free cell shows at ``t_s``."""

    t_s: float
    labels: tuple[tuple[tuple[int, int], str], ...]

    def to_bytes(self) -> bytes:
        doc = {"t_s": self.t_s, "labels": [[c[0], c[1], lab] for c, lab in self.labels]}
        return json_bytes(doc)

    @classmethod
    def from_bytes(cls, data: bytes) -> FloorTruth:
        doc = json_object(data, "floor truth")
        t = _json_time(doc, "floor truth")
        labels = []
        for i, entry in enumerate(_json_list(doc, "labels", "floor truth")):
            what = f"floor truth.labels[{i}]"
            if not isinstance(entry, list) or len(entry) != 3:
                raise MessageError(f"{what}: expected [x, y, label]")
            labels.append((_json_cell(entry[:2], what), _json_label(entry[2], f"{what}.label")))
        return cls(t_s=t, labels=tuple(labels))
