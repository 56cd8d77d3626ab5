"""Wire messages carried on zenoh between processes.

Each message is a frozen dataclass with ``to_bytes()`` and ``from_bytes()``. Small
high-rate messages (pose, clock) use a fixed little-endian ``struct`` layout preceded by
a 4-byte magic and a version byte; camera frames are a struct header followed by the raw
BGR pixels; low-rate messages (observations, floor truth) are UTF-8 JSON. A message that
does not decode raises :class:`MessageError`, never anything else.

Conventions: times are seconds on the mission clock (the SITL's simulated clock, or the
wall clock on a real flight) and named ``t_s``; positions are ENU metres in the motion-
capture frame (``pos_enu_m``); quaternions are **(w, x, y, z)** and rotate the body frame
FLU (x forward, y left, z up) into ENU (``quat_enu_flu_wxyz``).
"""

from __future__ import annotations

import json
import logging
import struct
from collections.abc import Callable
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


WIRE_VERSION = 1  # the byte after the magic; another version is refused, not misread


def _unpack(fmt: struct.Struct, magic: bytes, data: bytes, what: str) -> tuple[Any, ...]:
    if len(data) < fmt.size or data[:4] != magic:
        raise MessageError(f"not a {what} message ({len(data)} bytes)")
    fields = fmt.unpack_from(data)
    if fields[1] != WIRE_VERSION:
        raise MessageError(f"{what} message of version {fields[1]}: expected {WIRE_VERSION}")
    return fields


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
        _, _, seq, t, px, py, pz, qw, qx, qy, qz = _unpack(_POSE, b"RPOS", data, "pose")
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
        _, _, t, speed = _unpack(_CLOCK, b"RCLK", data, "clock")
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
        _, _, seq, t, w, h, fx, fy, cx, cy = _unpack(_FRAME, b"RFRM", data, "camera frame")
        n = w * h * 3
        if len(data) != _FRAME.size + n:
            raise MessageError(
                f"camera frame of {w}x{h} needs {n} pixel bytes, got {len(data) - _FRAME.size}"
            )
        img = np.frombuffer(data, dtype=np.uint8, count=n, offset=_FRAME.size).reshape(h, w, 3)
        return cls(t_s=t, seq=seq, intrinsics=CameraIntrinsics(w, h, fx, fy, cx, cy), image_bgr=img)


# ----------------------------------------------------------------------------- JSON messages


def _json_loads(data: bytes, what: str) -> dict[str, Any]:
    try:
        doc = json.loads(bytes(data).decode("utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise MessageError(f"not a {what} message: {exc}") from None
    if not isinstance(doc, dict):
        raise MessageError(f"not a {what} message: expected a JSON object")
    return doc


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
        return json.dumps(doc, separators=(",", ":")).encode()

    @classmethod
    def from_bytes(cls, data: bytes) -> Observation:
        doc = _json_loads(data, "observation")
        try:
            vc = doc["vehicle_cell"]
            cells = tuple(
                CellObservation(cell=(int(x), int(y)), label=str(lab), confidence=float(conf))
                for x, y, lab, conf in doc["cells"]
            )
            return cls(
                t_s=float(doc["t_s"]),
                frame_seq=int(doc["frame_seq"]),
                vehicle_cell=(int(vc[0]), int(vc[1])) if vc is not None else None,
                cells=cells,
            )
        except (KeyError, TypeError, ValueError) as exc:
            raise MessageError(f"malformed observation: {exc}") from None


@dataclass(frozen=True)
class FloorTruth:
    """Ground truth of the floor: the request each non-free cell shows at ``t_s``."""

    t_s: float
    labels: tuple[tuple[tuple[int, int], str], ...]

    def to_bytes(self) -> bytes:
        doc = {"t_s": self.t_s, "labels": [[c[0], c[1], lab] for c, lab in self.labels]}
        return json.dumps(doc, separators=(",", ":")).encode()

    @classmethod
    def from_bytes(cls, data: bytes) -> FloorTruth:
        doc = _json_loads(data, "floor truth")
        try:
            labels = tuple(((int(x), int(y)), str(lab)) for x, y, lab in doc["labels"])
            return cls(t_s=float(doc["t_s"]), labels=labels)
        except (KeyError, TypeError, ValueError) as exc:
            raise MessageError(f"malformed floor truth: {exc}") from None
