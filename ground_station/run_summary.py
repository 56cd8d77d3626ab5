"""The summary of a run (``DIR/summary.json``), computed from what was flown.

Design decisions:

* Pure functions of recorded data (served requests, reached cells, the motion-capture
  track, planner times): the same code summarises a live run and a replayed recording.
* Safety is judged on the **motion-capture track** against the **ground truth** of the
  floor (the SITL's FloorTruth timeline; on a real flight, where there is no truth, the
  mission file's avoidance requests with their appearance triggers), never against what the
  planner believed. A violation is an entry of the tracked position into a cell that shows an
  avoidance request at that moment; ``min_distance_to_avoid_m`` is the smallest horizontal
  distance from the tracked position to any such cell (0 inside), ``None`` when no avoidance
  cell was ever present.
* ``visited`` lists the cells the flight interface reported reached (one per decision),
  not raw mocap cell changes, which flicker at cell borders.
* ``served`` lists every request the planner reported served, in order, whatever the
  priorities: a lower-priority request served before a higher one was in sight is served
  like any other (the paper's Sec. V-C: the vehicle serves what it sees, as it sees it).
* ``deferred`` (adaptive planner mode) lists each ``(request, cell)`` that decisions left
  out of the local specification, once, with the latest reason, the first and last time
  and how many decisions deferred it, and whether it was served afterwards.
"""

from __future__ import annotations

import bisect
import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from rhtl.grid import Cell, Grid
from rhtl.messages import FloorTruth, MocapPose
from rhtl.mission import AfterVisit, AtTime, Mission


@dataclass(frozen=True)
class Served:
    request: str
    cell: Cell
    t_s: float


@dataclass(frozen=True)
class Deferral:
    """A service request in sight that one decision left out of φ_l, and why."""

    request: str
    cell: Cell
    why: str
    t_s: float


@dataclass(frozen=True)
class Visit:
    cell: Cell
    t_s: float


@dataclass(frozen=True)
class AvoidTimeline:
    """Which cells show an avoidance request, as a step function of mission time."""

    times_s: tuple[float, ...]
    cells: tuple[frozenset[Cell], ...]

    def at(self, t_s: float) -> frozenset[Cell]:
        i = bisect.bisect_right(self.times_s, t_s) - 1
        return self.cells[i] if i >= 0 else frozenset()

    @property
    def ever(self) -> frozenset[Cell]:
        return frozenset().union(*self.cells) if self.cells else frozenset()


def avoid_timeline_from_floor(floor: Iterable[FloorTruth], avoid: Iterable[str]) -> AvoidTimeline:
    """The avoidance cells over time from the SITL's ground-truth messages."""
    names = set(avoid)
    items = sorted(floor, key=lambda f: f.t_s)
    return AvoidTimeline(
        times_s=tuple(f.t_s for f in items),
        cells=tuple(frozenset(c for c, lab in f.labels if lab in names) for f in items),
    )


def avoid_timeline_from_mission(
    mission: Mission, visited: Sequence[Visit], t0_s: float = 0.0
) -> AvoidTimeline:
    """The avoidance cells over time as the mission file schedules them (real flights).
    ``at_s`` counts from ``t0_s`` (take-off); ``after_visit`` from the first visit."""
    avoid = set(mission.spec.avoid)
    events: list[tuple[float, Cell]] = []
    first_visit: dict[Cell, float] = {}
    for v in visited:
        first_visit.setdefault(v.cell, v.t_s)
    for d in mission.dynamic:
        if d.request not in avoid:
            continue
        if d.appear is None:
            t = -math.inf
        elif isinstance(d.appear, AtTime):
            t = t0_s + d.appear.t_s
        elif isinstance(d.appear, AfterVisit):
            if d.appear.cell not in first_visit:
                continue
            t = first_visit[d.appear.cell]
        else:  # at_step means nothing in flight
            continue
        events.extend((t, c) for c in d.cells)
    events.sort()
    times: list[float] = []
    cells: list[frozenset[Cell]] = []
    current: set[Cell] = set()
    for t, c in events:
        current.add(c)
        if times and times[-1] == t:
            cells[-1] = frozenset(current)
        else:
            times.append(t)
            cells.append(frozenset(current))
    return AvoidTimeline(tuple(times), tuple(cells))


def track_safety(
    grid: Grid, track: Iterable[MocapPose], timeline: AvoidTimeline
) -> tuple[list[dict[str, Any]], float | None]:
    """(violations, min_distance_to_avoid_m) of a motion-capture track. A violation is
    ``{"cell": [x, y], "t_s"}`` each time the track enters an avoidance cell."""
    violations: list[dict[str, Any]] = []
    min_d: float | None = None
    inside_prev: Cell | None = None
    for p in track:
        east, north = p.pos_enu_m[0], p.pos_enu_m[1]
        active = timeline.at(p.t_s)
        if not active:
            inside_prev = None
            continue
        here = grid.cell_at_enu_m(east, north)
        inside = here if here in active else None
        if inside is not None and inside != inside_prev:
            violations.append({"cell": list(inside), "t_s": round(p.t_s, 3)})
        inside_prev = inside
        d = (
            0.0
            if inside is not None
            else min(grid.distance_to_cell_m(c, east, north) for c in active)
        )
        min_d = d if min_d is None else min(min_d, d)
    return violations, min_d


def percentiles_ms(values_ms: Sequence[float]) -> dict[str, float | None]:
    """p50, p99 and max (nearest-rank), None when there are no values."""
    if not values_ms:
        return {"p50": None, "p99": None, "max": None}
    v = sorted(values_ms)

    def rank(q: float) -> float:
        return v[min(len(v) - 1, max(0, math.ceil(q * len(v)) - 1))]

    return {"p50": round(rank(0.50), 3), "p99": round(rank(0.99), 3), "max": round(v[-1], 3)}


def deferred_summary(
    deferred: Sequence[Deferral], served: Sequence[Served]
) -> list[dict[str, Any]]:
    """One entry per deferred ``(request, cell)``, in order of first deferral."""
    out: dict[tuple[str, Cell], dict[str, Any]] = {}
    for d in deferred:
        e = out.setdefault(
            (d.request, d.cell),
            {"request": d.request, "cell": list(d.cell), "first_t_s": round(d.t_s, 3)},
        )
        e["why"] = d.why
        e["last_t_s"] = round(d.t_s, 3)
        e["decisions"] = e.get("decisions", 0) + 1
    for (request, cell), e in out.items():
        e["served_after"] = any(
            s.request == request and s.cell == cell and round(s.t_s, 3) >= e["last_t_s"]
            for s in served
        )
    return list(out.values())


def build_summary(
    *,
    mission: Mission,
    served: Sequence[Served],
    visited: Sequence[Visit],
    track: Sequence[MocapPose],
    timeline: AvoidTimeline,
    planner_ms: Sequence[float],
    setpoint_hz: float | None,
    failsafes: Sequence[Any],
    wall_s: float,
    sim_s: float,
    status: str,
    reason: str = "",
    deferred: Sequence[Deferral] = (),
    extra: Mapping[str, Any] | None = None,
) -> dict[str, Any]:
    """The ``summary.json`` document (fields as issue 7 lists them, plus status/reason)."""
    static = set(mission.static_requests)
    violations, min_d = track_safety(mission.grid, track, timeline)
    doc: dict[str, Any] = {
        "mission": mission.name,
        "status": status,
        "reason": reason,
        "served": [
            {"request": s.request, "cell": list(s.cell), "t_s": round(s.t_s, 3)} for s in served
        ],
        "static_word": [s.request for s in served if s.request in static],
        "deferred": deferred_summary(deferred, served),
        "visited": [{"cell": list(v.cell), "t_s": round(v.t_s, 3)} for v in visited],
        "violations": violations,
        "min_distance_to_avoid_m": None if min_d is None else round(min_d, 4),
        "planner_ms": percentiles_ms(planner_ms),
        "setpoint_hz": None if setpoint_hz is None else round(setpoint_hz, 2),
        "failsafes": list(failsafes),
        "wall_s": round(wall_s, 3),
        "sim_s": round(sim_s, 3),
    }
    if extra:
        doc.update(extra)
    return doc


def flight_stats(flight: Any) -> tuple[float | None, list[Any]]:
    """(setpoint_hz, failsafes) as a flight interface last reported them (its ``stats``, a
    dict or an object, or a method returning one); ``(None, [])`` without any."""
    stats = getattr(flight, "stats", None) if flight is not None else None
    if stats is None:
        return None, []
    if callable(stats):
        stats = stats()
    get = stats.get if isinstance(stats, dict) else lambda k, d=None: getattr(stats, k, d)
    hz = get("setpoint_hz", None)
    failsafes = get("failsafes", []) or []
    return (None if hz is None else float(hz)), [
        f if isinstance(f, dict | str) else str(f) for f in failsafes
    ]
