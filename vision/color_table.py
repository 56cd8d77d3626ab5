"""The colour table vision classifies against, built from the mission's ``[colors]``.

The metric is the kernel's (:func:`rhtl.colors.chroma_value_from_rgb`): the HSV chroma
vector ``s (cos h, sin h)``, blind to brightness; the checks that refuse colours a camera
cannot tell apart are the kernel's too (:func:`rhtl.colors.check_camera_colors`), so
``rhtl run`` refuses them before any child starts with the same verdict as here.

A table holds, per label (the requests and ``free``), the chroma the camera is expected to
see and an acceptance radius (``tolerance``), once for the floor outside every projector
region and once per region (``[[colors.region]]``):

* **calibrated** (``rhtl vision calibrate`` wrote ``seen`` and ``tolerance``): the measured
  appearance, so a projector's colour cast (its white point) or a region lit by another
  projector is expected rather than misread;
* **nominal**: the projector colours themselves, with no tolerance (the classifier then
  accepts a pixel within half the table's smallest colour separation, as before).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from rhtl.colors import (
    FREE,
    MissionColors,
    check_camera_colors,
    chroma_value_from_rgb,
    pick_colors,
)
from rhtl.grid import Cell, Grid
from rhtl.mission import RGB, Mission, MissionError

UNKNOWN = "unknown"
# Colour-table errors are mission errors: one line naming the file and the [colors] key.
ColorTableError = MissionError


def chroma_from_bgr(bgr: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Chroma vectors (..., 2) and HSV values (...) in 0..255 of uint8 BGR pixels (..., 3)."""
    return chroma_value_from_rgb(np.asarray(bgr)[..., ::-1])


@dataclass(frozen=True, eq=False)
class ColorTable:
    """Label names (``free`` included), their nominal RGB, and per region (index 0: outside
    every region) the expected chroma (R, K, 2) and tolerance (R, K) or None (nominal)."""

    names: tuple[str, ...]
    rgb: tuple[RGB, ...]
    chroma_by_region: np.ndarray  # (R, K, 2)
    tolerance_by_region: np.ndarray | None  # (R, K), None: not calibrated
    avoid: frozenset[str]
    region_map: np.ndarray | None = None  # (nx, ny) region index of every cell
    source: str = "<table>"

    @classmethod
    def from_mission(cls, mission: Mission) -> ColorTable:
        return cls.from_colors(mission.colors, mission.spec.avoid, mission.source, mission.grid)

    @classmethod
    def from_rgb(
        cls,
        table_rgb: dict[str, RGB],
        avoid: tuple[str, ...] | frozenset[str] = (),
        source: str = "<table>",
    ) -> ColorTable:
        """A nominal table from ``{label: rgb}`` (``free`` required)."""
        if FREE not in table_rgb:
            raise ColorTableError(source, "[colors]", "no colour for the free floor ('free')")
        requests = [n for n in table_rgb if n != FREE]
        colors = pick_colors(requests, table_rgb)
        missing = set(avoid) - set(table_rgb)
        if missing:
            raise ColorTableError(
                source, "[colors]", f"no colour for avoided request(s) {sorted(missing)}"
            )
        return cls.from_colors(colors, tuple(avoid), source, None)

    @classmethod
    def from_colors(
        cls, colors: MissionColors, avoid: tuple[str, ...], source: str, grid: Grid | None
    ) -> ColorTable:
        check_camera_colors(colors, source)
        names = tuple(n for n, _ in colors.nominal)
        rgb = tuple(c for _, c in colors.nominal)
        nominal, _ = chroma_value_from_rgb(np.array(rgb, dtype=np.float32))
        regions = (None, *colors.regions)
        chroma = np.repeat(nominal[None], len(regions), axis=0)
        tolerance = None
        if colors.calibrated:
            tolerance = np.zeros((len(regions), len(names)), dtype=np.float32)
            for r, region in enumerate(regions):
                seen = colors.seen_in(region)
                srgb = np.array([seen[n].seen_rgb for n in names], dtype=np.float32)
                chroma[r], _ = chroma_value_from_rgb(srgb)
                tolerance[r] = [seen[n].tolerance for n in names]
        region_map = None
        if grid is not None and colors.regions:
            region_map = np.zeros(grid.size, dtype=np.intp)
            for r, region in enumerate(colors.regions, start=1):
                (x0, y0), (x1, y1) = region.cell_min, region.cell_max
                region_map[x0 : x1 + 1, y0 : y1 + 1] = r
        return cls(
            names=names,
            rgb=rgb,
            chroma_by_region=chroma.astype(np.float32),
            tolerance_by_region=tolerance,
            avoid=frozenset(avoid),
            region_map=region_map,
            source=source,
        )

    @property
    def chroma(self) -> np.ndarray:
        """Expected chroma (K, 2) outside every region."""
        return self.chroma_by_region[0]

    @property
    def calibrated(self) -> bool:
        return self.tolerance_by_region is not None

    @property
    def free_index(self) -> int:
        return self.names.index(FREE)

    @property
    def min_separation(self) -> float:
        """The smallest chroma distance between two labels of the same region."""
        k = len(self.names)
        d = [
            float(np.linalg.norm(c[i] - c[j]))
            for c in self.chroma_by_region
            for i in range(k)
            for j in range(i + 1, k)
        ]
        return min(d) if d else 2.0

    def regions_of(self, cells: list[Cell]) -> np.ndarray:
        """Region index (N,) of each cell (0: outside every region)."""
        if self.region_map is None or not cells:
            return np.zeros(len(cells), dtype=np.intp)
        arr = np.asarray(cells, dtype=np.intp)
        return self.region_map[arr[:, 0], arr[:, 1]]


def washout_labels(
    chroma: np.ndarray,
    table_chroma: np.ndarray,
    free_index: int,
    free_radius: float | np.ndarray,
    tolerance: float,
) -> np.ndarray:
    """Label indices (N,) of chroma vectors (N, 2) under the wash-out model, -1 for none;
    ``table_chroma`` (N, K, 2) is each vector's table (its cell's region).

    Room light mixed into a projected colour moves its chroma along the segment from the
    free floor's chroma to the pure colour. A vector within ``free_radius`` (a scalar or one
    radius per vector) of the free chroma, or of the segment from it to neutral white (the
    free floor under whiter light than the projector's, or over-exposed: a calibrated
    colour cast fades towards white, never towards a colour), is free; otherwise it takes
    the colour whose segment is nearest, if nearer than ``tolerance``."""
    n, k = table_chroma.shape[:2]
    cf = table_chroma[:, free_index]  # (N, 2)
    rel = chroma - cf
    out = np.full(n, -1, dtype=np.intp)
    white = -cf  # neutral white relative to the free chroma
    s = np.clip((rel * white).sum(axis=1) / np.maximum((white * white).sum(axis=1), 1e-12), 0, 1)
    free = np.linalg.norm(rel - s[:, None] * white, axis=1) < free_radius
    others = np.array([i for i in range(k) if i != free_index], dtype=np.intp)
    if len(others):
        v = table_chroma[:, others] - cf[:, None]  # (N, K', 2)
        t = np.clip(
            (rel[:, None, :] * v).sum(axis=2) / np.maximum((v * v).sum(axis=2), 1e-12), 0.0, 1.0
        )
        d = np.linalg.norm(rel[:, None, :] - t[..., None] * v, axis=2)  # (N, K')
        best = d.argmin(axis=1)
        ok = d[np.arange(n), best] < tolerance
        out[ok] = others[best[ok]]
    out[free] = free_index
    return out
