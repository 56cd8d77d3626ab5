"""Alg. 3 for a fleet: one receding-horizon controller per vehicle, deciding with what all
of them know, never in each other's way.

``FleetPlanner(fleet).decide(vehicle, cell, sensed, now)`` is one online step of that
vehicle's Alg. 3 (unchanged in structure, :class:`~ground_station.planner.controller.
RecedingHorizonController`) with three fleet rules around it:

* **Shared observations** (adaptive mode): every window any vehicle senses goes into
  every controller's known map (``learn``), so each plans around every avoidance cell the
  fleet has seen. The paper's Manhattan mode learns nothing, for one vehicle or many.
* **Served once** (:mod:`~ground_station.planner.claims`): a service request in sight
  that nobody holds is claimed; one held by another vehicle's live claim, or already
  served, is left out of this vehicle's φ_l and its cell out of U (the vehicle neither
  plans for it nor passes over it and serves it by accident). A request on the
  vehicle's own cell is served by it whoever claimed it (the floor serves whoever
  arrives). A deferred request or one out of sight is released.
* **Separation** (:mod:`~ground_station.planner.separation`): the cells other vehicles
  are on or committed to are left out of U; a vehicle with no plan because of them
  holds (waits). A deadlock (vehicles waiting on each other for ``patience`` decisions)
  is broken by one of them stepping aside, or reported; so is a livelock: a vehicle held
  up (waiting or giving way) for more than ``livelock`` stamp units since its G last
  reached an accepting state.

The result is a :class:`FleetDecision`: the controller's decision with the fleet's
changes (hold, step aside) applied, and what the fleet must publish (claims, releases,
services). In flight the planners of one ``rhtl run`` share one ``FleetPlanner``, whose
``decide`` calls are serialised, so two decisions never race for a cell; planners on
several machines would need the claim/reservation messages acknowledged first (not
built). Pure: stamps (``now``) are passed in, no clocks, no I/O.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass

from ground_station.planner.claims import ClaimBook, Key
from ground_station.planner.controller import Decision, RecedingHorizonController
from ground_station.planner.known_map import KnownMap
from ground_station.planner.separation import (
    Occupancy,
    WaitGraph,
    reserved_by_others,
    step_aside,
)
from rhtl.fleet import Fleet
from rhtl.grid import Cell

UNKNOWN = "unknown"
FREE = "free"
PATIENCE = 3
LIVELOCK = 40.0
ASIDE_FOR = 3.0


@dataclass(frozen=True)
class FleetDecision:
    vehicle: str
    decision: Decision  # what the vehicle does (a hold or a step aside applied)
    planned_cell: Cell  # the controller's own cell_next*
    waiting_on: tuple[str, ...] = ()  # vehicles whose cells kept this one in place
    gave_way: bool = False  # stepped aside to break a deadlock
    deadlock: tuple[str, ...] = ()  # a deadlock nobody could break (reported)
    deadlock_reason: str = ""
    claims: tuple[Key, ...] = ()  # this vehicle's live claims after the decision
    released: tuple[Key, ...] = ()
    masked: tuple[Key, ...] = ()  # left out of φ_l: another's claim, or served
    served: tuple[Key, ...] = ()  # dynamic (request, cell) served at this decision
    served_again: tuple[Key, ...] = ()  # served twice: a violation (must stay empty)

    @property
    def next_cell(self) -> Cell:
        return self.decision.next_cell

    @property
    def decision_cells(self) -> frozenset[Cell]:
        """The cells this decision reserves: where the vehicle is and where it goes."""
        return frozenset({self.decision.cell, self.decision.next_cell})


class FleetPlanner:
    """One controller per vehicle of ``fleet`` and the shared state between them."""

    def __init__(
        self,
        fleet: Fleet,
        heuristic: str = "adaptive",
        *,
        claim_ttl: float = 3.0,
        patience: int = PATIENCE,
        livelock: float = LIVELOCK,
        aside_for: float = ASIDE_FOR,
    ) -> None:
        """``claim_ttl``, ``livelock`` and ``aside_for`` are in stamp units (the ``now`` of
        :meth:`decide`: steps in the grid world, seconds in flight); ``patience`` counts
        decisions."""
        self.fleet = fleet
        self.controllers: dict[str, RecedingHorizonController] = {
            v.name: RecedingHorizonController(v.mission, heuristic, no_reentry=True)
            for v in fleet.vehicles
        }
        self.occupancy: dict[str, Occupancy] = {
            v.name: Occupancy(v.vehicle.start, v.vehicle.start) for v in fleet.vehicles
        }
        self.book = ClaimBook(claim_ttl)
        self.waits = WaitGraph(patience, {v.name: v.index for v in fleet.vehicles})
        self._cannot_give_way: set[str] = set()
        self._aside_until: dict[str, float] = {}  # a vehicle that stepped aside holds till
        self.aside_for = aside_for
        self._held_since: dict[str, float] = {}  # first hold since G last reached F_G
        self._yields: dict[str, int] = {}  # times stepped aside since G last reached F_G
        self.livelock = livelock
        shared = fleet.shared
        self._service = frozenset(r for r, _ in shared.spec.service)
        self._avoid = frozenset(shared.spec.avoid)
        self._static_cells = frozenset(shared.static_label)

    def moved(self, vehicle: str, cell: Cell) -> bool:
        """``vehicle`` is seen on ``cell`` between decisions (flight: mocap). Keeps its
        reservation covering where it really is; True when that changed it."""
        occ = self.occupancy[vehicle]
        if cell in occ.cells():
            return False
        self.occupancy[vehicle] = Occupancy(cell, occ.next_cell)
        return True

    def decide(
        self, vehicle: str, cell: Cell, sensed: Mapping[Cell, str], now: float
    ) -> FleetDecision:
        ctl = self.controllers[vehicle]
        m = ctl.mission
        self.occupancy[vehicle] = Occupancy(cell, cell)
        window = m.grid.window(cell, m.vehicle.sensing)
        shown = {c: sensed.get(c, UNKNOWN) for c in window}
        self.book.seen(shown)
        self._share(vehicle, shown)

        # -- served once: claim what nobody holds, leave out what others hold or served
        in_sight = [(r, c) for c, r in shown.items() if r in self._service]
        for key in in_sight:
            if not self.book.is_served(key):  # the book keeps the earlier or better claim
                self.book.claim(
                    key, vehicle, now, abs(key[1][0] - cell[0]) + abs(key[1][1] - cell[1])
                )
        masked = self.book.masked(vehicle, in_sight, now)
        filtered = dict(shown)
        for r, c in masked:
            if c != cell:
                filtered[c] = UNKNOWN  # out of φ_l and out of U
            elif self.book.is_served((r, c)):
                filtered[c] = FREE  # served by another, still shown
        released = [k for k in self.book.claims_of(vehicle) if k not in set(in_sight)]

        # -- separation: others' cells leave U for this decision
        reserved = reserved_by_others(self.occupancy, vehicle)
        blocked = frozenset(reserved)
        d = ctl.decide(cell, filtered, blocked=blocked)
        planned = d.next_cell

        served: list[Key] = []
        again: list[Key] = []
        for r in d.serviced:
            if r in self._service:
                key = (r, cell)
                (served if self.book.serve(key, vehicle, now) else again).append(key)
        released += [(x.request, x.cell) for x in d.deferred]
        for key in released:
            self.book.release(key, vehicle)

        reach = max(m.vehicle.sensing) // 2 + 1
        near = {
            v for c, v in reserved.items() if max(abs(c[0] - cell[0]), abs(c[1] - cell[1])) <= reach
        }
        blocked_by: set[str] = set()
        names = ", ".join(sorted(near))
        if d.status == "aborted" and near:
            # no plan with other vehicles about: they are in the way; wait, do not abort
            blocked_by = near
            d = dataclasses.replace(
                d, status="ok", next_cell=cell, reason=f"waiting for {names} ({d.reason})"
            )
        elif d.status == "stuck" and near:
            # going round in circles with other vehicles about: a plan (keep it), but no
            # progress because of them: counts as waiting on them (deadlock detection)
            blocked_by = near
            d = dataclasses.replace(d, status="ok", reason=f"held up by {names} ({d.reason})")
        elif d.next_cell == cell and (adjacent := self._adjacent(reserved, cell)):
            blocked_by = adjacent  # held with others next to it: waiting on them
        if d.next_cell != cell and d.next_cell in reserved:  # pragma: no cover - guarded by U
            d = dataclasses.replace(d, next_cell=cell, reason="held: next cell taken")
        if now < self._aside_until.get(vehicle, -math.inf):  # stepped aside: let them pass
            blocked_by = set()
            if d.next_cell != cell:
                d = dataclasses.replace(d, next_cell=cell, reason="giving way")
        waiting_on = tuple(sorted(blocked_by))
        self.waits.record(vehicle, frozenset(waiting_on))
        if not waiting_on:
            self._cannot_give_way.discard(vehicle)

        gave_way = False
        deadlock: tuple[str, ...] = ()
        why = ""
        members = self.waits.deadlock_of(vehicle)
        if members:
            order = [
                v
                for v in self.waits.give_way_order(members, self._give_way_key)
                if v not in self._cannot_give_way
            ]
            if not order:
                deadlock = members
                why = f"{', '.join(members)} wait on each other and none can step aside"
            elif order[0] == vehicle:
                aside = self._step_aside(vehicle, cell, filtered, blocked, members)
                if aside is None:
                    self._cannot_give_way.add(vehicle)
                else:
                    d = dataclasses.replace(
                        d, next_cell=aside, reason=f"stepping aside for {', '.join(members)}"
                    )
                    gave_way = True
                    self._yields[vehicle] = self._yields.get(vehicle, 0) + 1
                    self._aside_until[vehicle] = now + self.aside_for
                    self.waits.broken(members)
                    self._cannot_give_way -= set(members)
        # livelock: held up (waiting, giving way) for long without G reaching F_G; counted
        # in stamp units (steps in the grid world, seconds in flight, where a hovering
        # vehicle decides many times a second), from the first hold since F_G
        if ctl.g_cur in ctl.pot.accepting:
            self._held_since.pop(vehicle, None)
            self._yields.pop(vehicle, None)
        elif waiting_on or gave_way or d.reason == "giving way":
            since = self._held_since.setdefault(vehicle, now)
            if now - since > self.livelock and not deadlock:
                deadlock = tuple(sorted({vehicle, *waiting_on}))
                why = (
                    f"{vehicle} held up by {', '.join(waiting_on) or 'giving way'} for "
                    f"{now - since:g} (stamp units) since its G last reached F_G"
                )
        self.occupancy[vehicle] = Occupancy(cell, d.next_cell)
        return FleetDecision(
            vehicle=vehicle,
            decision=d,
            planned_cell=planned,
            waiting_on=waiting_on,
            gave_way=gave_way,
            deadlock=deadlock,
            deadlock_reason=why,
            claims=tuple(sorted(self.book.claims_of(vehicle))),
            released=tuple(sorted(set(released))),
            masked=tuple(sorted(masked)),
            served=tuple(served),
            served_again=tuple(again),
        )

    # ------------------------------------------------------------------ internals
    @staticmethod
    def _adjacent(reserved: Mapping[Cell, str], cell: Cell) -> set[str]:
        """The vehicles holding one of the eight cells around ``cell``."""
        x, y = cell
        return {v for c, v in reserved.items() if max(abs(c[0] - x), abs(c[1] - y)) == 1}

    def _give_way_key(self, vehicle: str) -> tuple[int, int]:
        """Who steps aside first: not a vehicle on a static cell (the others are waiting
        for it to leave), then the one that gave way least since its last accepting
        state (so a crowd at a door does not send the same vehicle off every time)."""
        on_static = self.occupancy[vehicle].cell in self._static_cells
        return (int(on_static), self._yields.get(vehicle, 0))

    def _share(self, vehicle: str, shown: Mapping[Cell, str]) -> None:
        avoid = [c for c, r in shown.items() if r in self._avoid]
        seen = [c for c, r in shown.items() if r != UNKNOWN]
        for name, other in self.controllers.items():
            if name != vehicle:
                other.learn(avoid, seen)

    def _step_aside(
        self,
        vehicle: str,
        cell: Cell,
        filtered: Mapping[Cell, str],
        blocked: frozenset[Cell],
        members: tuple[str, ...],
    ) -> Cell | None:
        ctl = self.controllers[vehicle]
        grid = ctl.mission.grid
        qt = set(ctl.ts.states) | self._static_cells
        known_avoid = ctl.metric.avoid_cells if isinstance(ctl.metric, KnownMap) else frozenset()

        def allowed(c: Cell) -> bool:
            shown = filtered.get(c, UNKNOWN)
            return (
                grid.contains(c)
                and c not in blocked
                and c not in qt
                and c not in known_avoid
                and shown not in self._avoid
                and shown != UNKNOWN
            )

        others = [self.occupancy[m].cell for m in members if m != vehicle]
        return step_aside(cell, others, allowed)
