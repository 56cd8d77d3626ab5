"""``rhtl camera``: publish a real downward camera on zenoh, as the SITL publishes its own.

On a real flight the vision process needs :class:`rhtl.messages.CameraFrame` messages on
:func:`rhtl.keys.camera_frame` with the camera's intrinsics; this process reads any source
OpenCV can open (a device index such as ``0``, ``/dev/video0``, a video file, an RTSP URL
or a GStreamer pipeline), optionally resizes, and publishes at most ``--rate`` frames a
second.

Design decisions:

* Frames are stamped with UTC epoch seconds (:class:`rhtl.clock.EpochClock`) when they are
  read, the same base as ``rhtl mocap-bridge``'s poses, so the vision process interpolates
  the motion-capture pose to the exposure time across processes and machines. Run both on
  machines synchronised by NTP/PTP.
* Intrinsics are required (``fx,fy,cx,cy`` for the published size): a guess would make the
  cell projection, and so every label, wrong. Calibrate with OpenCV and undistort upstream;
  the classifier assumes a pinhole camera mounted as :data:`rhtl.frames.R_FLU_FROM_CAM`.
* The publisher drops stale frames (zenoh ``CongestionControl.DROP``) rather than queueing.
"""

from __future__ import annotations

import argparse
import logging
import signal
import sys
import threading
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np

from rhtl import keys
from rhtl.clock import Clock, EpochClock
from rhtl.messages import CameraFrame, CameraIntrinsics

log = logging.getLogger(__name__)


class CameraError(RuntimeError):
    """The camera source cannot be opened or stopped delivering frames."""


@dataclass(frozen=True)
class CameraSettings:
    source: str
    intrinsics: tuple[float, float, float, float]  # fx, fy, cx, cy in pixels of the published size
    size: tuple[int, int] | None = None  # (width, height) to resize to; None: as captured
    rate_hz: float = 30.0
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


def open_capture(source: str) -> Any:
    """An opened ``cv2.VideoCapture`` for a device index, path, URL or pipeline."""
    cap = cv2.VideoCapture(int(source)) if source.isdigit() else cv2.VideoCapture(source)
    if not cap.isOpened():
        raise CameraError(f"cannot open camera source {source!r}")
    return cap


def frame_message(
    image_bgr: np.ndarray, t_s: float, seq: int, settings: CameraSettings
) -> CameraFrame:
    """The wire message of one captured image (resized to ``settings.size`` if given)."""
    if image_bgr.ndim != 3 or image_bgr.shape[2] != 3:
        raise CameraError(
            f"camera delivered an image of shape {image_bgr.shape}, expected (h, w, 3)"
        )
    if settings.size is not None and (image_bgr.shape[1], image_bgr.shape[0]) != settings.size:
        image_bgr = cv2.resize(image_bgr, settings.size, interpolation=cv2.INTER_AREA)
    h, w = image_bgr.shape[:2]
    fx, fy, cx, cy = settings.intrinsics
    return CameraFrame(
        t_s=t_s, seq=seq, intrinsics=CameraIntrinsics(w, h, fx, fy, cx, cy), image_bgr=image_bgr
    )


def publish_frames(
    session: Any, capture: Any, settings: CameraSettings, clock: Clock, stop: threading.Event
) -> int:
    """Read and publish until ``stop``, the end of the source or ``max_frames``; returns the
    number of frames published."""
    import zenoh

    pub = session.declare_publisher(
        keys.camera_frame(settings.vehicle), congestion_control=zenoh.CongestionControl.DROP
    )
    period = 1.0 / settings.rate_hz
    next_t = clock.now_s()
    seq = 0
    try:
        while not stop.is_set() and (settings.max_frames is None or seq < settings.max_frames):
            ok, image = capture.read()
            if not ok:
                log.info("camera source ended after %d frames", seq)
                break
            t = clock.now_s()
            if t < next_t:
                continue  # faster than --rate: drop this frame
            next_t = max(next_t + period, t)
            pub.put(frame_message(image, t, seq, settings).to_bytes())
            seq += 1
    finally:
        pub.undeclare()
    return seq


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="rhtl camera", description="Publish a real downward camera on zenoh."
    )
    p.add_argument(
        "--source",
        default="0",
        help="device index, /dev/videoN, video file, URL or GStreamer pipeline",
    )
    p.add_argument(
        "--intrinsics", required=True, help="fx,fy,cx,cy in pixels of the published image"
    )
    p.add_argument("--size", help="resize to WIDTHxHEIGHT before publishing (e.g. 320x240)")
    p.add_argument("--rate", type=float, default=30.0, help="at most this many frames a second")
    p.add_argument("--vehicle", default=keys.DEFAULT_VEHICLE)
    p.add_argument("--frames", type=int, help="stop after this many frames")
    p.add_argument("--zenoh-listen", action="append", default=[])
    p.add_argument("--zenoh-connect", action="append", default=[])
    return p


def main(argv: Sequence[str]) -> int:
    args = _parser().parse_args(list(argv))
    try:
        if args.rate <= 0:
            raise ValueError(f"--rate {args.rate}: expected a positive rate")
        if args.frames is not None and args.frames < 1:
            raise ValueError(f"--frames {args.frames}: expected at least 1")
        settings = CameraSettings(
            source=args.source,
            intrinsics=parse_intrinsics(args.intrinsics),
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
    from rhtl.zenoh_config import open_session

    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    session = open_session(listen=args.zenoh_listen, connect=args.zenoh_connect)
    try:
        print(
            f"rhtl camera: {settings.source} -> {keys.camera_frame(settings.vehicle)}", flush=True
        )
        n = publish_frames(session, capture, settings, EpochClock(), stop)
    except CameraError as exc:
        print(f"rhtl camera: {exc}", file=sys.stderr)
        return 1
    finally:
        capture.release()
        session.close()
    log.info("published %d frames", n)
    return 0
