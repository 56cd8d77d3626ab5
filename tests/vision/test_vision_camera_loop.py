"""A calibrated, distorted, offset and tilted camera through the whole simulated loop: the
SITL renders it (OpenCV's undistortion), vision classifies with the same mission (its own
projection), and OpenCV's projectPoints checks the rendered geometry."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from rhtl.frames import quat_from_euler, quat_to_matrix
from rhtl.mission import Mission
from sitl.camera import CameraConfig, FloorRenderer
from vision.classifier import CellClassifier
from vision.color_table import ColorTable
from vision.testing import DISTORTED_CAMERA_TOML, paper_like_mission

CAMERA = DISTORTED_CAMERA_TOML
CLEAN = CameraConfig(
    noise_std=0.0, blur_sigma_px=0.0, brightness_var=0.0, illumination_gradient=0.0
)


@pytest.fixture
def mission() -> Mission:
    return paper_like_mission(CAMERA)


def pattern(m: Mission) -> dict[tuple[int, int], str]:
    names = [n for n in m.color_table if n != "free"]
    return {c: names[(c[0] + 2 * c[1]) % len(names)] for c in m.grid.cells() if (c[0] + c[1]) % 2}


def test_rendered_geometry_matches_opencv_project_points(mission: Mission) -> None:
    r = FloorRenderer(mission, CLEAN)
    model = r.model
    assert not model.is_pinhole and (model.width, model.height) == (320, 240)
    labels = pattern(mission)
    pos, q = (2.7, 3.9, 1.0), quat_from_euler(0.05, -0.04, 0.6)
    img = r.render(labels, pos, q, np.random.default_rng(0))
    r_enu_flu = quat_to_matrix(q)
    centre = np.asarray(pos) + r_enu_flu @ np.asarray(mission.camera.mount.offset_flu_m)
    r_cam_enu = (r_enu_flu @ mission.camera.mount.r_flu_cam).T
    rvec, _ = cv2.Rodrigues(r_cam_enu)
    tvec = -r_cam_enu @ centre
    checked = lines = 0
    for cell in mission.grid.cells():
        x, y = mission.grid.center_enu_m(cell)
        uv, _ = cv2.projectPoints(
            np.array([[x, y, 0.0]]), rvec, tvec, model.camera_matrix, model.dist_coeffs
        )
        u, v = uv.ravel()
        cam = r_cam_enu @ (np.array([x, y, 0.0]) - centre)
        xy = cam[:2] / cam[2]
        if cam[2] <= 0 or np.hypot(*xy) > 0.9 * model.max_radius:
            continue
        if not (3 <= u <= model.width - 4 and 3 <= v <= model.height - 4):
            continue
        want = mission.color_table[labels.get(cell, "free")]
        got = img[round(v), round(u)][::-1]
        assert np.abs(got.astype(int) - want).max() <= 2, (cell, u, v, got, want)
        checked += 1
        # the grid line on the cell's east edge is where OpenCV projects it (to ~1 px:
        # the line is 2 cm, 3 px, wide)
        edge, _ = cv2.projectPoints(
            np.array([[x + 0.3, y, 0.0]]), rvec, tvec, model.camera_matrix, model.dist_coeffs
        )
        eu, ev = edge.ravel()
        if 3 <= eu <= model.width - 4 and 3 <= ev <= model.height - 4:
            assert img[round(ev), round(eu)].max() < 60, (cell, eu, ev)
            lines += 1
    assert checked >= 12 and lines >= 10


def test_the_loop_classifies_a_distorted_tilted_offset_camera(mission: Mission) -> None:
    r = FloorRenderer(mission, seed=3)
    table = ColorTable.from_mission(mission)
    clf = CellClassifier(mission.grid, table, mount=mission.camera.mount)
    rng = np.random.default_rng(4)
    labels = pattern(mission)
    n = 0
    for cell, rpy in [
        ((4, 6), (0.0, 0.0, 0.0)),
        ((3, 3), (0.1, -0.1, 0.7)),
        ((6, 8), (0.0, 0.15, 2.5)),
    ]:
        x, y = mission.grid.center_enu_m(cell)
        pos, q = (x, y, 1.0), quat_from_euler(*rpy)
        img = r.render(labels, pos, q, rng)
        obs = clf.classify(img, r.model, pos, q)
        assert len(obs) >= 9
        for o in obs:
            assert o.label == labels.get(o.cell, "free"), (cell, o)
        n += len(obs)
    # a pinhole reading of the same frames (distortion ignored) misplaces cells
    pinhole = CellClassifier(mission.grid, table, mount=mission.camera.mount)
    wrong = 0
    for cell in [(4, 6), (3, 3)]:
        x, y = mission.grid.center_enu_m(cell)
        pos, q = (x, y, 1.0), quat_from_euler(0.0, 0.0, 0.3)
        img = r.render(labels, pos, q, rng)
        obs = pinhole.classify(img, r.model.intrinsics, pos, q)
        wrong += sum(o.label != labels.get(o.cell, "free") for o in obs)
    assert wrong > 0
