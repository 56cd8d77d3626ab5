"""Colour calibration: learn what the camera sees of the floor and of every projector colour
from frames of a known layout, and write the ``[colors]`` table the classifier then uses.

The pure core of ``rhtl vision calibrate`` (:mod:`vision.calibrate_cli` does the I/O).
Frames go in with the body pose at exposure and the layout (cell -> label, ``free``
elsewhere); every cell fully in view is sampled on an 8 x 8 lattice of its inner region
(25 % margin, away from grid lines and the blur and pose error across them) through the
mission's camera model, and its lit samples (HSV value >= ``dark_value``) are filed under
(projector region, label).

**Appearance.** Per (region, label): the samples whose chroma lies within three times the
80th-percentile distance of the bucket's median chroma (a robust trim: a misplaced pose
or a shadow does not move the estimate) give the mean colour ``seen``, and the 99.5th
percentile of their chroma distances to it the ``spread``.

**Tolerance.** The classifier accepts a pixel for a label within that label's
``tolerance``, so two labels' discs must not touch, nor a disc touch the wash-out band of
another colour (:func:`rhtl.colors.check_camera_colors`). Each constraint of distance c
between labels i and j is split half-way, unless one side needs more to cover 1.25 times
its spread; a label's tolerance is the smallest of its shares (times 0.98), so it is as
wide as separation allows: robust to lighting the calibration did not see. When
1.25 (spread_i + spread_j) exceeds c the labels are not separable and calibration fails
naming them.

**Regions.** A label not shown in a region (``[[colors.region]]``) is estimated there by
the projectors' white points (von Kries): ``seen_r = seen_m * free_r / free_m`` per channel
from a region m where it was seen, with its spread; every region needs free cells in
view. Regions come from the mission; when the free floor's appearance varies across cells
of one region by more than half its tolerance, :attr:`Calibration.warnings` says so (two
projectors with different white points: declare regions).
"""

from __future__ import annotations

import datetime as _dt
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np

from rhtl.camera_model import CameraModel
from rhtl.colors import (
    FREE,
    Appearance,
    ColorRegion,
    MissionColors,
    check_camera_colors,
    chroma_value_from_rgb,
    hex_rgb,
    segment_distance,
)
from rhtl.grid import Cell
from rhtl.mission import RGB, Mission
from vision.errors import VisionError
from vision.projection import CameraPose, CellSampler, floor_footprint_cells

MIN_SAMPLES = 200
SPREAD_QUANTILE = 99.5
COVER = 1.25
SHRINK = 0.98
OUTSIDE = "outside every region"


class CalibrationError(VisionError, ValueError):
    """The frames cannot calibrate the colours; ``str()`` says what is missing and why."""


def initial_layout(mission: Mission) -> dict[Cell, str]:
    """What the floor shows before the mission starts: the static requests and the dynamic
    ones present from the start (no trigger)."""
    layout = dict(mission.static_label)
    for d in mission.dynamic:
        if d.appear is None:
            for c in d.cells:
                layout[c] = d.request
    return layout


@dataclass
class _Bucket:
    rgb: list[np.ndarray] = field(default_factory=list)
    cell_means: list[tuple[Cell, np.ndarray]] = field(default_factory=list)
    views: int = 0

    @property
    def count(self) -> int:
        return sum(len(a) for a in self.rgb)


@dataclass(frozen=True)
class LabelFit:
    label: str
    region: str
    seen_rgb: RGB
    spread: float
    tolerance: float
    samples: int
    views: int
    estimated_from: str | None = None  # region whose appearance was carried over


@dataclass(frozen=True)
class Calibration:
    colors: MissionColors
    fits: tuple[LabelFit, ...]
    frames: int
    warnings: tuple[str, ...]


class ColorCalibrator:
    """Accumulates samples of frames of a known layout; :meth:`fit` gives the table."""

    def __init__(
        self,
        mission: Mission,
        layout: Mapping[Cell, str] | None = None,
        dark_value: float = 30.0,
        max_view_angle_deg: float = 65.0,
    ) -> None:
        self.mission = mission
        self.layout = dict(initial_layout(mission) if layout is None else layout)
        labels = set(mission.color_table)
        for cell, label in self.layout.items():
            if label not in labels:
                raise CalibrationError(
                    f"layout: cell {list(cell)} shows {label!r}, which is not a label of "
                    f"{mission.source} (expected one of: {', '.join(mission.color_table)})"
                )
        self.dark_value = dark_value
        self.max_view_angle_deg = max_view_angle_deg
        self.sampler = CellSampler(mission.grid, samples_per_side=8, margin_frac=0.25)
        self.regions: tuple[ColorRegion | None, ...] = (None, *mission.colors.regions)
        self._buckets: dict[tuple[int, str], _Bucket] = {}
        self.frames = 0

    def _region_index(self, cell: Cell) -> int:
        for i, r in enumerate(self.regions[1:], start=1):
            assert r is not None
            if r.contains(cell):
                return i
        return 0

    def add_frame(
        self,
        image_bgr: np.ndarray,
        camera: CameraModel,
        pos_enu_m: Sequence[float],
        quat_enu_flu_wxyz: Sequence[float],
    ) -> int:
        """Sample one frame; returns the number of cells used."""
        if image_bgr.shape != (camera.height, camera.width, 3):
            raise CalibrationError(
                f"frame of shape {image_bgr.shape} does not match the camera's "
                f"{camera.width}x{camera.height}"
            )
        pose = CameraPose.from_body(pos_enu_m, quat_enu_flu_wxyz, self.mission.camera.mount)
        candidates = floor_footprint_cells(self.mission.grid, pose, camera)
        cells, pix = self.sampler.sample(
            candidates, pose, camera, max_view_angle_deg=self.max_view_angle_deg
        )
        self.frames += 1
        for cell, p in zip(cells, pix, strict=True):
            rgb = image_bgr[p[:, 1], p[:, 0]][:, ::-1].astype(np.float32)
            _, value = chroma_value_from_rgb(rgb)
            lit = rgb[value >= self.dark_value]
            if len(lit) < len(rgb) // 2:
                continue
            key = (self._region_index(cell), self.layout.get(cell, FREE))
            b = self._buckets.setdefault(key, _Bucket())
            b.rgb.append(lit)
            b.cell_means.append((cell, lit.mean(axis=0)))
            b.views += 1
        return len(cells)

    # ------------------------------------------------------------------ fitting
    def fit(self) -> Calibration:
        names = list(self.mission.color_table)
        region_names = [r.name if r is not None else OUTSIDE for r in self.regions]
        measured: dict[tuple[int, str], tuple[np.ndarray, float, int, int]] = {}
        for key, b in self._buckets.items():
            if b.count >= MIN_SAMPLES:
                measured[key] = (*_appearance(np.concatenate(b.rgb)), b.count, b.views)
        free_rgb: dict[int, np.ndarray] = {}
        for r in range(len(self.regions)):
            if (r, FREE) not in measured and self._region_cells(r):
                raise CalibrationError(
                    f"{self._where(region_names[r])}: no free cell seen in enough frames "
                    f"({self._count(r, FREE)} samples, {MIN_SAMPLES} needed): the white point of "
                    "its projector is unknown; fly over it longer"
                )
            if (r, FREE) in measured:
                free_rgb[r] = measured[(r, FREE)][0]
        seen: dict[tuple[int, str], tuple[np.ndarray, float, int, int, str | None]] = {}
        for r in range(len(self.regions)):
            if r not in free_rgb:
                continue  # a region without cells (nothing to classify there)
            for name in names:
                if (r, name) in measured:
                    seen[(r, name)] = (*measured[(r, name)], None)
                    continue
                donors = [m for m in free_rgb if (m, name) in measured]
                if not donors:
                    shown = sorted({n for (_, n) in measured})
                    raise CalibrationError(
                        f"label {name!r} was not seen in enough frames anywhere "
                        f"({sum(self._count(m, name) for m in range(len(self.regions)))} samples, "
                        f"{MIN_SAMPLES} needed; seen: {', '.join(shown) or 'nothing'}): put it in "
                        "the layout (--layout) and fly over it"
                    )
                m = donors[0]
                rgb, spread, _, _ = measured[(m, name)]
                carried = np.clip(rgb * free_rgb[r] / np.maximum(free_rgb[m], 1.0), 0.0, 255.0)
                seen[(r, name)] = (carried, spread, 0, 0, region_names[m])
        fits: list[LabelFit] = []
        by_region: dict[int, dict[str, Appearance]] = {}
        for r in sorted({r for r, _ in seen}):
            rgb_by = {label: seen[(r, label)][0] for label in names}
            spread_by = {label: seen[(r, label)][1] for label in names}
            tol = _tolerances(names, rgb_by, spread_by, self._where(region_names[r]))
            by_region[r] = {}
            for label in names:
                srgb = _rgb8(rgb_by[label])
                by_region[r][label] = Appearance(seen_rgb=srgb, tolerance=tol[label])
                _, _, count, n_views, donor = seen[(r, label)]
                fits.append(
                    LabelFit(
                        label,
                        region_names[r],
                        srgb,
                        spread_by[label],
                        tol[label],
                        count,
                        n_views,
                        donor,
                    )
                )
        outside = tuple(by_region.get(0, {}).items())
        regions = tuple(
            ColorRegion(
                name=reg.name,
                cell_min=reg.cell_min,
                cell_max=reg.cell_max,
                seen=tuple(by_region.get(i, {}).items()),
            )
            for i, reg in enumerate(self.regions[1:], start=1)
            if reg is not None
        )
        colors = MissionColors(nominal=self.mission.colors.nominal, seen=outside, regions=regions)
        if not outside:  # everything seen lies in regions: the outside takes the first region's
            first = next(r for r in regions if r.seen)
            colors = MissionColors(nominal=colors.nominal, seen=first.seen, regions=regions)
        check_camera_colors(colors, self.mission.source)
        return Calibration(
            colors=colors, fits=tuple(fits), frames=self.frames, warnings=self._variation(by_region)
        )

    def _variation(self, by_region: Mapping[int, Mapping[str, Appearance]]) -> tuple[str, ...]:
        out = []
        for (r, label), b in sorted(self._buckets.items()):
            if label != FREE or r not in by_region or len(b.cell_means) < 2:
                continue
            means = np.array([m for _, m in b.cell_means])
            chroma, _ = chroma_value_from_rgb(means)
            centre = np.median(chroma, axis=0)
            d = np.linalg.norm(chroma - centre, axis=1)
            tol = by_region[r][FREE].tolerance
            if float(d.max()) > 0.5 * tol:
                cell = b.cell_means[int(d.argmax())][0]
                name = self.regions[r].name if self.regions[r] is not None else OUTSIDE  # type: ignore[union-attr]
                out.append(
                    f"the free floor's colour varies {self._where(name)} (cell {list(cell)} is "
                    f"{d.max():.2f} from the median, tolerance {tol:.2f}): projectors with "
                    "different white points? declare [[colors.region]] rectangles"
                )
        return tuple(out)

    def _region_cells(self, r: int) -> bool:
        return r == 0 or self.regions[r] is not None

    def _count(self, r: int, label: str) -> int:
        b = self._buckets.get((r, label))
        return b.count if b else 0

    @staticmethod
    def _where(region: str) -> str:
        return region if region == OUTSIDE else f"region '{region}'"


def _appearance(rgb: np.ndarray) -> tuple[np.ndarray, float]:
    """Robust mean colour and spread (see the module docstring) of samples (N, 3)."""
    chroma, _ = chroma_value_from_rgb(rgb)
    median = np.median(chroma, axis=0)
    d = np.linalg.norm(chroma - median, axis=1)
    keep = d <= max(3.0 * float(np.percentile(d, 80)), 1e-3)
    mean = rgb[keep].mean(axis=0)
    c_mean, _ = chroma_value_from_rgb(mean)
    spread = float(np.percentile(np.linalg.norm(chroma[keep] - c_mean, axis=1), SPREAD_QUANTILE))
    return mean, spread


def _rgb8(rgb: np.ndarray) -> RGB:
    r, g, b = (round(float(c)) for c in np.clip(rgb, 0, 255))
    return (r, g, b)


def _tolerances(
    names: Sequence[str], rgb: Mapping[str, np.ndarray], spread: Mapping[str, float], where: str
) -> dict[str, float]:
    chroma = {n: chroma_value_from_rgb(_rgb8(rgb[n]))[0] for n in names}
    tol = {n: 1.0 for n in names}

    def share(i: str, j: str, c: float, what: str) -> None:
        need_i, need_j = COVER * spread[i], COVER * spread[j]
        if need_i + need_j > c:
            raise CalibrationError(
                f"{where}: {i!r} and {j!r} are not separable by hue and saturation ({what} "
                f"{c:.2f}, their pixels spread {spread[i]:.2f} and {spread[j]:.2f}): choose "
                "projector colours further apart, or more light on the floor"
            )
        t_i = max(c / 2.0, need_i) if need_j <= c / 2.0 else c - need_j
        t_j = c - t_i
        tol[i] = min(tol[i], SHRINK * t_i)
        tol[j] = min(tol[j], SHRINK * t_j)

    for a in range(len(names)):
        for b in range(a + 1, len(names)):
            i, j = names[a], names[b]
            share(i, j, float(np.linalg.norm(chroma[i] - chroma[j])), "distance")
    if FREE in names:
        for i in names:
            for j in names:
                if FREE in (i, j) or i == j:
                    continue
                c = segment_distance(chroma[j], chroma[FREE], chroma[i])
                share(i, j, c, f"distance of {j!r} from the wash-out line to")
    return {n: round(min(tol[n], 1.0) - 5e-4, 3) for n in names}


# ----------------------------------------------------------------------------- output


def colors_toml(cal: Calibration, mission: Mission, origin: str) -> str:
    """The ``[colors]`` table (and ``[[colors.region]]``s) as TOML text, with comments."""
    now = _dt.datetime.now(_dt.timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
    by = {(f.region, f.label): f for f in cal.fits}
    outside = {n for n, _ in cal.colors.seen}
    lines = [
        f"# rhtl vision calibrate: {cal.frames} frames ({origin}) of {mission.source}, {now}",
        "# rgb: the projector colour; seen: the mean colour the camera saw; tolerance: the",
        "# hue/saturation (chroma) distance accepted around it; spread: the 99.5th percentile",
        "# distance of the calibration pixels. Name this file at the top of the mission,",
        '# before any [table]: colors = "FILE".',
        "[colors]",
    ]
    region0 = OUTSIDE if (OUTSIDE, FREE) in by else cal.colors.regions[0].name
    for name, rgb in cal.colors.nominal:
        f = by.get((region0, name))
        if name in outside and f is not None:
            a = dict(cal.colors.seen)[name]
            lines.append(
                f'{name} = {{ rgb = "{hex_rgb(rgb)}", seen = "{hex_rgb(a.seen_rgb)}", '
                f"tolerance = {a.tolerance:g} }}  # {_note(f)}"
            )
        else:
            lines.append(f'{name} = "{hex_rgb(rgb)}"')
    for region in cal.colors.regions:
        lines += [
            "",
            "[[colors.region]]",
            f'name = "{region.name}"',
            f"cells = [{list(region.cell_min)}, {list(region.cell_max)}]",
        ]
        for name, a in region.seen:
            f = by[(region.name, name)]
            lines.append(
                f'{name} = {{ seen = "{hex_rgb(a.seen_rgb)}", tolerance = {a.tolerance:g} }}'
                f"  # {_note(f)}"
            )
    return "\n".join(lines) + "\n"


def _note(f: LabelFit) -> str:
    if f.estimated_from is not None:
        return f"spread {f.spread:.3f}; not in view here: estimated from {f.estimated_from} by the white point"
    return f"spread {f.spread:.3f}, {f.samples} pixels in {f.views} cell views"
