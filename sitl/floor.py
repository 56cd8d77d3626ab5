"""The projected floor of the SITL: which request each grid cell shows, as time passes.

This replaces the paper's four projectors (Sec. V-A): static requests are always shown;
dynamic requests appear following the mission's ``[[dynamic]]`` table and dynamic
*service* requests disappear once serviced. The floor is pure state driven by
:meth:`Floor.update` with the simulated time and the vehicle's true position; it opens
no sockets and reads no clock.

Definitions (stated here because the rest of the stack relies on them):

* **At flight altitude**: the vehicle's ENU height ``z`` is at least half the mission
  altitude (``mission.vehicle.altitude_m / 2``). Taking off over a cell or standing on it
  does not count.
* **Visit**: the vehicle's ENU ``(x, y)`` lies inside the cell (``Grid.cell_at_enu_m``)
  while at flight altitude, at one call of :meth:`Floor.update`.
* ``appear = None``: shown from the start. ``AtTime(t)``: shown from the first update with
  ``t_s >= t`` (the SITL's simulated time). ``AfterVisit(c)``: shown from the first update
  *after* the one at which the vehicle first visits ``c`` (the paper's "from the step after
  the vehicle first reaches c"). ``AtStep`` counts planner steps, which mean nothing in
  flight: it is refused with :class:`FloorError` naming the ``[[dynamic]]`` entry.
* A dynamic service request (its name in ``mission.spec.service``) disappears at the first
  update, after it appeared, at which the vehicle visits its cell. Each ``[[dynamic]]``
  entry appears once; once serviced a cell stays free (unless another entry puts a request
  there later). Avoidance requests stay for ever.
* Two dynamic requests shown on one cell at once: an avoidance request wins over a service
  request (a projector shows one colour; the safe one), otherwise the later entry wins.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Sequence

from rhtl.grid import Cell
from rhtl.messages import FloorTruth
from rhtl.mission import AfterVisit, AtStep, AtTime, Mission
from sitl.errors import SitlError

log = logging.getLogger(__name__)


class FloorError(SitlError, ValueError):
    """The mission's floor schedule cannot be shown in flight."""


class Floor:
    """Labels of the projected floor over time (see the module docstring)."""

    def __init__(self, mission: Mission) -> None:
        self.mission = mission
        self._altitude_threshold_m = 0.5 * mission.vehicle.altitude_m
        for i, entry in enumerate(mission.dynamic):
            if isinstance(entry.appear, AtStep):
                raise FloorError(
                    f"{mission.source}: [[dynamic]] #{i + 1} (request '{entry.request}'): "
                    f"appear = {{ at_step = {entry.appear.step} }} counts planner steps and means "
                    "nothing in flight; use { at_s = t } or { after_visit = [x, y] }"
                )
        self._service = {name for name, _ in mission.spec.service}
        self._avoid = set(mission.spec.avoid)
        self._static = dict(mission.static_label)
        # per [[dynamic]] entry: has it appeared; cells of it still shown
        self._appeared = [False] * len(mission.dynamic)
        self._shown: list[set[Cell]] = [set() for _ in mission.dynamic]
        self._visited: set[Cell] = set()
        self._visited_before_update: set[Cell] = set()
        self._t_s: float | None = None
        # the ground truth of safety: each entry of a vehicle (by its index in the
        # positions given to update_all) into a cell showing an avoidance request, judged on
        # its true position, whatever motion capture says (a biased or forged tracker can
        # hide an entry from the track the runner judges)
        self.avoid_entries: list[tuple[int, Cell, float]] = []
        self._inside: dict[int, Cell | None] = {}
        # and each vehicle's smallest true horizontal distance to a cell showing one (0
        # inside), the margin the fault matrix reports
        self.min_avoid_distance_m: dict[int, float] = {}
        self._refresh_appearances(t_s=0.0, visited_before=set())
        self._labels = self._compute_labels()

    # ------------------------------------------------------------------ queries
    @property
    def altitude_threshold_m(self) -> float:
        """Height (ENU z, metres) from which the vehicle counts as at flight altitude."""
        return self._altitude_threshold_m

    def labels(self) -> dict[Cell, str]:
        """Every non-free cell -> the request it shows now."""
        return dict(self._labels)

    def visited(self) -> frozenset[Cell]:
        """Cells visited at flight altitude so far."""
        return frozenset(self._visited)

    def truth(self, t_s: float) -> FloorTruth:
        """The ground-truth message for time ``t_s`` (cells in sorted order)."""
        return FloorTruth(t_s=t_s, labels=tuple(sorted(self._labels.items())))

    # ------------------------------------------------------------------ update
    def update(self, t_s: float, pos_enu_m: Sequence[float]) -> bool:
        """Advance the floor to time ``t_s`` with the vehicle at ``pos_enu_m``.
        Returns True if any cell's label changed."""
        return self.update_all(t_s, [pos_enu_m])

    def update_all(self, t_s: float, positions_enu_m: Sequence[Sequence[float]]) -> bool:
        """:meth:`update` for a fleet: every vehicle's visit at this update (a request is
        serviced by whichever vehicle visits it; ``after_visit`` fires on any vehicle's)."""
        visited_before = set(self._visited)
        cells = []
        for pos_enu_m in positions_enu_m:
            if float(pos_enu_m[2]) >= self._altitude_threshold_m:
                c = self.mission.grid.cell_at_enu_m(float(pos_enu_m[0]), float(pos_enu_m[1]))
                if c is not None:
                    cells.append(c)
        self._t_s = t_s
        # 1. appearances (AfterVisit uses visits of earlier updates only)
        self._refresh_appearances(t_s, visited_before)
        # 2. services by the current visits
        for cell in cells:
            self._visited.add(cell)
            for i, entry in enumerate(self.mission.dynamic):
                if entry.request in self._service and cell in self._shown[i]:
                    self._shown[i].discard(cell)
                    log.info("t=%.2f s: '%s' at %s serviced", t_s, entry.request, cell)
        new = self._compute_labels()
        changed = new != self._labels
        self._labels = new
        grid = self.mission.grid
        avoid_cells = [c for c, lab in self._labels.items() if lab in self._avoid]
        for k, pos_enu_m in enumerate(positions_enu_m):
            east, north = float(pos_enu_m[0]), float(pos_enu_m[1])
            c = grid.cell_at_enu_m(east, north)
            inside = c if c is not None and self._labels.get(c) in self._avoid else None
            if inside is not None and inside != self._inside.get(k):
                self.avoid_entries.append((k, inside, t_s))
            self._inside[k] = inside
            if avoid_cells:
                d = (
                    0.0
                    if inside is not None
                    else min(grid.distance_to_cell_m(a, east, north) for a in avoid_cells)
                )
                self.min_avoid_distance_m[k] = min(self.min_avoid_distance_m.get(k, math.inf), d)
        return changed

    def min_avoid_distance_of(self, k: int) -> float | None:
        """Vehicle ``k``'s smallest true distance to an avoidance cell (None: none shown)."""
        d = self.min_avoid_distance_m.get(k)
        return None if d is None else round(d, 4)

    def avoid_entries_of(self, k: int) -> list[dict[str, object]]:
        """Vehicle ``k``'s entries into avoidance cells, as ``summary.json`` lists them."""
        return [{"cell": list(c), "t_s": round(t, 3)} for i, c, t in self.avoid_entries if i == k]

    def _refresh_appearances(self, t_s: float, visited_before: set[Cell]) -> None:
        for i, entry in enumerate(self.mission.dynamic):
            if self._appeared[i]:
                continue
            a = entry.appear
            due = (
                a is None
                or (isinstance(a, AtTime) and t_s >= a.t_s)
                or (isinstance(a, AfterVisit) and a.cell in visited_before)
            )
            if due:
                self._appeared[i] = True
                self._shown[i] = set(entry.cells)
                log.info("t=%.2f s: '%s' appears at %s", t_s, entry.request, list(entry.cells))

    def _compute_labels(self) -> dict[Cell, str]:
        out = dict(self._static)
        for i, entry in enumerate(self.mission.dynamic):
            for cell in self._shown[i]:
                current = out.get(cell)
                if (
                    current is not None
                    and current in self._avoid
                    and entry.request not in self._avoid
                ):
                    continue
                out[cell] = entry.request
        return out
