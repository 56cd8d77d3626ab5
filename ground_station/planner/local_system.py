"""The local transition system U of Alg. 1: the motion of the vehicle inside its sensing
window, labelled with the dynamic requests sensed there, plus the blocking ``end`` state.

Design decisions (where the paper is loose, the issue's rules):

* The window is o × p cells centred on the vehicle (o along x, p along y; the paper's
  line 1 writes p for both), clipped to the grid.
* Line 3-4: the static cells (states of T) other than ``c_next`` are removed, and
  ``c_cur`` is kept while the vehicle is still on it.
* Cells sensed as "unknown" are removed too (treated as avoided, conservatively), except
  the vehicle's own cell, which it occupies whatever the camera says.
* Moves are to the four facet neighbours and staying in place (legal, weight 1).
* A cell with no request carries the empty label; ``end`` carries ``{end}``.
* Lines 9-11: if ``c_next`` is in U only it leads to ``end``; otherwise every cell of the
  outer ring of the window, clipped to the grid, that is still in U does.
* The per-step part that does not depend on ``(c_cur, c_next)`` is a :class:`Window`,
  built once per step and shared by every ``g_next`` (Alg. 3 line 12).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from functools import lru_cache

from rhtl.grid import Cell, Grid

EMPTY: frozenset[str] = frozenset()


@dataclass(frozen=True)
class Window:
    """The sensing window at one step, with static cells and unknown cells removed."""

    center: Cell
    half: tuple[int, int]  # (o - 1) / 2, (p - 1) / 2
    all_cells: frozenset[Cell]  # clipped window
    free_cells: frozenset[Cell]  # minus static cells and unknown cells (center kept)
    labels: Mapping[Cell, frozenset[str]]  # non-empty dynamic labels of window cells
    ring: tuple[Cell, ...]  # outer ring clipped to the grid, minus removed cells
    order: tuple[Cell, ...] = ()  # all_cells in a fixed order (for integer indexing)
    index: Mapping[Cell, int] = field(default_factory=dict)  # cell -> position in order
    nbrs: tuple[tuple[int, ...], ...] = ()  # facet neighbours in order south, west, north, east
    blocked: frozenset[Cell] = frozenset()  # held by other vehicles this decision (a fleet)

    def contains(self, cell: Cell) -> bool:
        return cell in self.all_cells


@dataclass(frozen=True)
class LocalSystem:
    init: Cell
    cells: frozenset[Cell]
    labels: Mapping[Cell, frozenset[str]]  # cells absent here carry the empty label
    end_cells: tuple[Cell, ...]
    window: Window | None = None  # the window it was cut from (for the search's indexing)

    def label(self, cell: Cell) -> frozenset[str]:
        return self.labels.get(cell, EMPTY)

    def props(self) -> frozenset[str]:
        """Π_U without ``end``: the dynamic requests labelling some state of U."""
        out: set[str] = set()
        for c, lab in self.labels.items():
            if c in self.cells:
                out |= lab
        return frozenset(out)


@lru_cache(maxsize=8192)
def _geometry(center: Cell, sensing: tuple[int, int], grid: Grid):
    """The parts of a window that depend only on where it is: cells, integer indexing,
    facet neighbours (S, W, N, E) and the outer ring clipped to the grid."""
    hx, hy = sensing[0] // 2, sensing[1] // 2
    cx, cy = center
    x0, y0, x1, y1 = grid.window_bounds(center, sensing)
    ny = y1 - y0 + 1
    order = grid.window(center, sensing)
    index = {c: i for i, c in enumerate(order)}
    nbrs = []
    for i, (x, y) in enumerate(order):
        out = []
        if y > y0:
            out.append(i - 1)  # south
        if x > x0:
            out.append(i - ny)  # west
        if y < y1:
            out.append(i + 1)  # north
        if x < x1:
            out.append(i + ny)  # east
        nbrs.append(tuple(out))
    ring = tuple(sorted(c for c in order if abs(c[0] - cx) == hx or abs(c[1] - cy) == hy))
    return (hx, hy), frozenset(order), order, index, tuple(nbrs), ring


def build_window(
    center: Cell,
    sensing: tuple[int, int],
    grid: Grid,
    static_cells: frozenset[Cell],
    dynamic_labels: Mapping[Cell, str],
    unknown_cells: frozenset[Cell],
    blocked_cells: frozenset[Cell] = frozenset(),
) -> Window:
    """The per-step part of Alg. 1 (lines 1-3, 7 and the ring of line 11). ``blocked_cells``
    (a fleet: the cells other vehicles occupy or have committed to) are removed like unknown
    cells, static cells among them included (:func:`build_local_system`)."""
    half, all_cells, order, index, nbrs, ring_all = _geometry(center, tuple(sensing), grid)
    blocked = (blocked_cells & all_cells) - {center}
    removed = (static_cells | unknown_cells | blocked) & all_cells
    free = all_cells - removed
    if center not in static_cells:
        free = free | {center}
    labels = {c: frozenset({r}) for c, r in dynamic_labels.items() if c in all_cells}
    ring = tuple(c for c in ring_all if c in free) if removed else ring_all
    return Window(
        center=center,
        half=half,
        all_cells=all_cells,
        free_cells=free,
        labels=labels,
        ring=ring,
        order=order,
        index=index,
        nbrs=nbrs,
        blocked=blocked,
    )


def build_local_system(window: Window, c_cur: Cell, c_next: Cell) -> LocalSystem:
    """Alg. 1 for the pair ``(c_cur, c_next)`` of T states the vehicle moves between.

    A fleet: when ``c_next`` is in the window but blocked (another vehicle is on it or
    has committed to it), it stays out of U and the plan ends at its facet neighbours in
    U instead of the ring: the vehicle waits at the door rather than wandering off (the
    ring, as in line 11, only if no neighbour is in U)."""
    cells = set(window.free_cells)
    blocked_target = c_next in window.blocked
    if window.contains(c_next) and not blocked_target:
        cells.add(c_next)
    if window.center == c_cur:
        cells.add(c_cur)  # line 4: the vehicle has not left c_cur yet
    if c_next in cells:
        end_cells: tuple[Cell, ...] = (c_next,)
    elif blocked_target:
        x, y = c_next
        doors = [c for c in ((x, y - 1), (x - 1, y), (x, y + 1), (x + 1, y)) if c in cells]
        end_cells = tuple(doors) if doors else window.ring
    else:
        end_cells = window.ring
    return LocalSystem(
        init=window.center,
        cells=frozenset(cells),
        labels=window.labels,
        end_cells=end_cells,
        window=window,
    )
