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
* ``decide`` is a pure deterministic function of the controller's state and its inputs:
  no clocks, no randomness, so replaying recorded ``(cell, sensed)`` inputs reproduces
  every decision.
* ``sensed`` maps window cells to a dynamic request name, ``"free"`` or ``"unknown"``;
  missing window cells are unknown; unknown cells are avoided (except the vehicle's own
  cell). What the camera reports on a static cell is ignored: T owns those cells.
* The served dynamic requests are not remembered: a served request disappears from the
  floor, and a request is reported served whenever the vehicle decides at a cell the
  sensed map shows holding it.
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

from ground_station.planner.automata import Buchi, Dfa
from ground_station.planner.global_product import GState, build_global_product, potential
from ground_station.planner.known_map import INF, KnownMap, ManhattanDistance
from ground_station.planner.local_formula import LocalFormulaCache
from ground_station.planner.local_product import DfaTables, LocalPlan, search_local_product
from ground_station.planner.local_system import build_local_system, build_window
from ground_station.planner.transition_system import (
    EPSILON,
    build_transition_system,
    transition_system_states,
)
from rhtl.grid import Cell
from rhtl.mission import Mission

HEURISTICS = ("adaptive", "manhattan")
STUCK_REPEATS = 3
FREE = "free"
UNKNOWN = "unknown"

log = logging.getLogger(__name__)


class Unsatisfiable(Exception):
    """The global mission cannot be satisfied on this grid (Alg. 3 line 4)."""


@dataclass(frozen=True)
class Decision:
    cell: Cell
    next_cell: Cell
    target_cell: Cell  # g_next*[0]; the current G cell when aborted
    d_star: float  # inf when aborted
    status: str  # "ok" | "aborted" | "stuck"
    reason: str
    serviced: tuple[str, ...]
    g_state: str  # g_cur after the step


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
        heuristic: str = "adaptive",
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

    # ------------------------------------------------------------------ online part
    def decide(self, cell: Cell, sensed: Mapping[Cell, str]) -> Decision:
        """One iteration of Alg. 3 (lines 7-24) with the vehicle at ``cell``."""
        m = self.mission
        if not m.grid.contains(cell):
            raise ValueError(f"cell {cell} is outside the {m.grid.size[0]}x{m.grid.size[1]} grid")
        window, dynamic_labels, unknown = self._read_window(cell, sensed)
        if isinstance(self.metric, KnownMap):
            avoid_cells = [c for c, r in dynamic_labels.items() if r in self._avoid]
            seen = [c for c in window.all_cells if c not in unknown]
            if self.metric.observe(avoid_cells, seen):
                ts = build_transition_system(m, self.metric)
                if ts.weights != self.ts.weights:  # re-weight G only when T changed
                    self.ts = ts
                    self.pot = potential(self.g, ts)
        serviced = self._serviced(cell, dynamic_labels)
        g_before = self.g_cur
        best = self._follow_commitment(cell, window, dynamic_labels, unknown)
        if best is None:
            best = self._best_plan(window)
            self._commit = (
                self._commitment_for(best, dynamic_labels) if self._count_local_length else None
            )
        if best is None:
            return Decision(
                cell=cell,
                next_cell=cell,
                target_cell=g_before[0],
                d_star=INF,
                status="aborted",
                reason=self._abort_reason(cell),
                serviced=serviced,
                g_state=format_g_state(g_before),
            )
        d_plan, plan, g_next = best
        if plan.next_cell == g_next[0]:
            self.g_cur = g_next  # line 23
        status, reason = self._progress(cell, g_before, dynamic_labels, unknown)
        return Decision(
            cell=cell,
            next_cell=plan.next_cell,
            target_cell=g_next[0],
            d_star=d_plan,
            status=status,
            reason=reason,
            serviced=serviced,
            g_state=format_g_state(self.g_cur),
        )

    # ------------------------------------------------------------------ internals
    def _read_window(self, cell: Cell, sensed: Mapping[Cell, str]):
        m = self.mission
        dynamic_labels: dict[Cell, str] = {}
        unknown: set[Cell] = set()
        for c in m.grid.window(cell, m.vehicle.sensing):
            if c in self._qt_set:
                continue
            value = sensed.get(c, UNKNOWN)
            if value in self._dynamic:
                dynamic_labels[c] = value
            elif value == UNKNOWN:
                if c != cell:
                    unknown.add(c)
            elif value != FREE and value not in self._static_names:
                raise ValueError(
                    f"sensed value {value!r} at cell {c} is not a request of the mission, 'free' or 'unknown'"
                )
        window = build_window(
            cell, m.vehicle.sensing, m.grid, self._qt_set, dynamic_labels, frozenset(unknown)
        )
        return window, dynamic_labels, frozenset(unknown)

    def _serviced(self, cell: Cell, dynamic_labels: Mapping[Cell, str]) -> tuple[str, ...]:
        out = []
        if cell in self._static_label:
            out.append(self._static_label[cell])
        r = dynamic_labels.get(cell)
        if r is not None and r in self._service:
            out.append(r)
        return tuple(out)

    def _best_plan(self, window) -> tuple[float, LocalPlan, GState] | None:
        fd = self.pot.fd
        c_cur = self.g_cur[0]
        plans_by_variant: dict[Cell | None, list[LocalPlan]] = {}
        # per c_next: the best plan by (d_cell, length, end cell); it does not depend on
        # the Büchi half of g_next, so it is computed once per cell
        best_for_cell: dict[Cell, tuple[float, float, int, Cell, LocalPlan] | None] = {}
        best_key: tuple | None = None
        best: tuple[float, LocalPlan, GState] | None = None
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
                    _, dfa = self._formulas.get(u.props())
                    tables = self._tables.get(id(dfa))
                    if tables is None:
                        tables = self._tables[id(dfa)] = DfaTables(dfa)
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

    def _commitment_for(self, best, dynamic_labels) -> _Commitment | None:
        if best is None:
            return None
        d_plan, plan, g_next = best
        path = plan.cells()[1:]
        serves = frozenset((c, r) for c in path if (r := dynamic_labels.get(c)) in self._service)
        return _Commitment(path, serves, g_next, d_plan) if serves else None

    def _follow_commitment(self, cell, window, dynamic_labels, unknown):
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
        if any(window.contains(pc) and dynamic_labels.get(pc) != r for pc, r in pending):
            return None  # a request on the path is gone
        for pc, r in dynamic_labels.items():
            if r in self._service and pc != cell and (pc, r) not in pending:
                return None  # a request the plan does not serve: plan afresh
        known_avoid = self.metric.avoid_cells if isinstance(self.metric, KnownMap) else frozenset()
        for pc in remaining:
            if pc in known_avoid or pc in unknown or dynamic_labels.get(pc) in self._avoid:
                return None
        self._commit = _Commitment(remaining, c.serves, c.g_next, c.d_plan)
        plan = LocalPlan(end_cell=remaining[-1], length=len(remaining), next_cell=remaining[0])
        return c.d_plan, plan, c.g_next

    def _progress(self, cell, g_before, dynamic_labels, unknown) -> tuple[str, str]:
        if self.g_cur in self.pot.accepting:
            self._seen.clear()
            return "ok", ""
        key = (cell, g_before, frozenset(dynamic_labels.items()), unknown, self.metric.version)
        n = self._seen.get(key, 0) + 1
        self._seen[key] = n
        if n > self.stuck_repeats:
            return "stuck", (
                f"no progress: the vehicle has been at cell [{cell[0]}, {cell[1]}] in G state "
                f"{format_g_state(g_before)} with the same sensed window {n} times "
                "without reaching an accepting state of G"
            )
        return "ok", ""

    def _abort_reason(self, cell: Cell) -> str:
        where = f"at cell [{cell[0]}, {cell[1]}]"
        if self.pot.fd[self.g_cur] == INF:
            return (
                f"no feasible local plan {where}: from G state {format_g_state(self.g_cur)} no accepting "
                "state of G is reachable on the known map"
            )
        return (
            f"no feasible local plan {where}: no path in the sensing window satisfies the local "
            f"specification and leads towards a successor of G state {format_g_state(self.g_cur)}"
        )

    def _unsat_reason(self, why: str) -> str:
        unused = sorted(set(self.buchi.props) - self._static_names)
        msg = f"global mission cannot be satisfied on this grid: {why}"
        if unused:
            msg += f" (propositions of the formula that label no cell: {', '.join(unused)})"
        return msg
