"""What a run looks like in Foxglove: its messages in Foxglove's well-known schemas.

Pure functions from rhtl's state (mission, poses, decisions, frames) to
``foxglove.messages`` objects; :mod:`ground_station.recording` logs them to the MCAP file
and the live WebSocket server.

Design decisions:

* Frames: ``enu`` is the fixed frame (motion capture's ENU, metres), ``base_link`` the
  vehicle (FLU body axes), ``camera`` the optical frame (x right, y down, z forward), fixed
  to ``base_link`` by the mission's ``[camera]`` mount
  (:attr:`rhtl.camera_model.CameraMount.r_flu_cam`, ``offset_flu_m``). The vehicle is a
  ``FrameTransform`` ``enu`` → ``base_link`` per pose.
* One ``SceneUpdate`` topic per layer, each entity replacing its previous self (same
  ``id``): the grid (floor cells in the free colour, thin tiles so cells stay visible),
  the requests (static from the mission, dynamic as the planner sensed them, in the
  mission's colours), the sensing window (a line loop round the window of the cell the
  last decision was taken in), the local plan (cell centres from the vehicle's cell to
  the end of the plan, then the target), and the flown path (a line strip of the
  motion-capture track, thinned to one point per ``PATH_SPACING_M``).
* Times are UTC (:class:`TimeBase`): the run's wall-clock start plus mission time, so an
  MCAP and the autopilot's ``.tlog`` line up on one axis.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass

import numpy as np
from foxglove.messages import (
    CameraCalibration,
    Color,
    CompressedImage,
    CubePrimitive,
    FrameTransform,
    LinePrimitive,
    LinePrimitiveLineType,
    Log,
    LogLevel,
    Point3,
    Pose,
    Quaternion,
    SceneEntity,
    SceneUpdate,
    Timestamp,
    Vector3,
)

from rhtl.frames import matrix_to_quat
from rhtl.grid import Cell
from rhtl.messages import CameraIntrinsics, MocapPose
from rhtl.mission import Mission

WORLD_FRAME = "enu"
VEHICLE_FRAME = "base_link"
CAMERA_FRAME = "camera"
PATH_SPACING_M = 0.05
TILE_M = 0.01  # tile thickness
_GREY = (128, 128, 128)


@dataclass(frozen=True)
class TimeBase:
    """Mission seconds ↔ UTC nanoseconds: ``utc_ns = utc_at_zero_ns + round(t_s * 1e9)``."""

    utc_at_zero_ns: int

    def ns(self, t_s: float) -> int:
        return max(0, self.utc_at_zero_ns + round(t_s * 1e9))

    def stamp(self, t_s: float) -> Timestamp:
        ns = self.ns(t_s)
        return Timestamp(sec=ns // 1_000_000_000, nsec=ns % 1_000_000_000)

    def t_s(self, utc_ns: int) -> float:
        return (utc_ns - self.utc_at_zero_ns) * 1e-9


def _color(rgb: tuple[int, int, int], alpha: float = 1.0) -> Color:
    return Color(r=rgb[0] / 255.0, g=rgb[1] / 255.0, b=rgb[2] / 255.0, a=alpha)


def _identity() -> Quaternion:
    return Quaternion(x=0.0, y=0.0, z=0.0, w=1.0)


def _tile(mission: Mission, cell: Cell, rgb: tuple[int, int, int], z_m: float, shrink: float):
    x0, y0, x1, y1 = mission.grid.bounds_enu_m(cell)
    w, h = (x1 - x0) * shrink, (y1 - y0) * shrink
    return CubePrimitive(
        pose=Pose(
            position=Vector3(x=(x0 + x1) / 2, y=(y0 + y1) / 2, z=z_m), orientation=_identity()
        ),
        size=Vector3(x=w, y=h, z=TILE_M),
        color=_color(rgb),
    )


def _entity(eid: str, t: Timestamp, **primitives) -> SceneEntity:
    return SceneEntity(timestamp=t, frame_id=WORLD_FRAME, id=eid, **primitives)


def grid_scene(mission: Mission, t: Timestamp) -> SceneUpdate:
    """The floor: every cell a tile in the free colour, slightly smaller than the cell."""
    free = mission.color_table.get("free", (235, 235, 235))
    cubes = [_tile(mission, c, free, -TILE_M, 0.94) for c in mission.grid.cells()]
    return SceneUpdate(entities=[_entity("grid", t, cubes=cubes)])


def requests_scene(mission: Mission, t: Timestamp, sensed: Mapping[Cell, str]) -> SceneUpdate:
    """Static requests from the mission and dynamic ones as sensed, in their colours."""
    colors = mission.color_table
    static = [
        _tile(mission, c, colors.get(name, _GREY), 0.0, 0.94)
        for name, cells in mission.static
        for c in cells
    ]
    dynamic = [
        _tile(mission, c, colors.get(name, _GREY), 0.0, 0.94) for c, name in sorted(sensed.items())
    ]
    return SceneUpdate(
        entities=[_entity("static", t, cubes=static), _entity("dynamic", t, cubes=dynamic)]
    )


def _line(points: Sequence[tuple[float, float, float]], rgb, width_m: float, kind) -> LinePrimitive:
    return LinePrimitive(
        type=kind,
        pose=Pose(position=Vector3(x=0.0, y=0.0, z=0.0), orientation=_identity()),
        thickness=width_m,
        scale_invariant=False,
        points=[Point3(x=x, y=y, z=z) for x, y, z in points],
        color=_color(rgb),
    )


def window_scene(mission: Mission, t: Timestamp, cell: Cell) -> SceneUpdate:
    """A line loop round the sensing window of ``cell`` (clipped to the grid)."""
    cells = list(mission.grid.window(cell, mission.vehicle.sensing))
    bounds = [mission.grid.bounds_enu_m(c) for c in cells]
    x0, y0 = min(b[0] for b in bounds), min(b[1] for b in bounds)
    x1, y1 = max(b[2] for b in bounds), max(b[3] for b in bounds)
    z = 0.02
    loop = [(x0, y0, z), (x1, y0, z), (x1, y1, z), (x0, y1, z)]
    line = _line(loop, (30, 144, 255), 0.03, LinePrimitiveLineType.LineLoop)
    return SceneUpdate(entities=[_entity("window", t, lines=[line])])


def plan_scene(mission: Mission, t: Timestamp, plan: Sequence[Cell]) -> SceneUpdate:
    """The local plan through the cell centres, at flight altitude."""
    z = mission.vehicle.altitude_m
    pts = [(*mission.grid.center_enu_m(c), z) for c in plan]
    lines = [_line(pts, (255, 140, 0), 0.04, LinePrimitiveLineType.LineStrip)] if pts else []
    return SceneUpdate(entities=[_entity("plan", t, lines=lines)])


def thin_track(track: Iterable[MocapPose], spacing_m: float = PATH_SPACING_M) -> list[tuple]:
    """The track's positions, one at least ``spacing_m`` from the previous kept one."""
    out: list[tuple[float, float, float]] = []
    for p in track:
        x, y, z = p.pos_enu_m
        if not out or math.dist(out[-1], (x, y, z)) >= spacing_m:
            out.append((x, y, z))
    return out


def path_scene(t: Timestamp, points: Sequence[tuple[float, float, float]]) -> SceneUpdate:
    lines = [_line(points, (20, 20, 20), 0.02, LinePrimitiveLineType.LineStrip)] if points else []
    return SceneUpdate(entities=[_entity("flown_path", t, lines=lines)])


def vehicle_transform(pose: MocapPose, t: Timestamp) -> FrameTransform:
    w, x, y, z = pose.quat_enu_flu_wxyz
    px, py, pz = pose.pos_enu_m
    return FrameTransform(
        timestamp=t,
        parent_frame_id=WORLD_FRAME,
        child_frame_id=VEHICLE_FRAME,
        translation=Vector3(x=px, y=py, z=pz),
        rotation=Quaternion(x=x, y=y, z=z, w=w),
    )


def camera_mount_transform(mission: Mission, t: Timestamp) -> FrameTransform:
    """``base_link`` → ``camera`` from the mission's mount (nominal: looking down)."""
    mount = mission.camera.mount
    w, x, y, z = matrix_to_quat(np.asarray(mount.r_flu_cam))
    ox, oy, oz = mount.offset_flu_m
    return FrameTransform(
        timestamp=t,
        parent_frame_id=VEHICLE_FRAME,
        child_frame_id=CAMERA_FRAME,
        translation=Vector3(x=ox, y=oy, z=oz),
        rotation=Quaternion(x=x, y=y, z=z, w=w),
    )


def camera_calibration(mission: Mission, k: CameraIntrinsics, t: Timestamp) -> CameraCalibration:
    """The calibration of frames with intrinsics ``k`` (OpenCV's model is ROS's
    ``plumb_bob`` for five coefficients, ``rational_polynomial`` for eight)."""
    model = mission.camera_model_for(k)
    i = model.intrinsics
    d = list(model.distortion)
    kind = "rational_polynomial" if len(d) > 5 else "plumb_bob"
    d = (d + [0.0] * (8 if kind == "rational_polynomial" else 5))[
        : 8 if kind == "rational_polynomial" else 5
    ]
    return CameraCalibration(
        timestamp=t,
        frame_id=CAMERA_FRAME,
        width=i.width,
        height=i.height,
        distortion_model=kind,
        D=d,
        K=[i.fx, 0.0, i.cx, 0.0, i.fy, i.cy, 0.0, 0.0, 1.0],
        R=[1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
        P=[i.fx, 0.0, i.cx, 0.0, 0.0, i.fy, i.cy, 0.0, 0.0, 0.0, 1.0, 0.0],
    )


def jpeg_image(jpeg: bytes, t: Timestamp) -> CompressedImage:
    return CompressedImage(timestamp=t, frame_id=CAMERA_FRAME, data=jpeg, format="jpeg")


LOG_LEVELS = {
    "debug": LogLevel.Debug,
    "info": LogLevel.Info,
    "warning": LogLevel.Warning,
    "error": LogLevel.Error,
}


def log_message(t: Timestamp, level: str, message: str, name: str = "rhtl") -> Log:
    return Log(timestamp=t, level=LOG_LEVELS[level], message=message, name=name, file="", line=0)
