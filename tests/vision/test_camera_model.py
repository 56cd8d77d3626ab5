"""The camera model (rhtl.camera_model) against OpenCV's own projectPoints/undistortPoints,
calibration files written by OpenCV and by hand in ROS's format, and the mount against
known rotations."""

from __future__ import annotations

import math
from pathlib import Path

import cv2
import numpy as np
import pytest

from rhtl.camera_file import read_calibration_file
from rhtl.camera_model import CameraModel, CameraModelError, CameraMount
from rhtl.messages import CameraIntrinsics
from rhtl.mission import MissionError
from vision.projection import CameraPose, project_floor_points
from vision.testing import paper_like_mission

K640 = CameraIntrinsics(640, 480, 520.3, 518.9, 321.7, 238.4)
LENSES = {
    "barrel5": (-0.28, 0.07, 0.0012, -0.0007, 0.0),
    "pincushion4": (0.12, 0.02, -0.001, 0.002),
    "rational8": (-0.3, 0.09, 0.001, 0.0005, 0.01, 0.02, -0.01, 0.005),
    "thinprism12": (-0.25, 0.06, 0.001, 0.0, 0.0, 0.0, 0.0, 0.0, 0.002, -0.001, 0.001, 0.0005),
}


def synthetic_points(model: CameraModel, n: int = 400, seed: int = 0) -> np.ndarray:
    """Optical-frame points in front of the camera whose projections fall in the image."""
    rng = np.random.default_rng(seed)
    r = model.max_radius * 0.98
    xy = rng.uniform(-r, r, (n, 2))
    xy = xy[np.hypot(xy[:, 0], xy[:, 1]) <= r]
    z = rng.uniform(0.5, 3.0, len(xy))
    return np.column_stack([xy * z[:, None], z])


@pytest.mark.parametrize("lens", sorted(LENSES))
def test_projection_matches_opencv_project_points(lens: str) -> None:
    model = CameraModel(K640, LENSES[lens], lens)
    pts = synthetic_points(model)
    ours = model.pixels_from_normalized(pts[:, :2] / pts[:, 2:])
    theirs, _ = cv2.projectPoints(
        pts.reshape(-1, 1, 3), np.zeros(3), np.zeros(3), model.camera_matrix, model.dist_coeffs
    )
    assert np.abs(ours - theirs.reshape(-1, 2)).max() < 1e-6


@pytest.mark.parametrize("lens", sorted(LENSES))
def test_undistortion_matches_opencv_undistort_points(lens: str) -> None:
    model = CameraModel(K640, LENSES[lens], lens)
    rng = np.random.default_rng(1)
    uv = np.column_stack([rng.uniform(0, 639, 300), rng.uniform(0, 479, 300)])
    ours = model.normalized_from_pixels(uv)
    criteria = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 200, 1e-14)
    src = uv.reshape(-1, 1, 2)
    if hasattr(cv2, "undistortPointsIter"):  # OpenCV 4
        theirs = cv2.undistortPointsIter(
            src, model.camera_matrix, model.dist_coeffs, None, None, criteria
        )
    else:  # OpenCV 5
        theirs = cv2.undistortPoints(src, model.camera_matrix, model.dist_coeffs, criteria=criteria)
    theirs = theirs.reshape(-1, 2)
    assert np.abs(ours - theirs).max() < 1e-6
    # and back through the lens lands on the pixels
    assert np.abs(model.pixels_from_normalized(ours) - uv).max() < 1e-4


def test_resizing_matches_resizing_the_image() -> None:
    """A model resized to 320x240 predicts where cv2.resize puts a pixel's content."""
    model = CameraModel(K640, LENSES["barrel5"], "barrel5")
    small = model.resized(320, 240)
    pts = synthetic_points(model, 50)
    big = model.pixels_from_normalized(pts[:, :2] / pts[:, 2:])
    expected = (big + 0.5) * 0.5 - 0.5  # cv2.resize maps pixel centres this way
    assert np.abs(small.pixels_from_normalized(pts[:, :2] / pts[:, 2:]) - expected).max() < 1e-9
    img = np.zeros((480, 640), np.uint8)
    img[200:202, 300:302] = 255  # a 2x2 dot centred at (300.5, 200.5)
    out = cv2.resize(img, (320, 240), interpolation=cv2.INTER_AREA)
    v, u = np.unravel_index(out.argmax(), out.shape)
    assert (u, v) == (150, 100)  # (300.5 + 0.5) / 2 - 0.5


def test_folding_coefficients_are_refused() -> None:
    with pytest.raises(CameraModelError, match=r"fold|monotonic"):
        _ = CameraModel(K640, (-1.5, 0.0, 0.0, 0.0, 0.0), "bad").max_radius
    with pytest.raises(CameraModelError, match="14 is not supported"):
        CameraModel(K640, (0.0,) * 14, "tilted")


# ----------------------------------------------------------------------------- files


def write_opencv(path: Path, k: np.ndarray, d: np.ndarray, size=(640, 480)) -> None:
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_WRITE)
    fs.write("image_width", size[0])
    fs.write("image_height", size[1])
    fs.write("camera_matrix", k)
    fs.write("distortion_coefficients", d)
    fs.release()


ROS_YAML = """image_width: 640
image_height: 480
camera_name: downward
camera_matrix:
  rows: 3
  cols: 3
  data: [520.3, 0, 321.7, 0, 518.9, 238.4, 0, 0, 1]
distortion_model: plumb_bob
distortion_coefficients:
  rows: 1
  cols: 5
  data: [-0.28, 0.07, 0.0012, -0.0007, 0.0]
rectification_matrix:
  rows: 3
  cols: 3
  data: [1, 0, 0, 0, 1, 0, 0, 0, 1]
projection_matrix:
  rows: 3
  cols: 4
  data: [400, 0, 320, 0, 0, 400, 240, 0, 0, 0, 1, 0]
"""


@pytest.mark.parametrize("suffix", [".yaml", ".xml", ".ros.yaml"])
def test_calibration_files_opencv_yaml_xml_and_ros(tmp_path: Path, suffix: str) -> None:
    p = tmp_path / f"cam{suffix}"
    d = np.array([[-0.28, 0.07, 0.0012, -0.0007, 0.0]])
    if suffix == ".ros.yaml":
        p.write_text(ROS_YAML)
    else:
        k = np.array([[520.3, 0, 321.7], [0, 518.9, 238.4], [0, 0, 1]])
        write_opencv(p, k, d if suffix == ".yaml" else d.T)
    m = read_calibration_file(p)
    assert m.intrinsics == K640
    assert m.distortion == pytest.approx(tuple(d.ravel()))


@pytest.mark.parametrize(
    ("text", "needle"),
    [
        ("hello: [1, 2\n", "not an OpenCV FileStorage|cannot be read"),
        (ROS_YAML.replace("plumb_bob", "equidistant"), "fisheye/equidistant lenses"),
        (ROS_YAML.replace("image_width: 640\nimage_height: 480\n", ""), "no image size"),
        (ROS_YAML.replace("camera_matrix", "cam_mat"), "no camera_matrix"),
        (ROS_YAML.replace("data: [520.3, 0,", "data: [520.3, 3,"), "without skew"),
        (ROS_YAML.replace("cols: 5\n  data: [-0.28", "cols: 6\n  data: [-0.28"), "1x6 with 5"),
    ],
)
def test_bad_calibration_files_say_why(tmp_path: Path, text: str, needle: str) -> None:
    p = tmp_path / "cam.yaml"
    p.write_text(text)
    with pytest.raises(CameraModelError, match=needle):
        read_calibration_file(p)


def test_mission_camera_section(tmp_path: Path) -> None:
    write_opencv(
        tmp_path / "cam.yaml",
        np.array([[520.3, 0, 321.7], [0, 518.9, 238.4], [0, 0, 1]]),
        np.array([[-0.28, 0.07, 0.0012, -0.0007, 0.0]]),
    )
    from rhtl.mission import load_mission
    from vision.testing import PAPER_LIKE_MISSION_TOML

    mfile = tmp_path / "m.toml"
    mfile.write_text(
        PAPER_LIKE_MISSION_TOML
        + '[camera]\ncalibration = "cam.yaml"\noffset_flu_m = [0.05, 0.0, -0.04]\n'
        "rotation_flu_rpy_deg = [0.0, -5.0, 0.0]\n"
    )
    m = load_mission(mfile)
    assert m.camera.model is not None and m.camera.model.intrinsics == K640
    assert m.camera.mount.offset_flu_m == (0.05, 0.0, -0.04)
    assert m.camera_model(320, 240).intrinsics.fx == pytest.approx(520.3 / 2)
    for extra, needle in [
        (
            '[camera]\ncalibration = "nope.yaml"\n',
            r"\[camera\]\.calibration: .*nope.yaml: no such file",
        ),
        ("[camera]\ndistortion = [0.1, 0, 0, 0]\n", "distortion needs the intrinsics"),
        ("[camera]\noffset_flu_m = [1, 2]\n", r"\[camera\]\.offset_flu_m: expected a list of 3"),
        ("[camera]\nrotation_flu_rpy_deg = [0, 200, 0]\n", "-180..180"),
        ("[camera]\nlens = 3\n", r"\[camera\]\.lens: unknown key"),
        (
            "[camera]\nintrinsics = { width = 320, height = 240, fx = 80, fy = 80, cx = 159.5, cy = 119.5 }\n"
            "distortion = [-1.5, 0, 0, 0, 0]\n",
            r"\[camera\]\.distortion: .*(fold|monotonic)",
        ),
    ]:
        bad = tmp_path / "bad.toml"
        bad.write_text(PAPER_LIKE_MISSION_TOML + extra)
        with pytest.raises(MissionError, match=needle):
            load_mission(bad)


# ----------------------------------------------------------------------------- mount


def test_mount_offset_and_rotation_by_known_rotations() -> None:
    """A camera 10 cm ahead of the body and pitched 30 degrees forward (pitch -30 about
    FLU y), on a body at 1 m facing north: its optical axis hits the floor 1 / tan(60)
    metres north of the camera, at the image centre."""
    m = paper_like_mission()
    model = m.camera_model(320, 240)
    mount = CameraMount(offset_flu_m=(0.1, 0.0, 0.0), rotation_flu_rpy_deg=(0.0, -30.0, 0.0))
    north = (math.cos(math.pi / 4), 0.0, 0.0, math.sin(math.pi / 4))  # yaw 90: facing north
    pose = CameraPose.from_body((2.0, 3.0, 1.0), north, mount)
    assert pose.pos_enu_m == pytest.approx((2.0, 3.1, 1.0))
    hit = (2.0, 3.1 + 1.0 / math.tan(math.radians(60.0)))
    uv, ok = project_floor_points(np.array([hit]), pose, model)
    k = model.intrinsics
    assert ok[0] and uv[0] == pytest.approx((k.cx, k.cy), abs=1e-9)
    # yaw 90 of the mount turns the top of the image to the body's left (west, facing north)
    side = CameraMount(rotation_flu_rpy_deg=(0.0, 0.0, 90.0))
    pose = CameraPose.from_body((2.0, 3.0, 1.0), north, side)
    uv, _ = project_floor_points(np.array([[1.5, 3.0]]), pose, model)  # 0.5 m west
    assert uv[0][0] == pytest.approx(k.cx, abs=1e-9) and uv[0][1] < k.cy - 10
