"""Camera geometry for vision: floor points and grid-cell inner regions into the image.

The camera is the mission's (:mod:`rhtl.camera_model`): OpenCV's pinhole-plus-distortion
model, mounted on the body at ``offset_flu_m`` and turned by ``R_flu_cam`` (the nominal
mount looks straight down, :data:`rhtl.frames.R_FLU_FROM_CAM`); the floor is the plane
z = 0 of ENU. A world point P goes into the optical frame as ``R_cam_enu (P - C)`` with
``R_enu_cam = R(q_enu_flu) R_flu_cam`` and the camera centre
``C = p_enu + R(q_enu_flu) offset_flu``, then through the lens model to pixels. Pixel
centres are at integer coordinates.

**Undistortion without warping.** Lens distortion is handled by projecting the sample
points *through* the distortion model (what ``cv2.projectPoints`` computes), which is
exactly what sampling an undistorted image at the pinhole projections would give, without
resampling the frame. Floor points whose undistorted radius lies beyond the image border's
(:attr:`rhtl.camera_model.CameraModel.max_radius`) are out of view: the polynomial folds
back there and would put them inside the image.

For classification we never warp the image: each cell's *inner region* (the cell shrunk
by a margin on every side, away from the grid lines and the blur across them) is sampled
on a small n x n lattice of floor points, and only those points are projected, all cells
at once. The lattice is fixed in cell-normalised coordinates (pose independent); the
projection is redone every frame from the frame's pose.

A cell counts as **fully in view** when the four corners of its inner region are in
front of the camera and at least ``border_px`` inside the image (the projection of a
convex quadrilateral whose vertices are in front of the camera is the convex hull of
the projected vertices, so its corners decide), and the inner region is at least
``min_size_px`` across in the image. Cells seen more obliquely than ``max_view_angle_deg``
from the vertical (at the cell centre) are left out too: on the floor, an attitude error
of dθ moves the projection by h dθ / cos² of that angle (5.6 times the nadir error at
65 degrees), so far cells are the first to be misread when the pose is a little off.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from rhtl.camera_model import CameraModel, CameraMount
from rhtl.frames import quat_to_matrix
from rhtl.grid import Cell, Grid
from vision.errors import VisionError


class ProjectionError(VisionError, ValueError):
    """Input the vision pipeline cannot use (the message says which and why)."""


@dataclass(frozen=True)
class CameraPose:
    """Camera extrinsics: ``r_cam_enu`` rotates ENU vectors into the optical frame and
    ``pos_enu_m`` is the camera centre."""

    r_cam_enu: np.ndarray
    pos_enu_m: np.ndarray

    @classmethod
    def from_body(
        cls,
        pos_enu_m: Sequence[float],
        quat_enu_flu_wxyz: Sequence[float],
        mount: CameraMount | None = None,
    ) -> CameraPose:
        """The camera's pose from the body's (ENU position, FLU -> ENU attitude)."""
        pos = np.asarray(pos_enu_m, dtype=float)
        q = np.asarray(quat_enu_flu_wxyz, dtype=float)
        if pos.shape != (3,) or not np.all(np.isfinite(pos)):
            raise ProjectionError(
                f"camera position {list(pos_enu_m)}: expected 3 finite ENU metres"
            )
        if q.shape != (4,) or not np.all(np.isfinite(q)) or float(np.dot(q, q)) < 1e-12:
            raise ProjectionError(
                f"camera attitude {list(quat_enu_flu_wxyz)}: expected a non-zero quaternion (w, x, y, z)"
            )
        m = mount or CameraMount()
        r_enu_flu = quat_to_matrix(tuple(float(c) for c in q))
        r_enu_cam = r_enu_flu @ m.r_flu_cam
        centre = pos + r_enu_flu @ np.asarray(m.offset_flu_m, dtype=float)
        return cls(r_cam_enu=r_enu_cam.T, pos_enu_m=centre)


def project_floor_points(
    points_xy_m: np.ndarray, pose: CameraPose, model: CameraModel
) -> tuple[np.ndarray, np.ndarray]:
    """Pixels (..., 2) of floor points (..., 2) (ENU x, y; z = 0) and whether each is in the
    camera's field (in front of it and inside the calibrated radius); the pixels of points
    out of the field are meaningless."""
    pts = np.asarray(points_xy_m, dtype=float)
    rel = np.empty((*pts.shape[:-1], 3))
    rel[..., 0] = pts[..., 0] - pose.pos_enu_m[0]
    rel[..., 1] = pts[..., 1] - pose.pos_enu_m[1]
    rel[..., 2] = -pose.pos_enu_m[2]
    cam = rel @ pose.r_cam_enu.T
    depth = cam[..., 2]
    safe = np.where(depth > 1e-9, depth, 1e-9)
    xy = cam[..., :2] / safe[..., None]
    in_field = depth > 1e-6
    if not model.is_pinhole:
        r_max = model.max_radius * 1.001
        in_field &= (xy[..., 0] ** 2 + xy[..., 1] ** 2) <= r_max * r_max
    return model.pixels_from_normalized(xy), in_field


def floor_footprint_cells(
    grid: Grid, pose: CameraPose, model: CameraModel, max_range_m: float = 30.0
) -> list[Cell]:
    """Grid cells that may be in view: those overlapping the bounding box of the floor
    seen through the image border (rays above the horizon are cut at ``max_range_m``
    horizontally). Empty if the camera is not above the floor."""
    z = float(pose.pos_enu_m[2])
    if z <= 1e-6:
        return []
    rays = _border_rays_cam(model) @ pose.r_cam_enu  # ENU directions (rows)
    xs, ys = [], []
    for d in rays:
        horiz = math.hypot(d[0], d[1])
        if d[2] < -1e-9 and z * horiz / -d[2] <= max_range_m:
            s = z / -d[2]
        else:  # above the horizon or very far: cut at max range
            s = max_range_m / max(horiz, 1e-9)
        xs.append(pose.pos_enu_m[0] + s * d[0])
        ys.append(pose.pos_enu_m[1] + s * d[1])
    x0, y0 = grid.origin_enu_m
    i0 = max(0, math.floor((min(xs) - x0) / grid.cell_m))
    i1 = min(grid.size[0] - 1, math.floor((max(xs) - x0) / grid.cell_m))
    j0 = max(0, math.floor((min(ys) - y0) / grid.cell_m))
    j1 = min(grid.size[1] - 1, math.floor((max(ys) - y0) / grid.cell_m))
    return [(i, j) for i in range(i0, i1 + 1) for j in range(j0, j1 + 1)]


@functools.lru_cache(maxsize=32)
def _border_rays_cam(model: CameraModel) -> np.ndarray:
    """Optical-frame directions (M, 3) through the image border (its corners for a pinhole,
    whose footprint is the corners' convex hull; the whole border for a distorted lens)."""
    per_side = 1 if model.is_pinhole else 12
    xy = model.normalized_from_pixels(model.border_pixels(per_side))
    rays = np.concatenate([xy, np.ones((len(xy), 1))], axis=1)
    rays.flags.writeable = False
    return rays


class CellSampler:
    """Projects an n x n lattice of points of every cell's inner region into the image."""

    def __init__(self, grid: Grid, samples_per_side: int = 6, margin_frac: float = 0.2) -> None:
        if samples_per_side < 2:
            raise ProjectionError(f"samples_per_side {samples_per_side}: expected >= 2")
        if not 0.0 <= margin_frac < 0.5:
            raise ProjectionError(f"margin_frac {margin_frac}: expected 0 <= margin < 0.5")
        self.grid = grid
        self.margin_frac = margin_frac
        lin = np.linspace(margin_frac, 1.0 - margin_frac, samples_per_side)
        gx, gy = np.meshgrid(lin, lin)
        self._lattice = np.stack([gx.ravel(), gy.ravel()], axis=1) * grid.cell_m  # (S, 2)
        c = np.array([margin_frac, 1.0 - margin_frac]) * grid.cell_m
        self._corners = np.array([[c[0], c[0]], [c[1], c[0]], [c[1], c[1]], [c[0], c[1]]])

    @property
    def samples_per_cell(self) -> int:
        return len(self._lattice)

    def sample(
        self,
        cells: Sequence[Cell],
        pose: CameraPose,
        model: CameraModel,
        border_px: float = 1.0,
        min_size_px: float = 4.0,
        max_view_angle_deg: float = 90.0,
    ) -> tuple[list[Cell], np.ndarray]:
        """The fully-in-view cells among ``cells`` and integer pixel coordinates
        (n_cells, S, 2) as (column, row) of their sample points."""
        if not cells:
            return [], np.zeros((0, self.samples_per_cell, 2), dtype=np.intp)
        arr = np.asarray(cells, dtype=float)
        origin = np.asarray(self.grid.origin_enu_m) + arr * self.grid.cell_m  # (N, 2) SW corners
        corner_uv, corner_in_field = project_floor_points(
            origin[:, None, :] + self._corners[None], pose, model
        )
        lo, hi_u, hi_v = border_px, model.width - 1 - border_px, model.height - 1 - border_px
        inside = (
            np.all(corner_in_field, axis=1)
            & np.all(corner_uv[..., 0] >= lo, axis=1)
            & np.all(corner_uv[..., 0] <= hi_u, axis=1)
            & np.all(corner_uv[..., 1] >= lo, axis=1)
            & np.all(corner_uv[..., 1] <= hi_v, axis=1)
        )
        diag = np.minimum(
            np.linalg.norm(corner_uv[:, 2] - corner_uv[:, 0], axis=1),
            np.linalg.norm(corner_uv[:, 3] - corner_uv[:, 1], axis=1),
        )
        centre = origin + 0.5 * self.grid.cell_m
        horiz = np.hypot(centre[:, 0] - pose.pos_enu_m[0], centre[:, 1] - pose.pos_enu_m[1])
        steep = horiz <= max(float(pose.pos_enu_m[2]), 0.0) * math.tan(
            math.radians(max_view_angle_deg)
        )
        keep = inside & steep & (diag >= min_size_px * math.sqrt(2.0))
        idx = np.flatnonzero(keep)
        if len(idx) == 0:
            return [], np.zeros((0, self.samples_per_cell, 2), dtype=np.intp)
        uv, in_field = project_floor_points(
            origin[idx][:, None, :] + self._lattice[None], pose, model
        )
        if not model.is_pinhole:  # curved edges: every sample must be in the image
            ok = np.all(
                in_field
                & (uv[..., 0] >= lo)
                & (uv[..., 0] <= hi_u)
                & (uv[..., 1] >= lo)
                & (uv[..., 1] <= hi_v),
                axis=1,
            )
            idx, uv = idx[ok], uv[ok]
            if len(idx) == 0:
                return [], np.zeros((0, self.samples_per_cell, 2), dtype=np.intp)
        pix = np.rint(uv).astype(np.intp)
        np.clip(pix[..., 0], 0, model.width - 1, out=pix[..., 0])
        np.clip(pix[..., 1], 0, model.height - 1, out=pix[..., 1])
        return [cells[int(i)] for i in idx], pix
