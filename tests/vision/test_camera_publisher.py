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
    proc = subprocess.run(
        [sys.executable, "-m", "rhtl.cli", "camera", *args],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert proc.returncode == status, proc.stderr
    assert needle in proc.stderr and "Traceback" not in proc.stderr
    assert len([ln for ln in proc.stderr.splitlines() if ln.startswith("rhtl camera:")]) == 1
