"""``rhtl camera``: a real OpenCV source (a video file written here) published on real zenoh
sessions as CameraFrame messages with the given intrinsics; bad input is one line."""

from __future__ import annotations

import itertools
import subprocess
import sys
import threading
from pathlib import Path

import cv2
import numpy as np
import pytest

from rhtl import keys
from rhtl.clock import EpochClock
from rhtl.messages import CameraFrame
from rhtl.processes import free_tcp_port
from rhtl.zenoh_config import open_session
from vision.camera_publisher import CameraSettings, open_capture, publish_frames


def rhtl_camera(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "rhtl.cli", "camera", *args],
        capture_output=True,
        text=True,
        timeout=60,
    )


def write_video(path: Path, n: int, size: tuple[int, int] = (64, 48)) -> list[np.ndarray]:
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 30.0, size)
    assert writer.isOpened()
    images = []
    for i in range(n):
        img = np.zeros((size[1], size[0], 3), np.uint8)
        img[:, :, i % 3] = 200  # blue, green, red frames in turn
        writer.write(img)
        images.append(img)
    writer.release()
    return images


def test_frames_are_published_with_intrinsics_resized_and_epoch_stamped(tmp_path: Path) -> None:
    video = tmp_path / "floor.avi"
    write_video(video, 12)
    port = free_tcp_port()
    pub_session = open_session(listen=[f"tcp/127.0.0.1:{port}"])
    sub_session = open_session(connect=[f"tcp/127.0.0.1:{port}"])
    got: list[CameraFrame] = []
    done = threading.Event()

    def on_frame(sample) -> None:
        got.append(CameraFrame.from_bytes(sample.payload.to_bytes()))
        if len(got) >= 6:
            done.set()

    sub = sub_session.declare_subscriber(keys.camera_frame("testcam"), on_frame)
    try:
        settings = CameraSettings(
            source=str(video),
            intrinsics=(40.0, 40.0, 16.0, 12.0),
            size=(32, 24),
            rate_hz=1000.0,
            vehicle="testcam",
        )
        stop = threading.Event()
        # publish the file repeatedly until the subscriber has seen six frames (connection is asynchronous)
        for _ in range(50):
            capture = open_capture(settings.source)
            try:
                publish_frames(pub_session, capture, settings, EpochClock(), stop)
            finally:
                capture.release()
            if done.wait(0.1):
                break
        assert done.is_set(), f"only {len(got)} frames arrived"
        f = got[0]
        assert f.image_bgr.shape == (24, 32, 3)
        assert (f.intrinsics.fx, f.intrinsics.cx, f.intrinsics.width, f.intrinsics.height) == (
            40.0,
            16.0,
            32,
            24,
        )
        assert abs(f.t_s - EpochClock().now_s()) < 60.0  # UTC epoch seconds
        assert all(b.t_s >= a.t_s for a, b in itertools.pairwise(got))
        # the colours survive the codec: one dominant channel per frame
        dominant = [int(np.argmax(g.image_bgr.reshape(-1, 3).mean(axis=0))) for g in got]
        assert set(dominant) <= {0, 1, 2} and len(set(dominant)) >= 2
    finally:
        sub.undeclare()
        sub_session.close()
        pub_session.close()


@pytest.mark.parametrize(
    "args, status, needle",
    [
        (["--intrinsics", "1,2,3"], 2, "fx,fy,cx,cy"),
        (["--intrinsics", "100,100,160,120", "--size", "big"], 2, "WIDTHxHEIGHT"),
        (["--intrinsics", "100,100,160,120", "--rate", "0"], 2, "--rate"),
        (
            ["--intrinsics", "100,100,160,120", "--source", "/nonexistent/video.avi"],
            1,
            "cannot open camera source",
        ),
    ],
)
def test_bad_input_is_one_line(args: list[str], status: int, needle: str) -> None:
    proc = rhtl_camera(*args)
    assert proc.returncode == status, proc.stderr
    assert needle in proc.stderr and "Traceback" not in proc.stderr
    assert len([ln for ln in proc.stderr.splitlines() if ln.startswith("rhtl camera:")]) == 1


def test_a_video_file_is_published_at_its_own_frame_rate(tmp_path: Path) -> None:
    """60 frames of a 30 fps file: 60 published over 2 s (not the couple that a file read
    at disk speed leaves after the rate limit)."""
    video = tmp_path / "floor.avi"
    write_video(video, 60)
    port = free_tcp_port()
    session = open_session(listen=[f"tcp/127.0.0.1:{port}"])
    got: list[CameraFrame] = []
    sub = session.declare_subscriber(
        keys.camera_frame(), lambda s: got.append(CameraFrame.from_bytes(s.payload.to_bytes()))
    )
    try:
        proc = rhtl_camera(
            "--source",
            str(video),
            "--intrinsics",
            "40,40,31.5,23.5",
            "--zenoh-connect",
            f"tcp/127.0.0.1:{port}",
        )
    finally:
        sub.undeclare()
        session.close()
    assert proc.returncode == 0, proc.stderr
    assert "published 60 frames in" in proc.stdout
    wall = float(proc.stdout.split(" in ")[1].split(" s")[0])
    assert 1.8 <= wall <= 4.0, proc.stdout
    assert len(got) >= 50  # the first few may go out before the zenoh link is up
    gaps = np.diff([f.t_s for f in got])
    assert float(np.median(gaps)) == pytest.approx(1 / 30, abs=0.006)


def test_a_calibration_file_gives_the_published_intrinsics(tmp_path: Path) -> None:
    from rhtl.camera_model import CameraModel
    from rhtl.messages import CameraIntrinsics
    from vision.camera_publisher import CameraError, frame_message

    model = CameraModel(
        CameraIntrinsics(640, 480, 500.0, 502.0, 319.5, 239.5), (-0.2, 0.03, 0, 0, 0)
    )
    s = CameraSettings(source="x", intrinsics=model, size=(320, 240))
    f = frame_message(np.zeros((480, 640, 3), np.uint8), 1.0, 0, s)
    k = f.intrinsics
    assert (k.width, k.height, k.fx, k.fy, k.cx, k.cy) == (320, 240, 250.0, 251.0, 159.5, 119.5)
    with pytest.raises(CameraError, match="another aspect ratio"):
        frame_message(np.zeros((720, 1280, 3), np.uint8), 1.0, 0, s)


def test_gstreamer_pipelines_are_refused_without_gstreamer() -> None:
    from vision.camera_publisher import CameraSourceError, check_source, gstreamer_available

    assert gstreamer_available("  Video I/O:\n    GStreamer:                   YES (1.22.0)\n")
    assert not gstreamer_available("  Video I/O:\n    GStreamer:                   NO\n")
    with pytest.raises(CameraSourceError, match="built without GStreamer"):
        check_source("videotestsrc ! appsink", "GStreamer: NO")
    check_source("videotestsrc ! appsink", "    GStreamer:   YES (1.22.0)")
    if gstreamer_available():
        pytest.skip("this OpenCV has GStreamer: the refusal below does not apply")
    proc = rhtl_camera(
        "--source",
        "videotestsrc ! appsink",
        "--intrinsics",
        "100,100,160,120",
    )
    assert proc.returncode == 2
    assert len(proc.stderr.splitlines()) == 1 and "without GStreamer" in proc.stderr


def test_rhtl_run_refuses_a_pipeline_without_gstreamer_at_the_door(tmp_path: Path) -> None:
    from vision.camera_publisher import gstreamer_available

    if gstreamer_available():
        pytest.skip("this OpenCV has GStreamer")
    from ground_station.run_args import UsageError, parse_args

    mission = tmp_path / "m.toml"
    mission.write_text("")
    with pytest.raises(UsageError, match="--camera 'v4l2src ! appsink' is a GStreamer pipeline"):
        parse_args(
            [
                str(mission),
                "--autopilot",
                "udpin://127.0.0.1:14540",
                "--mocap",
                "zenoh",
                "--camera",
                "v4l2src ! appsink",
                "--camera-intrinsics",
                "100,100,160,120",
            ]
        )
