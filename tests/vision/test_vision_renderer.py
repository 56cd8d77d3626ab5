"""The SITL's downward camera (sitl.camera): geometry checked by independent ray casting."""

from __future__ import annotations

import math

import numpy as np
import pytest

from rhtl.frames import R_FLU_FROM_CAM, quat_from_euler, quat_to_matrix
from rhtl.mission import Mission
from sitl.camera import CameraConfig, FloorRenderer
from sitl.floor import Floor
from vision.testing import paper_like_mission

CLEAN = CameraConfig(
    noise_std=0.0, blur_sigma_px=0.0, brightness_var=0.0, illumination_gradient=0.0
)


@pytest.fixture
def mission() -> Mission:
    return paper_like_mission()


def bgr(mission: Mission, name: str) -> np.ndarray:
    r, g, b = mission.color_table[name]
    return np.array([b, g, r])


def test_frame_shape_dtype_and_determinism(mission: Mission) -> None:
    r = FloorRenderer(mission)
    labels = Floor(mission).labels()
    pose = ((2.1, 4.5, 1.0), quat_from_euler(0.05, -0.03, 0.2))
    a = r.render(labels, *pose, rng=np.random.default_rng(7))
    b = FloorRenderer(mission).render(labels, *pose, rng=np.random.default_rng(7))
    c = r.render(labels, *pose, rng=np.random.default_rng(8))
    assert a.shape == (240, 320, 3) and a.dtype == np.uint8
    assert np.array_equal(a, b)
    assert not np.array_equal(a, c)


def test_default_fov_covers_window_plus_half_cell(mission: Mission) -> None:
    k = CameraConfig().intrinsics_for(mission)
    half_m = (5 + 1) * 0.6 / 2  # 5x5 window, 0.6 m cells, plus half a cell each side
    assert k.fy * half_m / 1.0 == pytest.approx(k.height / 2)
    assert k.fx == k.fy and k.cx == 159.5 and k.cy == 119.5


def test_nadir_layout_matches_hand_derived_projection(mission: Mission) -> None:
    """Yaw 0: the top of the image looks east, its right looks south."""
    r = FloorRenderer(mission, CLEAN)
    k = r.intrinsics
    c = (2.1, 4.5, 1.0)  # centre of cell (3, 7)
    img = r.render(Floor(mission).labels(), c, (1.0, 0.0, 0.0, 0.0), np.random.default_rng(0))
    for cell in [(x, y) for x in range(1, 6) for y in range(5, 10)]:
        px, py = mission.grid.center_enu_m(cell)
        u = k.cx + (c[1] - py) * k.fx / c[2]
        v = k.cy - (px - c[0]) * k.fy / c[2]
        name = Floor(mission).labels().get(cell, "free")
        assert np.abs(img[round(v), round(u)].astype(int) - bgr(mission, name)).max() <= 2, cell


@pytest.mark.parametrize(
    "rpy", [(0.0, 0.0, 0.0), (0.3, 0.0, 0.0), (0.0, -0.35, 1.0), (0.25, 0.2, -2.5), (0.6, 0.0, 0.4)]
)
def test_pixels_show_the_cell_their_ray_hits(
    mission: Mission, rpy: tuple[float, float, float]
) -> None:
    r = FloorRenderer(mission, CLEAN)
    k = r.intrinsics
    pos = np.array([3.0, 3.3, 1.1])
    q = quat_from_euler(*rpy)
    labels = {(x, y): "extinguish" for x in range(10) for y in range(12) if (x + y) % 3 == 0}
    img = r.render(labels, pos, q, np.random.default_rng(0))
    r_enu_cam = quat_to_matrix(q) @ R_FLU_FROM_CAM
    rng = np.random.default_rng(1)
    checked = 0
    for _ in range(3000):
        u, v = int(rng.integers(0, k.width)), int(rng.integers(0, k.height))
        d = r_enu_cam @ np.array([(u - k.cx) / k.fx, (v - k.cy) / k.fy, 1.0])
        if d[2] >= -1e-3:
            continue
        hit = pos + d * (-pos[2] / d[2])
        cell = mission.grid.cell_at_enu_m(hit[0], hit[1])
        if cell is None:
            continue
        x0, y0, x1, y1 = mission.grid.bounds_enu_m(cell)
        floor_m = min(hit[0] - x0, x1 - hit[0], hit[1] - y0, y1 - hit[1])
        if floor_m < 0.025 or distance_px(r, pos, q, hit, (x0, y0, x1, y1)) < 2.0:
            continue  # near a border: grid lines (2 cm) and interpolation
        want = bgr(mission, labels.get(cell, "free"))
        assert np.abs(img[v, u].astype(int) - want).max() <= 10, (u, v, cell)
        checked += 1
    assert checked > 200


def distance_px(r: FloorRenderer, pos, q, hit, bounds) -> float:
    """Image distance from the hit point to the nearest border of its cell."""
    x0, y0, x1, y1 = bounds
    h = r.image_from_floor(pos, q)

    def proj(x: float, y: float) -> np.ndarray:
        p = h @ np.array([x, y, 1.0])
        return p[:2] / p[2]

    p = proj(hit[0], hit[1])
    out = math.inf
    for a, b in [
        ((x0, y0), (x1, y0)),
        ((x1, y0), (x1, y1)),
        ((x1, y1), (x0, y1)),
        ((x0, y1), (x0, y0)),
    ]:
        pa, pb = proj(*a), proj(*b)
        t = np.clip(np.dot(p - pa, pb - pa) / np.dot(pb - pa, pb - pa), 0.0, 1.0)
        out = min(out, float(np.linalg.norm(pa + t * (pb - pa) - p)))
    return out


def test_labels_change_repaints_only_what_changed(mission: Mission) -> None:
    r = FloorRenderer(mission, CLEAN)
    pose = ((2.1, 4.5, 1.0), (1.0, 0.0, 0.0, 0.0))
    a = r.render({}, *pose, rng=np.random.default_rng(0))
    b = r.render({(3, 7): "assist"}, *pose, rng=np.random.default_rng(0))
    changed = np.argwhere(np.any(a != b, axis=2))
    assert len(changed) > 0
    assert np.abs(b[120, 160].astype(int) - bgr(mission, "assist")).max() <= 2
    c = r.render({}, *pose, rng=np.random.default_rng(0))
    assert np.array_equal(a, c)


def test_unknown_label_and_bad_pose_are_clear_errors(mission: Mission) -> None:
    r = FloorRenderer(mission)
    with pytest.raises(ValueError, match=r"cell \[1, 1\] shows 'fire'.*no colour"):
        r.render({(1, 1): "fire"}, (1, 1, 1), (1, 0, 0, 0), np.random.default_rng(0))
    with pytest.raises(ValueError, match="3 finite ENU metres"):
        r.render({}, (1, math.nan, 1), (1, 0, 0, 0), np.random.default_rng(0))


def test_camera_on_the_floor_sees_a_dark_frame_and_sky_is_masked(mission: Mission) -> None:
    r = FloorRenderer(mission, CLEAN)
    img = r.render({}, (2.0, 2.0, 0.0), (1, 0, 0, 0), np.random.default_rng(0))
    assert img.max() < 40
    img = r.render({}, (2.0, 2.0, 1.0), quat_from_euler(0.0, 1.2, 0.0), np.random.default_rng(0))
    assert (img.reshape(-1, 3).max(axis=1) < 40).mean() > 0.2  # looking at the horizon


@pytest.mark.parametrize("size", [(320, 240), (640, 480), (240, 320), (200, 200)])
def test_vision_default_intrinsics_match_the_sitl_camera(mission: Mission, size) -> None:
    w, h = size
    a = mission.camera_model(w, h).intrinsics
    b = CameraConfig(width=w, height=h).intrinsics_for(mission)
    assert (a.width, a.height) == (b.width, b.height) == (w, h)
    assert (a.fx, a.fy, a.cx, a.cy) == pytest.approx((b.fx, b.fy, b.cx, b.cy), rel=1e-12)
