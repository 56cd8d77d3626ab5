"""The vision classifier on SITL-rendered frames with known truth."""

from __future__ import annotations

import numpy as np
import pytest

from rhtl.frames import quat_from_euler
from rhtl.mission import Mission
from sitl.camera import CameraConfig, FloorRenderer
from sitl.floor import Floor
from vision.classifier import CellClassifier
from vision.color_table import ColorTable, ColorTableError
from vision.projection import VisionError
from vision.testing import cell_flight, lawnmower_cells, paper_like_mission

LEVEL = (1.0, 0.0, 0.0, 0.0)


@pytest.fixture
def mission() -> Mission:
    return paper_like_mission()


def classifier(m: Mission) -> CellClassifier:
    return CellClassifier(m.grid, ColorTable.from_mission(m))


def every_colour_labels(m: Mission) -> dict[tuple[int, int], str]:
    """Every request colour on a pattern over the whole grid (free cells in between)."""
    names = [n for n in m.color_table if n != "free"]
    return {c: names[(c[0] + 2 * c[1]) % len(names)] for c in m.grid.cells() if (c[0] + c[1]) % 2}


def at(m: Mission, cell: tuple[int, int], z: float = 1.0) -> tuple[float, float, float]:
    x, y = m.grid.center_enu_m(cell)
    return (x, y, z)


@pytest.mark.parametrize(
    "rpy",
    [(0, 0, 0), (0.2, 0, 0), (0, -0.3, 0), (0.15, 0.15, 0.8), (0.0, 0.0, 3.0), (0.35, -0.2, -1.2)],
)
def test_every_colour_at_every_tilt_is_classified(mission: Mission, rpy) -> None:
    labels = every_colour_labels(mission)
    r = FloorRenderer(mission, seed=1)
    clf = classifier(mission)
    rng = np.random.default_rng(3)
    seen: set[str] = set()
    for cell in [(4, 6), (2, 3), (7, 9)]:
        pos, q = at(mission, cell), quat_from_euler(*rpy)
        img = r.render(labels, pos, q, rng)
        obs = clf.classify(img, r.intrinsics, pos, q)
        assert len(obs) >= 9
        for o in obs:
            assert o.label == labels.get(o.cell, "free"), (cell, o)
            assert o.confidence >= 0.9
            seen.add(o.label)
    assert seen == set(mission.color_table)


def test_cells_at_the_frame_edge_and_partly_visible_cells(mission: Mission) -> None:
    """Level at yaw 0 the image spans 6 cells along x (up) and 8 along y: the window
    plus half a cell is in; cells cut by the frame edge are not reported, nor cells seen
    more obliquely than 65 degrees."""
    r = FloorRenderer(mission)
    pos = at(mission, (4, 6))
    img = r.render({}, pos, LEVEL, np.random.default_rng(0))
    cells = {o.cell for o in classifier(mission).classify(img, r.intrinsics, pos, LEVEL)}
    box = {(x, y) for x in range(2, 7) for y in range(3, 10)}
    # the box's corner cells are seen at more than 65 degrees from the vertical: left out
    assert cells == box - {(2, 3), (6, 3), (2, 9), (6, 9)}
    # half a cell east: the view spans x 1.2..4.8 m; the inner regions (20 % margin) of
    # cells 2 (1.32..1.68 m) and 7 (4.32..4.68 m) are in view although both are cut
    pos2 = (pos[0] + 0.3, pos[1], pos[2])
    img = r.render({}, pos2, LEVEL, np.random.default_rng(0))
    cells2 = {o.cell for o in classifier(mission).classify(img, r.intrinsics, pos2, LEVEL)}
    box2 = {(x, y) for x in range(2, 8) for y in range(3, 10)}
    assert cells2 == box2 - {(2, 3), (7, 3), (2, 9), (7, 9)}


def test_reported_cells_are_fully_in_view_under_tilt(mission: Mission) -> None:
    r = FloorRenderer(mission)
    clf = classifier(mission)
    k = r.intrinsics
    for rpy in [(0.3, 0.1, 0.4), (-0.25, 0.3, 2.0)]:
        pos, q = at(mission, (5, 5)), quat_from_euler(*rpy)
        h = r.image_from_floor(pos, q)  # the renderer's own geometry, independent code
        img = r.render(every_colour_labels(mission), pos, q, np.random.default_rng(0))
        for o in clf.classify(img, k, pos, q):
            x0, y0, x1, y1 = mission.grid.bounds_enu_m(o.cell)
            mx, my = 0.2 * (x1 - x0), 0.2 * (y1 - y0)
            for x, y in [
                (x0 + mx, y0 + my),
                (x1 - mx, y0 + my),
                (x0 + mx, y1 - my),
                (x1 - mx, y1 - my),
            ]:
                u, v, w = h @ np.array([x, y, 1.0])
                assert w > 0 and 0 <= u / w <= k.width - 1 and 0 <= v / w <= k.height - 1


@pytest.mark.parametrize(
    "config",
    [
        CameraConfig(gain=0.35),
        CameraConfig(gain=1.4),
        CameraConfig(illumination_gradient=0.6, brightness_var=0.3),
        CameraConfig(gain=0.5, noise_std=10.0, blur_sigma_px=1.5),
    ],
    ids=["dim", "bright", "uneven", "dim-noisy-blurred"],
)
def test_lighting_changes(mission: Mission, config: CameraConfig) -> None:
    labels = every_colour_labels(mission)
    r = FloorRenderer(mission, config)
    clf = classifier(mission)
    rng = np.random.default_rng(5)
    n = wrong = 0
    for cell in [(3, 3), (6, 8), (5, 5)]:
        pos, q = at(mission, cell), quat_from_euler(0.1, -0.1, 0.3)
        obs = clf.classify(r.render(labels, pos, q, rng), r.intrinsics, pos, q)
        n += len(obs)
        wrong += sum(o.label != labels.get(o.cell, "free") for o in obs)
    assert n > 30 and wrong == 0


def test_avoidance_cell_half_covered_is_never_free(mission: Mission) -> None:
    """A partly washed-out unsafe cell (e.g. something white lying on it): unsafe or
    unknown, never free."""
    r = FloorRenderer(mission, CameraConfig(noise_std=0.0))
    clf = classifier(mission)
    pos = at(mission, (3, 7))  # above the unsafe cell (3, 7), the image centre
    img = r.render({(3, 7): "unsafe"}, pos, LEVEL, np.random.default_rng(0))
    # the cell is rows 100..140; its inner region (20 % margin) rows 108..132
    labels = {}
    for cover_px in range(0, 41, 2):  # cover more and more of the cell from the top
        covered = img.copy()
        covered[100 : 100 + cover_px, 140:180] = (235, 235, 235)
        (o,) = [o for o in clf.classify(covered, r.intrinsics, pos, LEVEL) if o.cell == (3, 7)]
        labels[cover_px] = o.label
    assert all(labels[c] == "unsafe" for c in range(0, 16, 2))  # most samples unsafe
    assert all(labels[c] == "unknown" for c in range(20, 30, 2))  # mostly free, some unsafe
    assert all(labels[c] != "free" for c in range(0, 30, 2))
    assert labels[40] == "free"  # nothing of the colour is left in the inner region


@pytest.mark.slow  # long: out of the fast lane
def test_full_flight_accuracy(mission: Mission) -> None:
    """The issue's bar on a (shortened) full-coverage flight with default effects."""
    floor = Floor(mission)
    r = FloorRenderer(mission, seed=2)
    clf = classifier(mission)
    rng = np.random.default_rng(11)
    n = correct = unknown = avoid_free = 0
    for i, s in enumerate(cell_flight(mission, lawnmower_cells(mission)[:50])):
        floor.update(s.t_s, s.pos_enu_m)
        if i % 3:
            continue
        truth = floor.labels()
        img = r.render(truth, s.pos_enu_m, s.quat_enu_flu_wxyz, rng)
        for o in clf.classify(img, r.intrinsics, s.pos_enu_m, s.quat_enu_flu_wxyz):
            t = truth.get(o.cell, "free")
            n += 1
            correct += o.label == t
            unknown += o.label == "unknown"
            avoid_free += t in mission.spec.avoid and o.label == "free"
    assert n > 10000
    assert correct / n >= 0.995 and unknown / n <= 0.005 and avoid_free == 0


def test_bad_frames_are_clear_errors(mission: Mission) -> None:
    r = FloorRenderer(mission)
    clf = classifier(mission)
    k, pos = r.intrinsics, at(mission, (4, 4))
    img = r.render({}, pos, LEVEL, np.random.default_rng(0))
    with pytest.raises(VisionError, match=r"expected shape \(240, 320, 3\).*got \(240, 320\)"):
        clf.classify(img[:, :, 0], k, pos, LEVEL)
    with pytest.raises(VisionError, match=r"expected shape .*got \(120, 160, 3\)"):
        clf.classify(img[::2, ::2], k, pos, LEVEL)
    with pytest.raises(VisionError, match=r"expected dtype uint8.*float32"):
        clf.classify(img.astype(np.float32), k, pos, LEVEL)
    with pytest.raises(VisionError, match="expected a numpy array, got list"):
        clf.classify(img.tolist(), k, pos, LEVEL)  # type: ignore[arg-type]
    with pytest.raises(VisionError, match="non-zero quaternion"):
        clf.classify(img, k, pos, (0.0, 0.0, 0.0, 0.0))
    with pytest.raises(VisionError, match="3 finite ENU metres"):
        clf.classify(img, k, (float("nan"), 0.0, 1.0), LEVEL)


def test_poses_outside_the_grid_or_not_above_the_floor_report_nothing(mission: Mission) -> None:
    r = FloorRenderer(mission)
    clf = classifier(mission)
    img = r.render({}, (500.0, -300.0, 1.0), LEVEL, np.random.default_rng(0))
    assert clf.classify(img, r.intrinsics, (500.0, -300.0, 1.0), LEVEL) == ()
    assert clf.classify(img, r.intrinsics, (2.0, 2.0, 0.0), LEVEL) == ()
    assert clf.classify(img, r.intrinsics, (2.0, 2.0, -1.0), LEVEL) == ()
    upside_down = quat_from_euler(np.pi, 0.0, 0.0)  # camera looking at the ceiling
    assert clf.classify(img, r.intrinsics, (2.0, 2.0, 1.0), upside_down) == ()
    # half off the grid: only grid cells, all correct
    pos = (0.1, 0.1, 1.0)
    img = r.render({}, pos, LEVEL, np.random.default_rng(0))
    obs = clf.classify(img, r.intrinsics, pos, LEVEL)
    assert obs and all(mission.grid.contains(o.cell) and o.label == "free" for o in obs)


def test_clashing_or_dark_colour_tables_are_refused() -> None:
    m = paper_like_mission('[colors]\nassist = "#10e0d0"\n')  # close to nothing: fine
    ColorTable.from_mission(m)
    m = paper_like_mission('[colors]\nassist = "#00a0a0"\nextinguish = "#00dddd"\n')
    with pytest.raises(
        ColorTableError, match=r"\[colors\]\.\w+: colour #00\w+ clashes with '\w+' #00"
    ):
        ColorTable.from_mission(m)
    m = paper_like_mission('[colors]\nphoto = "#e0e0d8"\n')  # almost the free white
    with pytest.raises(
        ColorTableError, match=r"\[colors\]\.photo: colour #e0e0d8 clashes with 'free' #ebebeb"
    ):
        ColorTable.from_mission(m)
    m = paper_like_mission('[colors]\nunsafe = "#202000"\n')
    with pytest.raises(ColorTableError, match=r"\[colors\]\.unsafe: colour #202000 is too dark"):
        ColorTable.from_mission(m)


def test_washed_out_colours_are_not_read_as_free(mission: Mission) -> None:
    """Room light mixed into the projection (ambient 0.6: saturation down to ~0.4)."""
    labels = every_colour_labels(mission)
    r = FloorRenderer(mission, CameraConfig(ambient=0.6))
    clf = classifier(mission)
    rng = np.random.default_rng(2)
    n = wrong = 0
    for cell in [(3, 3), (6, 8), (5, 5), (2, 9)]:
        pos, q = at(mission, cell), quat_from_euler(0.05, -0.1, 0.0)
        for o in clf.classify(r.render(labels, pos, q, rng), r.intrinsics, pos, q):
            want = labels.get(o.cell, "free")
            assert not (want == "unsafe" and o.label == "free")
            n += 1
            wrong += o.label != want
    assert n > 40 and wrong / n <= 0.01
