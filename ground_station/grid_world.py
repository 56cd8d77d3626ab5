"""The world of ``rhtl plan``: the grid floor without physics, with dynamic requests
appearing on the mission's schedule and perfect sensing inside the window.

Design decisions:

* Time is the planner step k (step 0 is the start cell). ``at_step = k`` is present from
  step k on: the decision taken at step k senses it. ``after_visit = c`` is present once
  the vehicle has first reached c: the decision taken on c senses it, as in flight (the
  SITL's floor changes on entry, the planner senses after arrival), so ``rhtl plan``
  and ``rhtl run`` see the same windows.
* ``at_s = t`` is for timed runs. Without a nominal step duration the world refuses such
  a mission (:class:`TimedTriggerError`, the CLI turns it into exit status 2); given
  ``step_s`` it is present from step ``ceil(t / step_s)`` on.
* A dynamic *service* request is served when the vehicle arrives at its cell while the
  request is there (:meth:`GridWorld.visit`, called on arrival, before sensing) and
  disappears ``shown_after_service`` steps later: 1 (default) — the decision taken on
  the cell still sees it, and the next does not; 0 — cleared on entry, as the SITL does;
  more — a slow projector, still showing it around the vehicle after it has left.
  The planner must take the same decisions in all three. Avoidance requests stay. If
  two requests are active on one cell, the later ``[[dynamic]]`` entry is the one on
  the floor (L_d is a function).
* Sensing is perfect: every window cell is reported as its request or ``"free"``; static
  cells are reported ``"free"`` (the planner knows them from the mission).
* The state (first visits, served cells) lives in the object; :meth:`visit` is the only
  mutator. No clocks, no randomness.
"""

from __future__ import annotations

import math

from ground_station.errors import GroundStationError
from rhtl.grid import Cell
from rhtl.mission import AfterVisit, AtStep, AtTime, Mission


class TimedTriggerError(GroundStationError, ValueError):
    """A mission uses ``appear = { at_s = ... }`` and no step duration was given."""


class GridWorld:
    def __init__(
        self, mission: Mission, step_s: float | None = None, shown_after_service: int = 1
    ) -> None:
        if shown_after_service < 0:
            raise ValueError(f"shown_after_service must be >= 0, got {shown_after_service}")
        self.mission = mission
        self.shown_after_service = shown_after_service
        self._appear_step: list[int | None] = []  # None: after_visit (resolved on visits)
        for i, d in enumerate(mission.dynamic):
            a = d.appear
            if a is None:
                self._appear_step.append(0)
            elif isinstance(a, AtStep):
                self._appear_step.append(a.step)
            elif isinstance(a, AtTime):
                if step_s is None:
                    raise TimedTriggerError(
                        f"{mission.source}: [[dynamic]] #{i + 1}.appear.at_s: a timed trigger; "
                        "rhtl plan runs in steps, so use at_step or after_visit, or pass --step-s SECONDS"
                    )
                self._appear_step.append(math.ceil(a.t_s / step_s - 1e-9))
            elif isinstance(a, AfterVisit):
                self._appear_step.append(None)
            else:  # pragma: no cover - the mission parser admits nothing else
                raise TypeError(f"unknown appear trigger {a!r}")
        self._first_visit: dict[Cell, int] = {}
        self._served: dict[tuple[int, Cell], int] = {}  # (entry index, cell) -> step served
        self._service = {r for r, _ in mission.spec.service}

    def _active_step(self, i: int) -> int | None:
        s = self._appear_step[i]
        if s is not None:
            return s
        a = self.mission.dynamic[i].appear
        assert isinstance(a, AfterVisit)
        return self._first_visit.get(a.cell)

    def _floor_entries(self, step: int) -> dict[Cell, int]:
        out: dict[Cell, int] = {}
        for i, d in enumerate(self.mission.dynamic):
            k = self._active_step(i)
            if k is None or step < k:
                continue
            for c in d.cells:
                served = self._served.get((i, c))
                if served is None or step < served + self.shown_after_service:
                    out[c] = i
        return out

    def floor(self, step: int) -> dict[Cell, str]:
        """L_d at ``step``: cell -> dynamic request on the floor."""
        return {c: self.mission.dynamic[i].request for c, i in self._floor_entries(step).items()}

    def schedule_state(self, step: int) -> tuple[frozenset[tuple[Cell, str]], frozenset[int]]:
        """A hashable summary of the world at ``step``: the floor, and the entries that
        have not appeared yet (the world can only change through those)."""
        pending = frozenset(
            i
            for i in range(len(self.mission.dynamic))
            if (k := self._active_step(i)) is None or step < k
        )
        return frozenset(self.floor(step).items()), pending

    def sense(self, step: int, cell: Cell) -> dict[Cell, str]:
        """What a perfect camera sees at ``cell``: every window cell, request or "free"."""
        floor = self.floor(step)
        m = self.mission
        return {c: floor.get(c, "free") for c in m.grid.window(cell, m.vehicle.sensing)}

    def visit(self, step: int, cell: Cell) -> tuple[str, ...]:
        """The vehicle is at ``cell`` at ``step`` (call on arrival, before :meth:`sense`):
        record the visit and serve the service request there. Returns the dynamic requests
        served (the floor's truth, not what the planner reports)."""
        i = self._floor_entries(step).get(cell)
        self._first_visit.setdefault(cell, step)
        if i is None or self.mission.dynamic[i].request not in self._service:
            return ()
        if (i, cell) in self._served:
            return ()  # served already; a slow projector still shows it
        self._served[(i, cell)] = step
        return (self.mission.dynamic[i].request,)
