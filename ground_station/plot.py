"""Plots of a mission's grid, its requests in the paper's colours, and a path or a flown
track (the ``--plot`` of ``rhtl plan`` and the trajectory.png of ``rhtl run``).

Design decisions:

* Drawn in the motion-capture ENU frame, in metres, so a planned cell path and a flown
  track share axes; cells come from :class:`~rhtl.mission.Grid`.
* Colours come from ``mission.color_table`` (the paper's projector colours unless the
  mission overrides them). Static cells are filled; dynamic requests are filled when
  ``sensed`` says they were seen, otherwise drawn as outlines of where the
  mission schedules them.
* Uses matplotlib's object API with the Agg canvas directly (no pyplot, no global
  backend switch, no import-time side effects).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

from rhtl.grid import Cell
from rhtl.mission import Mission

# one colour per vehicle: dark, saturated, and far from the projector palette's light fills
VEHICLE_COLORS = ("#1f1f7a", "#7a1f1f", "#1f5f1f", "#6a1f6a", "#5a4a00", "#00505a", "#333333")


def _rgb01(rgb: tuple[int, int, int]) -> tuple[float, float, float]:
    return (rgb[0] / 255.0, rgb[1] / 255.0, rgb[2] / 255.0)


def plot_trajectory(
    mission: Mission,
    out_png: str | Path,
    cells: Sequence[Cell] = (),
    track_enu_m: Sequence[tuple[float, float]] | None = None,
    sensed: Mapping[Cell, str] | None = None,
    title: str | None = None,
    dpi: int = 120,
    vehicle_cells: Mapping[str, Sequence[Cell]] | None = None,
    vehicle_tracks_enu_m: Mapping[str, Sequence[tuple[float, float]]] | None = None,
) -> Path:
    """Write a PNG of the grid with requests, the cell path ``cells`` (cell centres,
    dashed) and the flown ``track_enu_m`` (black). ``sensed`` maps cells to the dynamic
    requests to draw filled (e.g. everything sensed during the run); without it every
    scheduled dynamic request is drawn as an outline. A fleet: ``vehicle_cells`` and
    ``vehicle_tracks_enu_m`` draw each vehicle's cell path (dashed) and flown track in its
    own colour (:data:`VEHICLE_COLORS`, none of them a request's). Returns the path written."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    from matplotlib.patches import Patch, Rectangle

    grid = mission.grid
    colors = mission.color_table
    free_rgb = _rgb01(colors.get("free", (235, 235, 235)))
    gx, gy = grid.size
    fig = Figure(figsize=(max(4.0, 0.45 * gx + 1.5), max(4.0, 0.45 * gy + 1.0)))
    FigureCanvasAgg(fig)
    ax = fig.add_subplot(1, 1, 1)
    for cell in grid.cells():
        x0, y0, x1, y1 = grid.bounds_enu_m(cell)
        ax.add_patch(
            Rectangle((x0, y0), x1 - x0, y1 - y0, facecolor=free_rgb, edgecolor="0.6", lw=0.4)
        )
    used: dict[str, str] = {}
    for name, cs in mission.static:
        for cell in cs:
            _fill(ax, Rectangle, grid.bounds_enu_m(cell), _rgb01(colors[name]))
        used[name] = "static"
    scheduled: dict[Cell, str] = {}
    for d in mission.dynamic:
        for c in d.cells:
            scheduled[c] = d.request
    if sensed is not None:
        for c, r in sensed.items():
            if r in colors:
                _fill(ax, Rectangle, grid.bounds_enu_m(c), _rgb01(colors[r]))
                used.setdefault(r, "dynamic")
    else:
        for c, r in scheduled.items():
            x0, y0, x1, y1 = grid.bounds_enu_m(c)
            ax.add_patch(
                Rectangle(
                    (x0, y0),
                    x1 - x0,
                    y1 - y0,
                    facecolor=(*_rgb01(colors[r]), 0.55),
                    edgecolor=_rgb01(colors[r]),
                    lw=1.5,
                )
            )
            used.setdefault(r, "dynamic")
    if cells:
        pts = [grid.center_enu_m(c) for c in cells]
        ax.plot(
            [p[0] for p in pts],
            [p[1] for p in pts],
            ls="--",
            color="0.15",
            lw=1.2,
            alpha=0.8,
            label="cell path",
        )
        ax.plot([pts[0][0]], [pts[0][1]], marker="o", color="black", ms=7, label="start")
        ax.plot(
            [pts[-1][0]], [pts[-1][1]], marker="s", color="black", ms=6, mfc="none", label="end"
        )
    if track_enu_m:
        ax.plot(
            [p[0] for p in track_enu_m],
            [p[1] for p in track_enu_m],
            color="black",
            lw=1.6,
            label="flown track",
        )
    names = sorted(set(vehicle_cells or {}) | set(vehicle_tracks_enu_m or {}))
    for i, name in enumerate(names):
        colour = VEHICLE_COLORS[i % len(VEHICLE_COLORS)]
        vc = (vehicle_cells or {}).get(name) or ()
        if vc:
            pts = [grid.center_enu_m(c) for c in vc]
            ax.plot(
                [p[0] for p in pts],
                [p[1] for p in pts],
                ls="--",
                color=colour,
                lw=1.0,
                alpha=0.7,
                label=f"{name} cells",
            )
            ax.plot([pts[0][0]], [pts[0][1]], marker="o", color=colour, ms=7)
        vt = (vehicle_tracks_enu_m or {}).get(name) or ()
        if vt:
            ax.plot(
                [p[0] for p in vt], [p[1] for p in vt], color=colour, lw=1.6, label=f"{name} track"
            )
    east_min, north_min, east_max, north_max = grid.extent_enu_m()
    ax.set_xlim(east_min, east_max)
    ax.set_ylim(north_min, north_max)
    ax.set_aspect("equal")
    ax.set_xlabel("east (m)")
    ax.set_ylabel("north (m)")
    ax.set_title(title or mission.name, fontsize=10)
    handles = [Patch(facecolor=_rgb01(colors[n]), label=n) for n in used]
    line_handles, _ = ax.get_legend_handles_labels()
    ax.legend(
        handles=handles + line_handles, loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8
    )
    fig.tight_layout()
    out = Path(out_png)
    fig.savefig(out, dpi=dpi, bbox_inches="tight")
    return out


def _fill(ax, rectangle, bounds, rgb) -> None:
    x0, y0, x1, y1 = bounds
    ax.add_patch(rectangle((x0, y0), x1 - x0, y1 - y0, facecolor=rgb, edgecolor="0.3", lw=0.6))
