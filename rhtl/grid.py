"""The grid of cells the paper's environment lives on (Sec. III): cells, their geometry in
the motion-capture ENU frame, and the sensing window.

``Cell`` is ``(x, y)``: column x from the west, row y from the south; c_{0,0} is the
south-west cell. The sensing window has odd sizes (the mission refuses others), so its
half-widths are ``size // 2``.
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from dataclasses import dataclass

Cell = tuple[int, int]


@dataclass(frozen=True)
class Grid:
    """An m x n array of square cells; c_{0,0} is the south-west cell (ENU frame)."""

    size: tuple[int, int]
    cell_m: float = 0.6
    origin_enu_m: tuple[float, float] = (0.0, 0.0)

    def contains(self, cell: Cell) -> bool:
        return 0 <= cell[0] < self.size[0] and 0 <= cell[1] < self.size[1]

    def cells(self) -> Iterator[Cell]:
        for x in range(self.size[0]):
            for y in range(self.size[1]):
                yield (x, y)

    def center_enu_m(self, cell: Cell) -> tuple[float, float]:
        """ENU (east, north) of a cell's centre in metres."""
        return (
            self.origin_enu_m[0] + (cell[0] + 0.5) * self.cell_m,
            self.origin_enu_m[1] + (cell[1] + 0.5) * self.cell_m,
        )

    def bounds_enu_m(self, cell: Cell) -> tuple[float, float, float, float]:
        """(east_min, north_min, east_max, north_max) of a cell in metres."""
        x0 = self.origin_enu_m[0] + cell[0] * self.cell_m
        y0 = self.origin_enu_m[1] + cell[1] * self.cell_m
        return (x0, y0, x0 + self.cell_m, y0 + self.cell_m)

    def distance_to_cell_m(self, cell: Cell, east_m: float, north_m: float) -> float:
        """Horizontal distance in metres from a point to a cell's rectangle (0 inside)."""
        x0, y0, x1, y1 = self.bounds_enu_m(cell)
        return math.hypot(max(x0 - east_m, 0.0, east_m - x1), max(y0 - north_m, 0.0, north_m - y1))

    def extent_enu_m(self) -> tuple[float, float, float, float]:
        """(east_min, north_min, east_max, north_max) of the whole grid in metres."""
        return (
            self.origin_enu_m[0],
            self.origin_enu_m[1],
            self.origin_enu_m[0] + self.size[0] * self.cell_m,
            self.origin_enu_m[1] + self.size[1] * self.cell_m,
        )

    def window_bounds(self, center: Cell, sensing: tuple[int, int]) -> tuple[int, int, int, int]:
        """(x_min, y_min, x_max, y_max), inclusive, of the sensing window of odd size
        ``sensing`` (cells along x, along y) centred at ``center``, clipped to the grid."""
        hx, hy = sensing[0] // 2, sensing[1] // 2
        return (
            max(0, center[0] - hx),
            max(0, center[1] - hy),
            min(self.size[0] - 1, center[0] + hx),
            min(self.size[1] - 1, center[1] + hy),
        )

    def window(self, center: Cell, sensing: tuple[int, int]) -> tuple[Cell, ...]:
        """The cells of the sensing window centred at ``center`` that lie in the grid,
        x-major (all of column x0 from south to north, then x0 + 1, ...)."""
        x0, y0, x1, y1 = self.window_bounds(center, sensing)
        return tuple((x, y) for x in range(x0, x1 + 1) for y in range(y0, y1 + 1))

    def cell_at_enu_m(self, east_m: float, north_m: float) -> Cell | None:
        """The cell under an ENU point, or None outside the grid (or not a point: NaN, inf)."""
        if not (math.isfinite(east_m) and math.isfinite(north_m)):
            return None
        i = math.floor((east_m - self.origin_enu_m[0]) / self.cell_m)
        j = math.floor((north_m - self.origin_enu_m[1]) / self.cell_m)
        cell = (i, j)
        return cell if self.contains(cell) else None
