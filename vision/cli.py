"""``rhtl vision``: the vision process, or one image classified for calibration.

* ``rhtl vision MISSION.toml --zenoh-connect tcp/127.0.0.1:7447 [--vehicle quad]`` runs
  :class:`vision.process.VisionProcess` until SIGINT/SIGTERM, printing one ``ready`` line.
* ``rhtl vision classify IMAGE.png --mission M.toml --pose "x,y,z,qw,qx,qy,qz"
  [--intrinsics fx,fy,cx,cy]`` prints ``{"cells": [{"cell": [x, y], "label": ...,
  "confidence": ...}], "vehicle_cell": [x, y] | null}``.
* ``rhtl vision calibrate MISSION --frames DIR | --zenoh-connect ...`` learns the colours'
  appearance and writes a ``[colors]`` table (:mod:`vision.calibrate_cli`). The camera is the mission's
  ``[camera]`` (resized to the image); without one, ``--intrinsics`` or else the default
  camera for the image size (:func:`rhtl.camera_model.default_intrinsics`).

Bad input (mission, image, pose, intrinsics, colour table) is one line on stderr and exit
status 2.
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import signal
import sys
import threading
from pathlib import Path

from rhtl import keys
from rhtl.cli_options import add_vehicle_option, add_zenoh_options, int_in
from rhtl.fleet import load_vehicle_mission
from rhtl.messages import CameraIntrinsics
from rhtl.mission import Mission, MissionError, require_camera
from vision.errors import VisionError

log = logging.getLogger(__name__)


class UsageError(VisionError, ValueError):
    """Bad command-line input; ``str()`` is the one-line message."""


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # type: ignore[override]
        raise UsageError(f"{message} ({self.prog} --help for usage)")


def _floats(text: str, n: int, option: str, what: str) -> tuple[float, ...]:
    parts = text.split(",")
    try:
        vals = tuple(float(p) for p in parts)
    except ValueError:
        vals = ()
    if len(vals) != n or not all(math.isfinite(v) for v in vals):
        raise UsageError(f"{option} {text!r}: expected {n} comma-separated numbers {what}")
    return vals


def _load(path: str, vehicle: str | None = None) -> Mission:
    """The mission, or for a fleet file (``[[vehicles]]``) the mission of ``vehicle``
    (its window, altitude and camera)."""
    mission = load_vehicle_mission(path, vehicle or "")
    require_camera(mission)  # clashing colours: refuse up front
    return mission


def classify_main(argv: list[str]) -> int:
    import cv2

    from vision.classifier import CellClassifier
    from vision.color_table import ColorTable

    p = _Parser(prog="rhtl vision classify", description="classify the grid cells in one image")
    p.add_argument("image", help="BGR/RGB image file (PNG, JPEG)")
    p.add_argument("--mission", required=True, help="mission TOML (grid, colours)")
    p.add_argument(
        "--pose",
        required=True,
        help="camera-carrying body pose: x,y,z,qw,qx,qy,qz (ENU m, FLU->ENU)",
    )
    p.add_argument(
        "--intrinsics",
        help="fx,fy,cx,cy in pixels, for a mission without [camera] intrinsics "
        "(default: the default camera's for the image size)",
    )
    a = p.parse_args(argv)
    pose = _floats(a.pose, 7, "--pose", "x,y,z,qw,qx,qy,qz")
    if pose[2] <= 0:
        raise UsageError(
            f"--pose {a.pose!r}: z = {pose[2]} m; the camera must be above the floor (z > 0)"
        )
    if sum(q * q for q in pose[3:]) < 1e-12:
        raise UsageError(f"--pose {a.pose!r}: the quaternion (qw,qx,qy,qz) is zero")
    mission = _load(a.mission)
    image = cv2.imread(a.image, cv2.IMREAD_COLOR) if Path(a.image).is_file() else None
    if image is None:
        raise UsageError(f"{a.image}: not a readable image file")
    h, w = image.shape[:2]
    if a.intrinsics:
        if mission.camera.model is not None:
            raise UsageError(
                f"--intrinsics: the mission's [camera] already gives the intrinsics "
                f"({mission.camera.model.source})"
            )
        fx, fy, cx, cy = _floats(a.intrinsics, 4, "--intrinsics", "fx,fy,cx,cy")
        if fx <= 0 or fy <= 0:
            raise UsageError(f"--intrinsics {a.intrinsics!r}: fx and fy must be positive")
        camera = mission.camera_model_for(CameraIntrinsics(w, h, fx, fy, cx, cy))
    else:
        camera = mission.camera_model(w, h)
    clf = CellClassifier(mission.grid, ColorTable.from_mission(mission), mount=mission.camera.mount)
    cells = clf.classify(image, camera, pose[:3], pose[3:])
    if not cells:
        x0, y0, x1, y1 = mission.grid.extent_enu_m()
        raise UsageError(
            f"--pose {a.pose!r}: no grid cell is fully in view from there "
            f"(the grid spans x {x0:g}..{x1:g} m, y {y0:g}..{y1:g} m)"
        )
    vc = mission.grid.cell_at_enu_m(pose[0], pose[1])
    doc = {
        "cells": [
            {"cell": list(c.cell), "label": c.label, "confidence": round(c.confidence, 4)}
            for c in cells
        ],
        "vehicle_cell": list(vc) if vc is not None else None,
    }
    print(json.dumps(doc))
    return 0


def process_main(argv: list[str]) -> int:
    from rhtl.zenoh_config import open_session
    from vision.process import VisionProcess, VisionSettings

    p = _Parser(
        prog="rhtl vision",
        description="vision process: classify camera frames, publish observations on zenoh",
        epilog="rhtl vision classify IMAGE --mission M --pose ... : classify one image; "
        "rhtl vision calibrate M (--frames DIR | --zenoh-connect EP): learn the colours",
    )
    p.add_argument("mission", help="mission TOML (grid, sensing window, colours)")
    add_zenoh_options(
        p,
        listen_help="default tcp/127.0.0.1:0: an ephemeral port, so that peers which only "
        "connect (to the SITL) learn it by gossip and reach us; two connect-only peers never meet",
    )
    add_vehicle_option(p)
    p.add_argument(
        "--fusion-frames",
        type=int_in(1, 100, "a number of frames"),
        default=3,
        help="temporal vote window (frames)",
    )
    p.add_argument(
        "--lockstep",
        action="store_true",
        help="rhtl sitl --lockstep: classify each frame with exactly the poses published up "
        "to it (the SITL's step messages name them)",
    )
    a = p.parse_args(argv)
    if a.fusion_frames < 1:
        raise UsageError(f"--fusion-frames {a.fusion_frames}: expected >= 1")
    try:
        keys.vision_observation(a.vehicle)
    except ValueError as exc:
        raise UsageError(f"--vehicle: {exc}") from None
    if not a.zenoh_connect and not a.zenoh_listen:
        a.zenoh_connect = ["tcp/127.0.0.1:7447"]
    if not a.zenoh_listen:
        a.zenoh_listen = ["tcp/127.0.0.1:0"]
    mission = _load(a.mission, a.vehicle)
    settings = VisionSettings(vehicle=a.vehicle, fusion_window=a.fusion_frames, lockstep=a.lockstep)
    try:
        session = open_session(listen=a.zenoh_listen, connect=a.zenoh_connect)
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    proc = VisionProcess(session, mission, settings)
    print(
        f"rhtl vision: ready; frames {keys.camera_frame(a.vehicle)} + poses "
        f"{keys.mocap_pose(a.vehicle)} -> {keys.vision_observation(a.vehicle)}",
        flush=True,
    )
    try:
        stop.wait()
    finally:
        proc.close()
        session.close()
        log.info("vision stats: %s", proc.stats)
    return 0


def main(argv: list[str]) -> int:
    from vision.color_table import ColorTableError
    from vision.projection import VisionError

    try:
        if argv and argv[0] == "classify":
            return classify_main(argv[1:])
        if argv and argv[0] == "calibrate":
            from vision.calibrate_cli import main as calibrate_main

            return calibrate_main(argv[1:])
        return process_main(argv)
    except (UsageError, MissionError, ColorTableError, VisionError) as exc:
        print(f"rhtl vision: {exc}", file=sys.stderr)
        return 2
