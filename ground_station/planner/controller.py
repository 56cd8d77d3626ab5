"""The receding-horizon vehicle controller of Alg. 3.

``RecedingHorizonController(mission, heuristic)`` runs the offline part (lines 1-6): T,
B, G = T ⊗ B, pruning, ``fd``, and the initial G state; an unsatisfiable global mission
raises :class:`Unsatisfiable` before anything moves. ``decide(cell, sensed)`` runs one
online step (lines 7-24) at the vehicle's cell and returns a :class:`Decision`.

Design decisions:

* ``heuristic="manhattan"`` is the paper: T's weights, ``fd`` and ``d_cell`` by Manhattan
  distance, ``d_plan = d_cell + fd(g_next)``. ``heuristic="adaptive"`` (default) measures
  all three as shortest paths on the known map
  (:class:`~ground_station.planner.known_map.KnownMap`: every avoidance cell ever sensed is
  remembered, unknown cells are free, other static cells are not passed through),
  re-weights G when that map changes, and adds the length of the local plan to
  ``d_plan``: with a true distance to go, the paper's rule "pick the boundary cell
  nearest the goal" can flip between boundary cells from one step to the next and
  oscillate behind a wall; counting the steps to reach that cell makes ``d_plan`` an
  estimate of the whole remaining path, which does not increase along the plan while the
  sensed world stays the same. Staying in place then costs ε, the weight of T's
  self-loops, so hovering never ties with a move that makes progress. Adaptive mode
  also keeps to a local plan that serves a request it has just lost from view (the
  window moved), as long as nothing new is sensed and the rest of the path is not known
  to be unsafe; the paper replans without the request and can flip back and forth at the
  edge of the window.
* **Serviced means gone, here and only here**
  (:class:`~ground_station.planner.served_requests.ServedRequests`): the service request
  on the vehicle's cell — as shown now, or as the previous decision saw it on the cell
  just reached — is reported in ``Decision.serviced`` and leaves the window before Alg. 2
  forms φ_l; it stays out until its cell is seen cleared. So the decision is the same
  whether the floor still shows the colour (``rhtl plan``, a slow projector) or has
  cleared it on entry (the SITL), and ``rhtl replay`` reproduces it from the same inputs.
* **Deferral (adaptive mode only)**: when no plan meets φ_l, the service requests that
  stop it are dropped from φ_l for this decision, greedily in priority order, and listed
  in ``Decision.deferred`` with the reason (:mod:`~ground_station.planner.deferral`); the
  next decision tries them again. The paper mode aborts (line 22), and every abort says
  exactly why: no way to the accepting states of G, the vehicle on an avoidance cell,
  walled in (naming the cells that close it off), or which request cannot be served.
* ``decide`` is a pure deterministic function of the controller's state and its inputs:
  no clocks, no randomness, so replaying recorded ``(cell, sensed)`` inputs reproduces
  every decision. :meth:`RecedingHorizonController.memory` is that state, hashable.
* ``sensed`` maps window cells to a dynamic request name, ``"free"`` or ``"unknown"``;
  missing window cells are unknown; unknown cells are avoided (except the vehicle's own
  cell). What the camera reports on a static cell is ignored: T owns those cells.
* Candidates are ranked by ``d_plan`` (Alg. 3 line 16), then by the order of ``g_next``
  among the successors of ``g_cur`` (the paper's outer loop keeps the first strict
  minimum), then (adaptive mode) by the smaller ``d_cell``, then by the length of the
  local plan, then by the ``end`` cell (the paper's inner loop runs over F_L in an
  unspecified order; shortest first is our choice).
* Lack of progress is reported, not looped on: no candidate at all is ``aborted``
  (line 22); the same (cell, G state, sensed window, known map) met more than
  :data:`STUCK_REPEATS` times since G last reached an accepting state is ``stuck``.
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Literal

from ground_station.errors import GroundStationError
from ground_station.planner.automata import Buchi, Dfa
from ground_station.planner.deferral import (
    Deferred,
    connected,
    keep_in_priority_order,
    passable_cells,
    walls_of,
    why_deferred,
)
from ground_station.planner.global_product import GState, build_global_product, potential
from ground_station.planner.known_map import INF, KnownMap, ManhattanDistance
from ground_station.planner.local_formula import LocalFormulaCache
from ground_station.planner.local_product import DfaTables, LocalPlan, search_local_product
from ground_station.planner.local_system import Window, build_local_system, build_window
from ground_station.planner.served_requests import ServedRequests
from ground_station.planner.transition_system import (
    EPSILON,
    build_transition_system,
    transition_system_states,
)
from rhtl.grid import Cell
from rhtl.mission import Mission, MissionError
from rhtl.spelling import did_you_mean

Heuristic = Literal["adaptive", "manhattan"]
DecisionStatus = Literal["ok", "aborted", "stuck"]
HEURISTICS: tuple[Heuristic, ...] = ("adaptive", "manhattan")
STUCK_REPEATS = 3
FREE = "free"
UNKNOWN = "unknown"

log = logging.getLogger(__name__)


class Unsatisfiable(GroundStationError):
    """The global mission cannot be satisfied on this grid (Alg. 3 line 4)."""


@dataclass(frozen=True)
class Decision:
    """One online step of Alg. 3."""

    cell: Cell  # where the vehicle decided
    next_cell: Cell  # cell_next*; the vehicle's cell when aborted
    target_cell: Cell  # g_next*[0]; the current G cell when aborted
    d_star: float  # inf when aborted
    status: DecisionStatus
    reason: str  # why, when not "ok"
    serviced: tuple[str, ...]  # requests served by being at `cell` (static first)
    g_state: str  # g_cur after the step
    deferred: tuple[Deferred, ...] = ()  # service requests in sight left out of φ_l
    local_plan: tuple[Cell, ...] = ()  # the chosen local plan, its first cell to its end cell


Plan = tuple[float, LocalPlan, GState]  # (d_plan, local plan, g_next)


def check_propositions(mission: Mission) -> None:
    """A proposition of ``[spec].global`` that names no static request but is spelt like one
    (``phot`` for ``photo``) is a typo: refused as bad input (:class:`MissionError`, exit 2,
    with the suggestion) instead of planned into an unsatisfiable mission (exit 3). A name
    like no request (``survey``) is left to the planner, which reports the mission
    unsatisfiable because that proposition labels no cell."""
    from ground_station.planner.ltl import parse

    known = set(mission.static_requests)
    for p in sorted(parse(mission.spec.global_formula).props() - known):
        hint = did_you_mean(p, known)
        if hint:
            raise MissionError(
                mission.source,
                "[spec].global",
                f"unknown proposition '{p}' (no static request of that name){hint}",
            )


def format_g_state(g: GState) -> str:
    return f"c{g[0][0]},{g[0][1]}|{g[1]}"


@dataclass(frozen=True)
class _Commitment:
    """The rest of a local plan that serves dynamic requests (adaptive mode)."""

    path: tuple[Cell, ...]  # path[0] is where the vehicle is expected next
    serves: frozenset[tuple[Cell, str]]  # (cell, service request) on the path
    g_next: GState
    d_plan: float


class RecedingHorizonController:
    """Alg. 3. Offline part in the constructor, one online iteration per :meth:`decide`."""

    def __init__(
        self,
        mission: Mission,
        heuristic: Heuristic | str = "adaptive",
        *,
        to_buchi: Callable[[str], Buchi] | None = None,
        to_dfa: Callable[[str], Dfa] | None = None,
        stuck_repeats: int = STUCK_REPEATS,
    ) -> None:
        if heuristic not in HEURISTICS:
            raise ValueError(f"heuristic must be one of {HEURISTICS}, got {heuristic!r}")
        if to_buchi is None:
            from ground_station.planner.ltl import to_buchi as _to_buchi

            to_buchi = _to_buchi
        self.mission = mission
        self.heuristic = heuristic
        self.stuck_repeats = stuck_repeats
        self._count_local_length = heuristic == "adaptive"
        self._defers = heuristic == "adaptive"  # the paper aborts instead (line 22)
        self._static_label = mission.static_label
        self._static_names = frozenset(mission.static_requests)
        self._avoid = frozenset(mission.spec.avoid)
        self._service = frozenset(r for r, _ in mission.spec.service)
        self._dynamic = self._avoid | self._service
        self._qt = transition_system_states(mission)
        self._qt_set = frozenset(self._qt)
        self.metric: KnownMap | ManhattanDistance = (
            KnownMap(mission.grid.size, self._qt)
            if heuristic == "adaptive"
            else ManhattanDistance()
        )
        # Alg. 3 lines 1-6
        check_propositions(mission)
        self.buchi = to_buchi(mission.spec.global_formula)
        self.ts = build_transition_system(mission, self.metric)
        self.g = build_global_product(self.ts, self.buchi)
        self.pot = potential(self.g, self.ts)
        if not self.pot.accepting:
            raise Unsatisfiable(self._unsat_reason("no accepting state of G = T⊗B lies on a cycle"))
        init = min(self.g.initial, key=lambda q: self.pot.fd[q])
        if self.pot.fd[init] == INF:
            raise Unsatisfiable(
                self._unsat_reason("no initial state of G can reach an accepting cycle")
            )
        self.g_cur: GState = init
        self._formulas = LocalFormulaCache(mission.spec.priority, mission.spec.avoid, to_dfa)
        self._tables: dict[int, DfaTables] = {}
        self._seen: dict[tuple, int] = {}
        self._commit: _Commitment | None = None
        self._served = ServedRequests(self._service)

    # ------------------------------------------------------------------ online part
    def decide(self, cell: Cell, sensed: Mapping[Cell, str]) -> Decision:
        """One iteration of Alg. 3 (lines 7-24) with the vehicle at ``cell``."""
        m = self.mission
        if not m.grid.contains(cell):
            raise ValueError(f"cell {cell} is outside the {m.grid.size[0]}x{m.grid.size[1]} grid")
        as_sensed, unknown, known = self._read_window(cell, sensed)
        served, labels = self._served.visit(cell, as_sensed, known)
        window = build_window(cell, m.vehicle.sensing, m.grid, self._qt_set, labels, unknown)
        if isinstance(self.metric, KnownMap):
            avoid_cells = [c for c, r in labels.items() if r in self._avoid]
            seen = [c for c in window.all_cells if c not in unknown]
            if self.metric.observe(avoid_cells, seen):
                ts = build_transition_system(m, self.metric)
                if ts.weights != self.ts.weights:  # re-weight G only when T changed
                    self.ts = ts
                    self.pot = potential(self.g, ts)
        static = self._static_label.get(cell)
        serviced = ((static,) if static is not None else ()) + served
        g_before = self.g_cur
        deferred: tuple[Deferred, ...] = ()
        best = self._follow_commitment(cell, window, labels, unknown)
        if best is None:
            present = frozenset(labels.values())
            best = self._best_plan(window, present)
            if best is None and self._defers:
                best, deferred = self._defer(window, labels, unknown)
            self._commit = self._commitment_for(best, labels) if self._count_local_length else None
        if best is None:
            return Decision(
                cell=cell,
                next_cell=cell,
                target_cell=g_before[0],
                d_star=INF,
                status="aborted",
                reason=self._abort_reason(window, labels, unknown),
                serviced=serviced,
                g_state=format_g_state(g_before),
            )
        d_plan, plan, g_next = best
        if plan.next_cell == g_next[0]:
            self.g_cur = g_next  # line 23
        status, reason = self._progress(cell, g_before, labels, unknown)
        return Decision(
            cell=cell,
            next_cell=plan.next_cell,
            target_cell=g_next[0],
            d_star=d_plan,
            status=status,
            reason=reason,
            serviced=serviced,
            g_state=format_g_state(self.g_cur),
            deferred=deferred,
            local_plan=plan.cells(),
        )

    def memory(self) -> tuple:
        """Everything :meth:`decide` depends on besides its inputs, hashable (for tests
        that detect a closed loop repeating itself). The stuck counter is left out."""
        c = self._commit
        return (
            self.g_cur,
            self.metric.version,
            self._served.memory(),
            None if c is None else (c.path, c.serves, c.g_next, c.d_plan),
        )

    # ------------------------------------------------------------------ internals
    def _read_window(
        self, cell: Cell, sensed: Mapping[Cell, str]
    ) -> tuple[dict[Cell, str], frozenset[Cell], frozenset[Cell]]:
        """(dynamic labels as sensed, unknown cells removed from U, cells whose label is
        known). The vehicle's own cell is never removed, even when unknown."""
        m = self.mission
        dynamic_labels: dict[Cell, str] = {}
        unknown: set[Cell] = set()
        known: set[Cell] = set()
        for c in m.grid.window(cell, m.vehicle.sensing):
            if c in self._qt_set:
                continue
            value = sensed.get(c, UNKNOWN)
            if value in self._dynamic:
                dynamic_labels[c] = value
            elif value == UNKNOWN:
                if c != cell:
                    unknown.add(c)
                continue
            elif value != FREE and value not in self._static_names:
                raise ValueError(
                    f"sensed value {value!r} at cell {c} is not a request of the mission, 'free' or 'unknown'"
                )
            known.add(c)
        return dynamic_labels, frozenset(unknown), frozenset(known)

    def _candidates(self) -> list[GState]:
        """The successors g_next of g_cur that can still reach F_G (Alg. 3 line 11)."""
        fd, c_cur = self.pot.fd, self.g_cur[0]
        return [
            g
            for g in self.g.successors[self.g_cur]
            if fd[g] != INF and (c_cur, g[0]) in self.ts.weights
        ]

    def _best_plan(self, window: Window, present: frozenset[str]) -> Plan | None:
        """Lines 10-20 for φ_l over the requests ``present``; None when d* = ∞."""
        fd = self.pot.fd
        c_cur = self.g_cur[0]
        _, dfa = self._formulas.get(present)
        tables = self._tables.get(id(dfa))
        if tables is None:
            tables = self._tables[id(dfa)] = DfaTables(dfa)
        plans_by_variant: dict[Cell | None, list[LocalPlan]] = {}
        # per c_next: the best plan by (d_cell, length, end cell); it does not depend on
        # the Büchi half of g_next, so it is computed once per cell
        best_for_cell: dict[Cell, tuple[float, float, int, Cell, LocalPlan] | None] = {}
        best_key: tuple | None = None
        best: Plan | None = None
        for order, g_next in enumerate(self.g.successors[self.g_cur]):
            f = fd[g_next]
            c_next = g_next[0]
            if f == INF or (c_cur, c_next) not in self.ts.weights:
                continue
            if c_next not in best_for_cell:
                variant = c_next if window.contains(c_next) else None
                plans = plans_by_variant.get(variant)
                if plans is None:
                    u = build_local_system(window, c_cur, c_next)
                    plans = list(search_local_product(u, tables).values())
                    plans_by_variant[variant] = plans
                dists = self.metric.distances([p.end_cell for p in plans], c_next)
                if self._count_local_length:
                    cands = [
                        (d + (p.length or EPSILON), d, p.length, p.end_cell, p)
                        for d, p in zip(dists, plans, strict=True)
                        if d != INF
                    ]
                else:
                    cands = [
                        (d, d, p.length, p.end_cell, p)
                        for d, p in zip(dists, plans, strict=True)
                        if d != INF
                    ]
                best_for_cell[c_next] = min(cands, key=lambda t: t[:4]) if cands else None
            cand = best_for_cell[c_next]
            if cand is None:
                continue
            d_cell, _, length, end_cell, plan = cand
            d_plan = d_cell + f
            key = (round(d_plan, 9), order, length, end_cell)
            if best_key is None or key < best_key:
                best_key, best = key, (d_plan, plan, g_next)
        return best

    def _defer(
        self, window: Window, labels: Mapping[Cell, str], unknown: frozenset[Cell]
    ) -> tuple[Plan | None, tuple[Deferred, ...]]:
        """Adaptive mode, φ_l infeasible: keep the service requests in sight greedily in
        priority order, defer the others (:mod:`~ground_station.planner.deferral`)."""
        avoid_present = frozenset(r for r in labels.values() if r in self._avoid)
        plans: dict[frozenset[str], Plan | None] = {}

        def feasible(kept: frozenset[str]) -> bool:
            plans[kept] = self._best_plan(window, avoid_present | kept)
            return plans[kept] is not None

        services = [r for r in labels.values() if r in self._service]
        kept, names = keep_in_priority_order(services, self.mission.spec.priority, feasible)
        best = plans[kept] if kept else self._best_plan(window, avoid_present)
        if best is None:
            return None, ()  # walled in whatever is served: an abort, explained as such
        return best, self._explain_deferred(window, labels, unknown, kept, names)

    def _explain_deferred(
        self,
        window: Window,
        labels: Mapping[Cell, str],
        unknown: frozenset[Cell],
        kept: frozenset[str],
        names: tuple[str, ...],
    ) -> tuple[Deferred, ...]:
        prio = self.mission.spec.priority
        passable = passable_cells(self._u_cells(window), labels, self._avoid, window.center)
        from_center = connected(window, [window.center], passable)
        out: list[Deferred] = []
        for r in names:
            cells = sorted(c for c, lab in labels.items() if lab == r)
            waits_for = sorted((h for h in kept if prio[h] < prio[r]), key=lambda h: (prio[h], h))
            why = why_deferred(r, cells, window, passable, from_center, labels, unknown, waits_for)
            out.extend(Deferred(r, c, why) for c in cells)
        return tuple(out)

    def _u_cells(self, window: Window) -> frozenset[Cell]:
        """The cells of U for any of the candidates g_next (Alg. 1 lines 1-4)."""
        cells = set(window.free_cells)
        c_cur = self.g_cur[0]
        if window.center == c_cur:
            cells.add(c_cur)
        cells.update(g[0] for g in self._candidates() if window.contains(g[0]))
        return frozenset(cells)

    def _commitment_for(self, best, labels) -> _Commitment | None:
        if best is None:
            return None
        d_plan, plan, g_next = best
        path = plan.cells()[1:]
        serves = frozenset((c, r) for c in path if (r := labels.get(c)) in self._service)
        return _Commitment(path, serves, g_next, d_plan) if serves else None

    def _follow_commitment(self, cell, window, labels, unknown):
        """Adaptive mode: keep to a plan that serves a request the vehicle has just lost
        from view, instead of replanning without it (which flips back and forth at the
        window's edge). Dropped as soon as anything new is seen or the path is unsafe."""
        c = self._commit
        if c is None:
            return None
        self._commit = None
        if len(c.path) < 2 or c.path[0] != cell:
            return None
        if c.g_next not in self.g.successors[self.g_cur] or self.pot.fd[c.g_next] == INF:
            return None
        remaining = c.path[1:]
        on_path = set(remaining)
        pending = {(pc, r) for pc, r in c.serves if pc in on_path}
        if not any(not window.contains(pc) for pc, _ in pending):
            return None  # nothing lost from view: plan afresh
        if any(window.contains(pc) and labels.get(pc) != r for pc, r in pending):
            return None  # a request on the path is gone
        for pc, r in labels.items():
            if r in self._service and pc != cell and (pc, r) not in pending:
                return None  # a request the plan does not serve: plan afresh
        known_avoid = self.metric.avoid_cells if isinstance(self.metric, KnownMap) else frozenset()
        for pc in remaining:
            if pc in known_avoid or pc in unknown or labels.get(pc) in self._avoid:
                return None
        self._commit = _Commitment(remaining, c.serves, c.g_next, c.d_plan)
        plan = LocalPlan(end_cell=remaining[-1], length=len(remaining), next_cell=remaining[0])
        return c.d_plan, plan, c.g_next

    def _progress(self, cell, g_before, labels, unknown) -> tuple[DecisionStatus, str]:
        if self.g_cur in self.pot.accepting:
            self._seen.clear()
            return "ok", ""
        key = (cell, g_before, frozenset(labels.items()), unknown, self.metric.version)
        n = self._seen.get(key, 0) + 1
        self._seen[key] = n
        if n > self.stuck_repeats:
            return "stuck", (
                f"no progress: the vehicle has been at cell [{cell[0]}, {cell[1]}] in G state "
                f"{format_g_state(g_before)} with the same sensed window {n} times "
                "without reaching an accepting state of G"
            )
        return "ok", ""

    def _abort_reason(
        self, window: Window, labels: Mapping[Cell, str], unknown: frozenset[Cell]
    ) -> str:
        """Exactly why no local plan exists (Alg. 3 line 22)."""
        cell = window.center
        where = f"no feasible local plan at cell [{cell[0]}, {cell[1]}]"
        g = format_g_state(self.g_cur)
        if self.pot.fd[self.g_cur] == INF:
            return (
                f"{where}: from G state {g} no accepting state of G is reachable on the known map"
            )
        own = labels.get(cell)
        if own in self._avoid:
            return f"{where}: the vehicle's own cell shows avoidance request '{own}'"
        avoid_present = frozenset(r for r in labels.values() if r in self._avoid)
        if self._best_plan(window, avoid_present) is None:
            targets = sorted({g_next[0] for g_next in self._candidates()})
            for t in targets:  # an exit of U reachable, yet no plan: the known map's doing
                cells = build_local_system(window, self.g_cur[0], t)
                passable = passable_cells(cells.cells, labels, self._avoid, cell)
                if set(cells.end_cells) & connected(window, [cell], passable):
                    return (
                        f"{where}: every exit of the sensing window the vehicle can reach is cut "
                        f"off from the successors of G state {g} on the known map"
                    )
            passable = passable_cells(self._u_cells(window), labels, self._avoid, cell)
            region = connected(window, [cell], passable)
            inside = [t for t in targets if window.contains(t)]
            towards = ", ".join(f"[{x}, {y}]" for x, y in inside)
            if len(inside) < len(targets):
                towards += (" or " if towards else "") + "the edge of the sensing window"
            return (
                f"{where}: walled in: no path inside the sensing window leads towards {towards} "
                f"(closed off by {walls_of(window, region, passable, labels, unknown)})"
            )
        # the avoidance part alone has a plan: the service requests make φ_l infeasible
        deferred = self._defer(window, labels, unknown)[1]
        what = "; ".join(
            f"'{d.request}' at [{d.cell[0]}, {d.cell[1]}] is {d.why}" for d in deferred
        )
        return (
            f"{where}: the local specification cannot be met inside the sensing window: {what} "
            "(the paper's planner aborts here, Alg. 3 line 22; --heuristic adaptive defers "
            "such a request)"
        )

    def _unsat_reason(self, why: str) -> str:
        unused = sorted(set(self.buchi.props) - self._static_names)
        msg = f"global mission cannot be satisfied on this grid: {why}"
        if unused:
            msg += f" (propositions of the formula that label no cell: {', '.join(unused)})"
        return msg
