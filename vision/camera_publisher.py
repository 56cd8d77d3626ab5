"""``rhtl camera``: publish a real downward camera on zenoh, as the SITL publishes its own.

On a real flight the vision process needs :class:`rhtl.messages.CameraFrame` messages on
:func:`rhtl.keys.camera_frame` with the camera's intrinsics; this process reads any source
OpenCV can open (a device index such as ``0``, ``/dev/video0``, a video file, an RTSP URL,
or a GStreamer pipeline when OpenCV was built with GStreamer), optionally resizes, and
publishes at most ``--rate`` frames a second (default: as the source delivers them).

Design decisions:

* Frames are stamped with UTC epoch seconds (:class:`rhtl.clock.EpochClock`) when they are
  read, the same base as ``rhtl mocap-bridge``'s poses, so the vision process interpolates
  the motion-capture pose to the exposure time across processes and machines. Run both on
  machines synchronised by NTP/PTP.
* Intrinsics are required: ``--calibration FILE`` (an OpenCV/ROS calibration file, or a
  mission whose ``[camera]`` has one), resized to the published size, or ``--intrinsics
  fx,fy,cx,cy`` for the published size. A guess would make the cell projection, and so every
  label, wrong. The frames carry the pinhole intrinsics; the lens distortion and the mount
  come from the mission's ``[camera]`` in the vision process, which projects through them.
  A source whose image has another aspect ratio than the calibration is refused.
* **Video files are paced at their own frame rate** (``CAP_PROP_FPS``; ``--rate`` if the
  file does not say): a file is read as fast as the disk allows, so without pacing 60
  frames would go out in a few milliseconds and all but a couple be dropped by ``--rate``.
  A live source paces itself (``read`` blocks until the next exposure).
* **GStreamer.** The ``opencv-python-headless`` wheel from PyPI is built without GStreamer.
  A source that looks like a pipeline (it contains ``!``) is opened with
  ``cv2.CAP_GSTREAMER`` when ``cv2.getBuildInformation()`` reports GStreamer, and refused
  with a message saying how to get it otherwise (an OpenCV built with ``-DWITH_GSTREAMER=ON``,
  e.g. the distribution's ``python3-opencv`` in a venv made with
  ``--system-site-packages`` and without the PyPI wheel).
* The publisher drops stale frames (zenoh ``CongestionControl.DROP``) rather than queueing.
"""

from __future__ import annotations

import argparse
import logging
import math
import re
import signal
import sys
import threading
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from rhtl import keys
from rhtl.camera_model import CameraModel
from rhtl.cli_options import add_vehicle_option, add_zenoh_options, int_in, rate_hz
from rhtl.cli_usage import OneLineParser
from rhtl.clock import Clock, EpochClock
from rhtl.messages import CameraFrame, CameraIntrinsics
from vision.errors import VisionError

log = logging.getLogger(__name__)


class CameraError(VisionError, RuntimeError):
    """The camera source cannot be opened or stopped delivering frames."""


class CameraSourceError(VisionError, ValueError):
    """A source this OpenCV cannot open at all (bad input: exit status 2)."""


@dataclass(frozen=True)
class CameraSettings:
    source: str
    # fx, fy, cx, cy in pixels of the published size, or a calibrated model (any size)
    intrinsics: tuple[float, float, float, float] | CameraModel
    size: tuple[int, int] | None = None  # (width, height) to resize to; None: as captured
    rate_hz: float | None = None  # at most this many frames a second; None: as delivered
    vehicle: str = keys.DEFAULT_VEHICLE
    max_frames: int | None = None


def parse_intrinsics(text: str) -> tuple[float, float, float, float]:
    try:
        fx, fy, cx, cy = (float(v) for v in text.split(","))
    except ValueError:
        raise ValueError(f"--intrinsics {text!r}: expected fx,fy,cx,cy in pixels") from None
    if fx <= 0 or fy <= 0:
        raise ValueError(f"--intrinsics {text!r}: focal lengths must be positive")
    return (fx, fy, cx, cy)


def parse_size(text: str) -> tuple[int, int]:
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise ValueError(f"--size {text!r}: expected WIDTHxHEIGHT, e.g. 320x240") from None
    if w < 8 or h < 8:
        raise ValueError(f"--size {text!r}: expected at least 8x8 pixels")
    return (w, h)


def is_gstreamer_pipeline(source: str) -> bool:
    return "!" in source


def gstreamer_available(build_information: str | None = None) -> bool:
    """Whether this OpenCV was built with GStreamer (``cv2.getBuildInformation()``)."""
    info = cv2.getBuildInformation() if build_information is None else build_information
    return re.search(r"^\s*GStreamer:\s*YES", info, re.MULTILINE) is not None


def check_source(source: str, build_information: str | None = None) -> None:
    """Refuse a source this OpenCV cannot open whatever the hardware (raises
    :class:`CameraSourceError`)."""
    if is_gstreamer_pipeline(source) and not gstreamer_available(build_information):
        raise CameraSourceError(
            f"--source {source!r} is a GStreamer pipeline, but this OpenCV ({cv2.__version__}) "
            "was built without GStreamer (the PyPI wheel never has it): use an OpenCV built with "
            "GStreamer (e.g. the distribution's python3-opencv in a venv created with "
            "--system-site-packages, without opencv-python-headless), or give a device, file or URL"
        )


def is_file_source(source: str) -> bool:
    """A video file (read as fast as the disk allows, so it must be paced)."""
    return not source.isdigit() and Path(source).is_file()


def open_capture(source: str) -> Any:
    """An opened ``cv2.VideoCapture`` for a device index, path, URL or pipeline."""
    check_source(source)
    if source.isdigit():
        cap = cv2.VideoCapture(int(source))
    elif is_gstreamer_pipeline(source):
        cap = cv2.VideoCapture(source, cv2.CAP_GSTREAMER)
    else:
        cap = cv2.VideoCapture(source)
    if not cap.isOpened():
        raise CameraError(f"cannot open camera source {source!r}")
    return cap


def file_rate_hz(capture: Any) -> float | None:
    """A video file's own frame rate, or None when it does not say."""
    fps = float(capture.get(cv2.CAP_PROP_FPS))
    return fps if math.isfinite(fps) and 0.1 <= fps <= 1000.0 else None


def published_intrinsics(
    settings: CameraSettings, captured: tuple[int, int], published: tuple[int, int]
) -> CameraIntrinsics:
    """The intrinsics of a published image of size ``published`` read at ``captured``."""
    w, h = published
    if isinstance(settings.intrinsics, CameraModel):
        model = settings.intrinsics
        cw, ch = captured
        if abs(cw * model.height - ch * model.width) > max(cw, ch):  # another aspect ratio
            raise CameraError(
                f"the source delivers {cw}x{ch} images, but {model.source} is calibrated for "
                f"{model.width}x{model.height} (another aspect ratio: another sensor mode); "
                "calibrate at this resolution"
            )
        return model.resized(w, h).intrinsics
    fx, fy, cx, cy = settings.intrinsics
    return CameraIntrinsics(w, h, fx, fy, cx, cy)


def frame_message(
    image_bgr: np.ndarray, t_s: float, seq: int, settings: CameraSettings
) -> CameraFrame:
    """The wire message of one captured image (resized to ``settings.size`` if given)."""
    if image_bgr.ndim != 3 or image_bgr.shape[2] != 3:
        raise CameraError(
            f"camera delivered an image of shape {image_bgr.shape}, expected (h, w, 3)"
        )
    captured = (image_bgr.shape[1], image_bgr.shape[0])
    if settings.size is not None and captured != settings.size:
        image_bgr = cv2.resize(image_bgr, settings.size, interpolation=cv2.INTER_AREA)
    h, w = image_bgr.shape[:2]
    k = published_intrinsics(settings, captured, (w, h))
    return CameraFrame(t_s=t_s, seq=seq, intrinsics=k, image_bgr=image_bgr)


def publish_frames(
    session: Any,
    capture: Any,
    settings: CameraSettings,
    clock: Clock,
    stop: threading.Event,
    file_rate: float | None = None,
) -> int:
    """Read and publish until ``stop``, the end of the source or ``max_frames``; returns the
    number of frames published. ``file_rate`` (frames a second) paces a video file: frame i
    is read no earlier than i / file_rate after the first."""
    import zenoh

    pub = session.declare_publisher(
        keys.camera_frame(settings.vehicle), congestion_control=zenoh.CongestionControl.DROP
    )
    period = 1.0 / settings.rate_hz if settings.rate_hz else 0.0
    t0 = next_t = clock.now_s()
    seq = read = 0
    try:
        while not stop.is_set() and (settings.max_frames is None or seq < settings.max_frames):
            if file_rate is not None:
                clock.sleep_until(t0 + read / file_rate)
            ok, image = capture.read()
            read += 1
            if not ok:
                log.info("camera source ended after %d frames", seq)
                break
            t = clock.now_s()
            if t < next_t - 1e-6:
                continue  # faster than --rate: drop this frame
            next_t = max(next_t + period, t)
            pub.put(frame_message(image, t, seq, settings).to_bytes())
            seq += 1
    finally:
        pub.undeclare()
    return seq


def load_calibration(text: str) -> CameraModel:
    """``--calibration``: an OpenCV/ROS calibration file, or a mission TOML whose ``[camera]``
    has intrinsics. Raises ValueError naming the file."""
    path = Path(text)
    if path.suffix == ".toml":
        from rhtl.mission import load_mission

        mission = load_mission(path)
        if mission.camera.model is None:
            raise ValueError(f"--calibration {text}: the mission's [camera] gives no intrinsics")
        return mission.camera.model
    from rhtl.camera_file import read_calibration_file

    return read_calibration_file(path)


def _parser() -> argparse.ArgumentParser:
    p = OneLineParser(prog="rhtl camera", description="Publish a real downward camera on zenoh.")
    p.add_argument(
        "--source",
        default="0",
        help="device index, /dev/videoN, video file (paced at its frame rate), URL, or a "
        "GStreamer pipeline if this OpenCV has GStreamer (the PyPI wheel does not)",
    )
    k = p.add_mutually_exclusive_group(required=True)
    k.add_argument("--intrinsics", help="fx,fy,cx,cy in pixels of the published image")
    k.add_argument(
        "--calibration",
        metavar="FILE",
        help="OpenCV/ROS calibration YAML/XML, or a mission TOML with [camera] intrinsics "
        "(resized to the published size)",
    )
    p.add_argument("--size", help="resize to WIDTHxHEIGHT before publishing (e.g. 320x240)")
    p.add_argument(
        "--rate",
        type=rate_hz,
        help="at most this many frames a second (default: as the source delivers them)",
    )
    add_vehicle_option(p)
    p.add_argument(
        "--frames", type=int_in(1, 10**9, "a number of frames"), help="stop after this many frames"
    )
    add_zenoh_options(p)
    return p


def main(argv: Sequence[str]) -> int:
    args = _parser().parse_args(list(argv))
    try:
        if args.rate is not None and not args.rate > 0:
            raise ValueError(f"--rate {args.rate}: expected a positive rate")
        if args.frames is not None and args.frames < 1:
            raise ValueError(f"--frames {args.frames}: expected at least 1")
        check_source(args.source)
        settings = CameraSettings(
            source=args.source,
            intrinsics=(
                parse_intrinsics(args.intrinsics)
                if args.intrinsics
                else load_calibration(args.calibration)
            ),
            size=parse_size(args.size) if args.size else None,
            rate_hz=args.rate,
            vehicle=args.vehicle,
            max_frames=args.frames,
        )
        keys.camera_frame(settings.vehicle)
        from rhtl.zenoh_config import make_config

        make_config(listen=args.zenoh_listen, connect=args.zenoh_connect)
    except ValueError as exc:
        print(f"rhtl camera: {exc}", file=sys.stderr)
        return 2
    try:
        capture = open_capture(settings.source)
    except CameraError as exc:
        print(f"rhtl camera: {exc}", file=sys.stderr)
        return 1
    file_rate = None
    if is_file_source(settings.source):
        file_rate = file_rate_hz(capture) or settings.rate_hz or 30.0
    from rhtl.zenoh_config import open_session

    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    session = open_session(listen=args.zenoh_listen, connect=args.zenoh_connect)
    try:
        print(
            f"rhtl camera: {settings.source} -> {keys.camera_frame(settings.vehicle)}", flush=True
        )
        wall0 = time.monotonic()
        n = publish_frames(session, capture, settings, EpochClock(), stop, file_rate)
    except CameraError as exc:
        print(f"rhtl camera: {exc}", file=sys.stderr)
        return 1
    finally:
        capture.release()
        session.close()
    wall = time.monotonic() - wall0
    print(
        f"rhtl camera: published {n} frames in {wall:.1f} s ({n / max(wall, 1e-9):.1f}/s)",
        flush=True,
    )
    return 0
