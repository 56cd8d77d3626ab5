"""``rhtl vision calibrate``: learn the floor's and the projector colours' appearance.

    rhtl vision calibrate MISSION --frames DIR [--layout LAYOUT.toml] [-o colors.toml]
    rhtl vision calibrate MISSION --zenoh-connect tcp/HOST:7447 [--count 90] [--save DIR] ...

Frames of a known layout (``--layout``: a TOML ``[layout]`` table ``label = [[x, y], ...]``
like ``[static]``, free elsewhere; default: ``DIR/layout.toml`` if there, else the mission's
floor before it starts, i.e. the static requests and the dynamic ones without a trigger)
go through :class:`vision.calibration.ColorCalibrator`; the ``[colors]`` table goes to
``--output`` (or stdout) and a summary of every label to stderr. Name the file in the
mission (``colors = "colors.toml"``) and vision classifies with it.

* ``--frames DIR``: ``DIR/poses.csv`` with the header ``image,x,y,z,qw,qx,qy,qz`` (an image
  file in DIR, the body's ENU position in metres and FLU -> ENU attitude at exposure) and
  the images; the camera is the mission's ``[camera]`` (or the default) resized to each image.
* ``--zenoh-connect``: camera frames and motion-capture poses live (as ``rhtl vision``
  takes them), ``--count`` frames with a pose within ``--timeout-s`` wall seconds; ``--save
  DIR`` keeps them in the ``--frames`` format, layout included, for a later run.

Exit status 2 for bad input (one line), 1 when the frames cannot calibrate (the message
says which label or region lacks what).
"""

from __future__ import annotations

import argparse
import csv
import logging
import sys
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from rhtl import keys
from rhtl.cli_options import add_vehicle_option, int_in, positive_seconds
from rhtl.colors import hex_rgb
from rhtl.grid import Cell
from rhtl.messages import CameraFrame
from rhtl.mission import Mission, MissionError, load_mission, require_camera
from rhtl.mission_fields import FieldReader
from rhtl.mission_file import read_toml_file
from vision.errors import VisionError

log = logging.getLogger(__name__)

POSES_CSV = "poses.csv"
LAYOUT_TOML = "layout.toml"
HEADER = ["image", "x", "y", "z", "qw", "qx", "qy", "qz"]
MAX_POSE_WAIT_S = 1.0  # a frame waits this long (capture time) for a pose after its exposure
MAX_WAITING = 300


class UsageError(VisionError, ValueError):
    """Bad command-line input; ``str()`` is the one-line message."""


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # type: ignore[override]
        raise UsageError(f"{self.prog}: {message}")


@dataclass(frozen=True)
class PosedFrame:
    image_bgr: np.ndarray
    pos_enu_m: tuple[float, float, float]
    quat_enu_flu_wxyz: tuple[float, float, float, float]
    name: str = ""


def load_layout(path: Path, mission: Mission) -> dict[Cell, str]:
    """A ``[layout]`` table ``label = [[x, y], ...]``; raises :class:`MissionError`."""
    r = FieldReader(str(path))
    doc = read_toml_file(path, what="layout file")
    r.unknown_keys(doc, {"layout"}, "")
    table = r.table(doc, "layout", "[layout]")
    labels = set(mission.color_table)
    out: dict[Cell, str] = {}
    for key, value in table.items():
        path_key = f"[layout].{key}"
        if key not in labels:
            raise r.fail(
                path_key,
                f"not a label of {mission.source} (expected one of: {', '.join(mission.color_table)})",
            )
        for c in r.cells(value, path_key, mission.grid):
            if c in out:
                raise r.fail(path_key, f"cell {list(c)} already shows {out[c]!r}")
            out[c] = key
    return out


def write_layout(path: Path, layout: dict[Cell, str]) -> None:
    by: dict[str, list[list[int]]] = {}
    for cell, label in sorted(layout.items()):
        by.setdefault(label, []).append(list(cell))
    lines = ["[layout]"] + [f"{label} = {cells}" for label, cells in by.items()]
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")


def read_frames_dir(directory: Path) -> Iterator[PosedFrame]:
    """The frames of ``--frames DIR``; raises :class:`UsageError` naming the file and line."""
    import cv2

    index = directory / POSES_CSV
    if not index.is_file():
        raise UsageError(f"--frames {directory}: no {POSES_CSV} (header {','.join(HEADER)})")
    with index.open(newline="", encoding="utf-8") as f:
        rows = list(csv.reader(f))
    if not rows or [h.strip() for h in rows[0]] != HEADER:
        raise UsageError(f"{index}: line 1: expected the header {','.join(HEADER)}")
    for lineno, row in enumerate(rows[1:], start=2):
        if not row:
            continue
        if len(row) != len(HEADER):
            raise UsageError(
                f"{index}: line {lineno}: expected {len(HEADER)} fields, got {len(row)}"
            )
        try:
            vals = [float(v) for v in row[1:]]
        except ValueError:
            raise UsageError(
                f"{index}: line {lineno}: expected numbers after the image name"
            ) from None
        if not all(np.isfinite(vals)) or sum(q * q for q in vals[3:]) < 1e-12:
            raise UsageError(
                f"{index}: line {lineno}: expected finite numbers and a non-zero quaternion"
            )
        image_path = directory / row[0].strip()
        image = cv2.imread(str(image_path), cv2.IMREAD_COLOR) if image_path.is_file() else None
        if image is None:
            raise UsageError(f"{index}: line {lineno}: {image_path} is not a readable image")
        yield PosedFrame(
            image, (vals[0], vals[1], vals[2]), (vals[3], vals[4], vals[5], vals[6]), row[0].strip()
        )


def save_frames(directory: Path, frames: list[PosedFrame], layout: dict[Cell, str]) -> None:
    import cv2

    directory.mkdir(parents=True, exist_ok=True)
    with (directory / POSES_CSV).open("w", newline="", encoding="utf-8") as f:
        w = csv.writer(f)
        w.writerow(HEADER)
        for i, fr in enumerate(frames):
            name = f"frame_{i:05d}.png"
            cv2.imwrite(str(directory / name), fr.image_bgr)
            w.writerow([name, *(repr(float(v)) for v in (*fr.pos_enu_m, *fr.quat_enu_flu_wxyz))])
    write_layout(directory / LAYOUT_TOML, layout)


def capture_frames(
    session: Any, mission: Mission, vehicle: str, count: int, timeout_s: float
) -> list[tuple[PosedFrame, Any]]:
    """``count`` camera frames with the pose at their exposure, from zenoh; each with the
    frame's camera model. Unlike the vision process, which extrapolates a little to keep
    latency down, a frame waits for a capture after its exposure: the pose is always
    interpolated between two captures."""
    from rhtl.messages import MessageError, MocapPose
    from vision.pose_buffer import PoseBuffer

    poses = PoseBuffer()
    frames: list[CameraFrame] = []
    cond = threading.Condition()
    stats = {"frames": 0, "poses": 0, "bad": 0}

    def on_pose(sample: Any) -> None:
        try:
            if poses.add(MocapPose.from_bytes(sample.payload.to_bytes())):
                stats["poses"] += 1
        except MessageError:
            stats["bad"] += 1

    def on_frame(sample: Any) -> None:
        try:
            frame = CameraFrame.from_bytes(sample.payload.to_bytes())
        except MessageError:
            stats["bad"] += 1
            return
        with cond:
            stats["frames"] += 1
            frames.append(frame)
            cond.notify_all()

    subs = [
        session.declare_subscriber(keys.mocap_pose(vehicle), on_pose),
        session.declare_subscriber(keys.camera_frame(vehicle), on_frame),
    ]
    out: list[tuple[PosedFrame, Any]] = []
    waiting: list[CameraFrame] = []  # frames whose exposure no capture has passed yet
    deadline = time.monotonic() + timeout_s
    try:
        while len(out) < count:
            with cond:
                cond.wait_for(
                    lambda: frames, timeout=min(0.2, max(0.0, deadline - time.monotonic()))
                )
                waiting += frames
                frames.clear()
            latest = poses.latest()
            still: list[CameraFrame] = []
            for frame in waiting:
                if latest is None or latest.t_s < frame.t_s:
                    # calibration has time: wait for a capture after the exposure, so the pose
                    # is interpolated, never extrapolated (frames can overtake their poses)
                    if latest is None or frame.t_s - latest.t_s < MAX_POSE_WAIT_S:
                        still.append(frame)
                    continue
                pose = poses.pose_at(frame.t_s)
                if pose is None or pose.pos_enu_m[2] <= 0.05:
                    continue  # no pose at exposure (a gap), or the camera on the floor
                posed = PosedFrame(
                    np.array(frame.image_bgr),
                    pose.pos_enu_m,
                    pose.quat_enu_flu_wxyz,
                    f"seq {frame.seq}",
                )
                out.append((posed, mission.camera_model_for(frame.intrinsics)))
            waiting = still[-MAX_WAITING:]
            if time.monotonic() > deadline and len(out) < count:
                raise TimeoutError(
                    f"{len(out)} of {count} frames with a pose in {timeout_s:g} s ({stats['frames']} "
                    f"frames on {keys.camera_frame(vehicle)}, {stats['poses']} poses on "
                    f"{keys.mocap_pose(vehicle)}, {stats['bad']} undecodable): is the camera "
                    "publishing, the motion capture running and the vehicle above the floor?"
                )
    finally:
        for s in subs:
            s.undeclare()
    return out[:count]


def main(argv: list[str]) -> int:
    from vision.calibration import CalibrationError, ColorCalibrator, colors_toml, initial_layout

    p = _Parser(
        prog="rhtl vision calibrate",
        description="learn the floor's and the projector colours' appearance; write [colors]",
    )
    p.add_argument("mission", help="mission TOML (grid, colours, camera, projector regions)")
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument("--frames", type=Path, metavar="DIR", help=f"images + {POSES_CSV}")
    src.add_argument(
        "--zenoh-connect", action="append", metavar="LOCATOR", help="live frames and poses"
    )
    p.add_argument("--zenoh-listen", action="append", default=[], metavar="LOCATOR")
    p.add_argument(
        "--layout", type=Path, help="TOML [layout] label = [[x, y], ...] (free elsewhere)"
    )
    p.add_argument(
        "-o", "--output", type=Path, help="write the [colors] table here (default stdout)"
    )
    p.add_argument(
        "--count",
        type=int_in(1, 10**5, "a number of frames"),
        default=90,
        help="live: frames to take (default 90)",
    )
    p.add_argument(
        "--timeout-s", type=positive_seconds, default=60.0, help="live: wall seconds (default 60)"
    )
    p.add_argument(
        "--save", type=Path, metavar="DIR", help="live: keep the frames in --frames format"
    )
    add_vehicle_option(p)
    try:
        a = p.parse_args(argv)
        if a.count < 1 or not a.timeout_s > 0:
            raise UsageError("--count and --timeout-s: expected positive values")
        if a.save is not None and a.frames is not None:
            raise UsageError("--save is for live frames (--zenoh-connect)")
        if a.output is not None and not a.output.parent.is_dir():
            raise UsageError(f"--output {a.output}: no directory {a.output.parent}")
        keys.camera_frame(a.vehicle)
        mission = load_mission(a.mission)
        require_camera(mission)
        layout_file = a.layout
        if layout_file is None and a.frames is not None and (a.frames / LAYOUT_TOML).is_file():
            layout_file = a.frames / LAYOUT_TOML
        layout = load_layout(layout_file, mission) if layout_file else initial_layout(mission)
        calibrator = ColorCalibrator(mission, layout)
        if a.frames is not None:
            if not a.frames.is_dir():
                raise UsageError(f"--frames {a.frames}: not a directory")
            origin = str(a.frames)
            for fr in read_frames_dir(a.frames):
                h, w = fr.image_bgr.shape[:2]
                calibrator.add_frame(
                    fr.image_bgr, mission.camera_model(w, h), fr.pos_enu_m, fr.quat_enu_flu_wxyz
                )
        else:
            from rhtl.zenoh_config import open_session

            origin = "live: " + ", ".join(a.zenoh_connect)
            session = open_session(listen=a.zenoh_listen, connect=a.zenoh_connect)
            try:
                captured = capture_frames(session, mission, a.vehicle, a.count, a.timeout_s)
            finally:
                session.close()
            for fr, model in captured:
                calibrator.add_frame(fr.image_bgr, model, fr.pos_enu_m, fr.quat_enu_flu_wxyz)
            if a.save is not None:
                save_frames(a.save, [fr for fr, _ in captured], layout)
        cal = calibrator.fit()
    except (UsageError, MissionError, ValueError) as exc:
        if isinstance(exc, CalibrationError):
            print(f"rhtl vision calibrate: {exc}", file=sys.stderr)
            return 1
        print(f"rhtl vision calibrate: {exc}", file=sys.stderr)
        return 2
    except TimeoutError as exc:
        print(f"rhtl vision calibrate: {exc}", file=sys.stderr)
        return 1
    text = colors_toml(cal, mission, origin)
    if a.output is not None:
        a.output.write_text(text, encoding="utf-8")
    else:
        sys.stdout.write(text)
    for f in cal.fits:
        where = "" if f.estimated_from is None else f" (estimated from {f.estimated_from})"
        print(
            f"{f.region:>22}  {f.label:<12} seen {hex_rgb(f.seen_rgb)}  spread {f.spread:.3f}  "
            f"tolerance {f.tolerance:.3f}  {f.samples} px / {f.views} views{where}",
            file=sys.stderr,
        )
    for w in cal.warnings:
        print(f"rhtl vision calibrate: warning: {w}", file=sys.stderr)
    return 0
