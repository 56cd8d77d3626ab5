"""The pure core of vision: one BGR frame + intrinsics + camera pose + grid -> the label
of every grid cell fully in view.

Per frame, for the cells that may be in view (:func:`floor_footprint_cells`), the inner
region of each fully-visible cell is sampled on a fixed lattice projected with the frame's
pose through the camera model, lens distortion included (:class:`CellSampler`); nothing is
warped. Each sample pixel is converted to a chroma vector (:mod:`vision.color_table`) and
votes for the colour of its cell's table (the cell's projector region) it is nearest to in
units of that colour's tolerance, unless it is dark (HSV value below ``dark_value``: a
shadow, a grid line) or outside that tolerance. A calibrated table brings measured
tolerances; a nominal one accepts up to ``max_distance_frac`` of the table's smallest
colour separation around every colour.

**Occluders**: a sample dimmer than ``free_value_frac`` (0.45) of the frame's lit floor
(the 90th percentile of the sample values) may not vote ``free``: what is dark and
achromatic between the camera and the floor (another vehicle of a fleet: carbon frame,
grey rotor blur, ``sitl.camera``) is not the free floor, and may hide an avoidance colour.
A cell mostly hidden so reads ``unknown`` (too few votes), never ``free``. Uniformly dim
light scales the reference with it; a free cell in a deep shadow (below 0.45 of the lit
floor) reads ``unknown``, the safe side.

A cell's label is the colour with most votes if it holds at least ``min_fraction`` of the
samples, else ``unknown``. **Safety rule**: ``free`` is never reported when at least
``avoid_veto_fraction`` of the samples vote for an avoidance colour; the cell is
``unknown`` instead (the planner treats unknown cells in the window as avoided). The
confidence is the winner's share of the samples.

Second opinion against wash-out: room light mixed into a projected colour moves it
towards the free floor's colour, so per-sample votes may say ``free``. The cell's mean
chroma (over its 36 samples; the free radius widens by four standard errors in noisy dim
light) is also classified under the wash-out model
(:func:`vision.color_table.washout_labels`); when the votes say ``free`` but the mean
lies on the way to a colour, the colour is reported (an avoidance colour is thus never
washed out to ``free``); any other disagreement gives ``unknown``. This second opinion
only applies to *uniform* cells (sample chroma spread below ``uniform_std``), as wash-out
is; for a cell whose samples are spread by noise or by a neighbour's colour creeping in
(pose error), the votes decide.

Cells only partly in view, behind the camera, too small in the image or seen more
obliquely than ``max_view_angle_deg`` (default 65: the corners of the sensing window are
at 59 degrees from the mission altitude with the default camera) are not reported.
No state, no I/O, no clock: the same inputs give the same output.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from rhtl.camera_model import CameraModel, CameraModelError, CameraMount
from rhtl.grid import Grid
from rhtl.messages import CameraIntrinsics, CellObservation
from vision.color_table import UNKNOWN, ColorTable, chroma_from_bgr, washout_labels
from vision.projection import CameraPose, CellSampler, ProjectionError, floor_footprint_cells


@dataclass(frozen=True)
class ClassifierParams:
    samples_per_side: int = 6
    margin_frac: float = 0.2
    min_fraction: float = 0.6
    avoid_veto_fraction: float = 0.1
    dark_value: float = 30.0
    free_value_frac: float = 0.45
    max_distance_frac: float = 0.5
    free_radius: float = 0.12
    washout_tolerance: float = 0.2
    uniform_std: float = 0.12
    border_px: float = 1.0
    min_size_px: float = 4.0
    max_view_angle_deg: float = 65.0


def check_frame(image_bgr: object, k: CameraIntrinsics) -> np.ndarray:
    """The frame as a (h, w, 3) uint8 array, or :class:`ProjectionError` saying what is wrong."""
    if not isinstance(image_bgr, np.ndarray):
        raise ProjectionError(f"frame: expected a numpy array, got {type(image_bgr).__name__}")
    if image_bgr.dtype != np.uint8:
        raise ProjectionError(f"frame: expected dtype uint8 (BGR 0..255), got {image_bgr.dtype}")
    if image_bgr.shape != (k.height, k.width, 3):
        raise ProjectionError(
            f"frame: expected shape ({k.height}, {k.width}, 3) (BGR, as the intrinsics say), "
            f"got {image_bgr.shape}"
        )
    return image_bgr


def camera_model(camera: CameraIntrinsics | CameraModel) -> CameraModel:
    """A camera model (a bare set of intrinsics is an ideal pinhole), or
    :class:`ProjectionError` saying what is wrong with it."""
    if isinstance(camera, CameraModel):
        return camera
    try:
        return CameraModel(camera, source="intrinsics")
    except CameraModelError as exc:
        raise ProjectionError(
            f"intrinsics {camera}: expected positive width, height, fx, fy and finite cx, cy ({exc})"
        ) from None


class CellClassifier:
    """Classifies the cells of one grid against one colour table (stateless per frame)."""

    def __init__(
        self,
        grid: Grid,
        table: ColorTable,
        params: ClassifierParams | None = None,
        mount: CameraMount | None = None,
    ) -> None:
        self.grid = grid
        self.table = table
        self.params = params or ClassifierParams()
        self.mount = mount or CameraMount()
        p = self.params
        self.sampler = CellSampler(grid, p.samples_per_side, p.margin_frac)
        self._avoid_idx = np.array(
            [i for i, n in enumerate(table.names) if n in table.avoid], dtype=np.intp
        )
        if table.tolerance_by_region is not None:
            self._tolerance = table.tolerance_by_region.astype(np.float32)
        else:
            reject = p.max_distance_frac * table.min_separation
            self._tolerance = np.full(table.chroma_by_region.shape[:2], reject, np.float32)

    def classify(
        self,
        image_bgr: np.ndarray,
        camera: CameraIntrinsics | CameraModel,
        pos_enu_m: Sequence[float],
        quat_enu_flu_wxyz: Sequence[float],
    ) -> tuple[CellObservation, ...]:
        """Labels of the cells fully in view, in (x, y) order. ``camera`` is the frame's
        camera model (bare intrinsics: an ideal pinhole); the pose is the body's."""
        model = camera_model(camera)
        img = check_frame(image_bgr, model.intrinsics)
        pose = CameraPose.from_body(pos_enu_m, quat_enu_flu_wxyz, self.mount)
        candidates = floor_footprint_cells(self.grid, pose, model)
        p = self.params
        cells, pix = self.sampler.sample(
            candidates, pose, model, p.border_px, p.min_size_px, p.max_view_angle_deg
        )
        if not cells:
            return ()
        samples = img[pix[..., 1], pix[..., 0]]  # (N, S, 3)
        chroma, value = chroma_from_bgr(samples)
        region = self.table.regions_of(cells)
        tab = self.table.chroma_by_region[region]  # (N, K, 2): each cell's table
        tol = self._tolerance[region]  # (N, K)
        d2 = ((chroma[:, :, None, :] - tab[:, None]) ** 2).sum(axis=3)  # (N, S, K)
        score = d2 / (tol * tol)[:, None, :]  # squared distance in tolerances
        nearest = score.argmin(axis=2)
        ok = (value >= p.dark_value) & (
            np.take_along_axis(score, nearest[..., None], 2)[..., 0] <= 1.0
        )
        # a dim achromatic sample is not the lit floor: another vehicle's frame or rotors
        # between the camera and the floor; it may not vote free (it may hide a colour)
        floor_value = float(np.percentile(value[value >= p.dark_value], 90)) if ok.any() else 0.0
        ok &= (nearest != self.table.free_index) | (value >= p.free_value_frac * floor_value)
        k = len(self.table.names)
        votes = np.zeros((len(cells), k), dtype=np.int32)
        rows = np.broadcast_to(np.arange(len(cells))[:, None], nearest.shape)
        np.add.at(votes, (rows[ok], nearest[ok]), 1)
        n = samples.shape[1]
        winner = votes.argmax(axis=1)
        share = votes[np.arange(len(cells)), winner] / n
        avoid_share = (
            votes[:, self._avoid_idx].sum(axis=1) / n
            if len(self._avoid_idx)
            else np.zeros(len(cells))
        )
        # the cell's mean chroma (dark samples left out) under the wash-out model; the
        # free radius grows with the standard error of the mean (noise in dim light)
        lit = value >= p.dark_value
        count = np.maximum(lit.sum(axis=1), 1)
        mean = (chroma * lit[..., None]).sum(axis=1) / count[:, None]
        spread2 = (((chroma - mean[:, None]) ** 2).sum(axis=2) * lit).sum(axis=1)
        std_err = np.sqrt(spread2 / np.maximum(count - 1, 1) / count)
        radius = np.maximum(p.free_radius, 4.0 * std_err)
        uniform = std_err * np.sqrt(count) < p.uniform_std
        seg = washout_labels(mean, tab, self.table.free_index, radius, p.washout_tolerance)
        free = self.table.free_index
        out = []
        for i, cell in enumerate(cells):
            w, sg = int(winner[i]), int(seg[i])
            conf = float(share[i])
            if share[i] < p.min_fraction or (w == free and avoid_share[i] >= p.avoid_veto_fraction):
                label = UNKNOWN
            elif sg == w or not uniform[i]:
                label = self.table.names[w]  # agreement, or a mixed/noisy cell: the votes
            elif w == free and sg >= 0:
                # a uniform cell whose samples vote free, but whose mean lies on the way to
                # a colour: a washed-out colour (room light), not the free floor
                label = self.table.names[sg]
                conf = 0.5 * conf
            else:
                label = UNKNOWN
            out.append(CellObservation(cell=cell, label=label, confidence=conf))
        return tuple(out)


def classify_frame(
    image_bgr: np.ndarray,
    intrinsics: CameraIntrinsics | CameraModel,
    pos_enu_m: Sequence[float],
    quat_enu_flu_wxyz: Sequence[float],
    grid: Grid,
    table: ColorTable,
    params: ClassifierParams | None = None,
) -> tuple[CellObservation, ...]:
    """One-shot form of :meth:`CellClassifier.classify` (builds the sampler each call)."""
    return CellClassifier(grid, table, params).classify(
        image_bgr, intrinsics, pos_enu_m, quat_enu_flu_wxyz
    )
