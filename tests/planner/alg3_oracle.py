"""A brute-force reference for one online step of Alg. 3, written from the paper's
definitions and sharing no code with the planner.

It uses only inputs: the mission, the Büchi automaton B of φ_g (from the translator, which
has its own oracle tests), and the exact finite-word semantics of scLTL
(``holds_on_finite_cosafe``). Everything else is rebuilt here, naively:

* T (Sec. IV-A): Q_T = start cell + static cells, ``w_T`` = Manhattan distance (paper
  mode) or the shortest path on the known map that passes through no other state of T
  (adaptive mode; networkx BFS), self-loops ε.
* G = T ⊗ B (Def. IV.1) over all of Q_T × Q_B, F_G pruned to the accepting states on a
  cycle (Alg. 3 line 2), ``fd`` by networkx Dijkstra (line 5).
* U (Alg. 1) for every g_next, φ_l (Alg. 2) as text, with the issue's rule that a service
  request on the vehicle's own cell is served and gone before φ_l is formed (the caller
  passes labels without it).
* Paths of U are enumerated exhaustively, but two walks that reach the same cell having
  seen the same propositions *in the same order of first occurrence* are one: every
  conjunct Alg. 2 writes — ``true U end``, ``<> s``, ``!a U end``, ``!lo U hi`` — is
  decided by that order alone (a proposition occurs before ``end`` or not, before another
  or not), so all their extensions agree. The lemma is checked on its own
  (``test_oracle.py``: random formulas and words, and a literal enumeration of every walk
  on small windows). The search is then finite without a length bound, and for every
  ``end``-entering cell q and first move it yields the shortest satisfying walk, whose
  word is evaluated with the semantics.
* ``d_plan`` (lines 14-20): paper ``man_dist(q, g_next[0]) + fd(g_next)``; adaptive
  ``known_dist(q, g_next[0]) + (|plan| or ε) + fd(g_next)``. Line 19: the next cell
  starts a shortest satisfying walk to the chosen q.
* Adaptive deferral (the issue's rule, as the README states it): with φ_l infeasible, the
  service requests in sight are kept greedily from the highest priority down (ties by
  name), each kept iff the plan search still succeeds.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Mapping
from dataclasses import dataclass, field

import networkx as nx

from ground_station.planner.ltl import parse, to_buchi
from ground_station.planner.ltl.semantics import holds_on_finite_cosafe
from rhtl.grid import Cell
from rhtl.mission import Mission

EPS = 1e-3  # the paper's ε (0 < ε ≪ 1), the weight of T's self-loops
INF = float("inf")
MOVES = ((1, 0), (-1, 0), (0, 1), (0, -1))
_VERDICTS: dict[tuple[str, tuple[str, ...]], bool] = {}  # (φ_l, order) -> φ_l holds


@dataclass
class Verdict:
    d_star: float
    # (g_next[0], next cell) pairs that Alg. 3 may return with d_star
    choices: set[tuple[Cell, Cell]] = field(default_factory=set)
    deferred: tuple[str, ...] = ()
    kept: frozenset[str] = frozenset()

    @property
    def aborts(self) -> bool:
        return self.d_star == INF


# ----------------------------------------------------------------------------- T and G
def t_states(m: Mission) -> list[Cell]:
    out = [m.vehicle.start]
    for _, cells in m.static:
        out += [c for c in cells if c not in out]
    return out


def known_map_distances(m: Mission, blocked: frozenset[Cell], target: Cell) -> dict[Cell, int]:
    """Shortest 4-connected paths to ``target`` avoiding ``blocked`` and passing through no
    other state of T (a path may start at one)."""
    w, h = m.grid.size
    qt = set(t_states(m))
    g = nx.grid_2d_graph(w, h)
    g.remove_nodes_from([c for c in blocked if c not in qt])
    inner = g.copy()
    inner.remove_nodes_from([t for t in qt if t != target])
    d_inner = nx.single_source_shortest_path_length(inner, target)
    out = dict(d_inner)
    for c in qt:
        if c != target and c in g:
            ds = [d_inner[n] for n in g.neighbors(c) if n in d_inner]
            if ds:
                out[c] = 1 + min(ds)
    return out


class Global:
    """T, G = T ⊗ B and fd for one weighting."""

    def __init__(self, m: Mission, heuristic: str, known_avoid: frozenset[Cell]) -> None:
        self.m = m
        self.heuristic = heuristic
        self.known_avoid = known_avoid
        self.qt = t_states(m)
        label = m.static_label
        self.h = {q: frozenset({label[q]}) if q in label else frozenset() for q in self.qt}
        self._fields: dict[Cell, dict[Cell, int]] = {}
        self.w: dict[tuple[Cell, Cell], float] = {}
        for q in self.qt:
            for q2 in self.qt:
                d = EPS if q == q2 else self.dist(q, q2)
                if d != INF:
                    self.w[(q, q2)] = d
        self.b = to_buchi(m.spec.global_formula)
        g = nx.DiGraph()
        for q, bq in ((q, bq) for q in self.qt for bq in self.b.states):
            g.add_node((q, bq))
            for q2 in self.qt:
                if (q, q2) in self.w:
                    for b2 in self.b.successors(bq, self.h[q2]):
                        g.add_edge((q, bq), (q2, b2), weight=self.w[(q, q2)])
        self.g = g
        on_cycle = {
            s
            for comp in nx.strongly_connected_components(g)
            for s in comp
            if len(comp) > 1 or g.has_edge(s, s)
        }
        self.accepting = {s for s in g if s[1] in self.b.accepting and s in on_cycle}
        self.fd: dict = {s: INF for s in g}
        if self.accepting:
            self.fd.update(
                nx.multi_source_dijkstra_path_length(g.reverse(copy=False), self.accepting)
            )
        init = self.h[m.vehicle.start]
        self.initial = [
            (m.vehicle.start, b1) for b0 in self.b.initial for b1 in self.b.successors(b0, init)
        ]

    def dist(self, src: Cell, dst: Cell) -> float:
        """The metric of ``w_T`` and ``d_cell`` (``dst`` a state of T)."""
        if self.heuristic == "manhattan":
            return float(abs(src[0] - dst[0]) + abs(src[1] - dst[1]))
        f = self._fields.get(dst)
        if f is None:
            f = self._fields[dst] = known_map_distances(self.m, self.known_avoid, dst)
        return float(f[src]) if src in f else INF

    def reachable(self) -> set:
        out: set = set()
        for s in self.initial:
            out |= {s} | nx.descendants(self.g, s)
        return out


# ----------------------------------------------------------------------------- U and φ_l
def local_formula(present: set[str], m: Mission) -> str:
    """Alg. 2, as the paper writes it."""
    prio = m.spec.priority
    phi = "(true U end)"
    services = []
    for r in sorted(present):
        if r in prio:
            services.append(r)
            phi += f" && (<> {r})"
        elif r in m.spec.avoid:
            phi += f" && (!{r} U end)"
    for r1 in services:
        for r2 in services:
            if r1 != r2 and prio[r1] < prio[r2]:
                phi += f" && (!{r2} U {r1})"
    return phi


def window_cells(m: Mission, cell: Cell) -> list[Cell]:
    hx, hy = m.vehicle.sensing[0] // 2, m.vehicle.sensing[1] // 2
    return [
        (x, y)
        for x in range(cell[0] - hx, cell[0] + hx + 1)
        for y in range(cell[1] - hy, cell[1] + hy + 1)
        if m.grid.contains((x, y))
    ]


def local_system(
    m: Mission, cell: Cell, c_cur: Cell, c_next: Cell, unknown: frozenset[Cell]
) -> tuple[set[Cell], set[Cell]]:
    """Alg. 1: (Q_U without ``end``, the cells with a transition to ``end``). Unknown
    cells are left out (the vehicle's own cell never)."""
    hx, hy = m.vehicle.sensing[0] // 2, m.vehicle.sensing[1] // 2
    qt = set(t_states(m))
    q_u = set(window_cells(m, cell)) - (qt - {c_next})  # line 3
    if cell == c_cur:
        q_u.add(c_cur)  # line 4
    q_u -= unknown - {cell}
    if c_next in q_u:
        ends = {c_next}  # line 9
    else:  # line 11: the boundary of the sensing range
        ends = {c for c in q_u if abs(c[0] - cell[0]) == hx or abs(c[1] - cell[1]) == hy}
    return q_u, ends


def shortest_satisfying(
    phi: str, cell: Cell, q_u: set[Cell], ends: set[Cell], labels: Mapping[Cell, str]
) -> dict[tuple[Cell, Cell], int]:
    """(end cell q, first cell of the plan) -> length of the shortest walk of U from
    ``cell`` through that first cell to q whose word (then ``end``) satisfies φ_l. The
    first cell is ``cell`` only for the walk of length 0."""

    def lab(c: Cell) -> tuple[str, ...]:
        return (labels[c],) if c in labels and c in q_u else ()

    def satisfied(walk: list[Cell]) -> bool:
        """φ_l on the walk's word; by the lemma, once per order of first occurrences."""
        key = (phi, _first_occurrences(walk, lab))
        ok = _VERDICTS.get(key)
        if ok is None:
            word = [set(lab(c)) for c in walk] + [{"end"}]
            ok = _VERDICTS[key] = holds_on_finite_cosafe(parse(phi), word)
        return ok

    out: dict[tuple[Cell, Cell], int] = {}
    if cell in ends and satisfied([cell]):
        out[(cell, cell)] = 0
    # states (cell, order of first occurrences, first move); parents rebuild the walk
    start = (cell, lab(cell), None)
    parent: dict = {start: None}
    queue = deque([(start, 0)])
    while queue:
        state, d = queue.popleft()
        c, order, first = state
        for dx, dy in MOVES:
            n = (c[0] + dx, c[1] + dy)
            if n not in q_u:
                continue
            o = order + tuple(r for r in lab(n) if r not in order)
            s2 = (n, o, first or n)
            if s2 in parent:
                continue
            parent[s2] = state
            queue.append((s2, d + 1))
            if n in ends and (n, s2[2]) not in out:
                walk, x = [], s2
                while x is not None:
                    walk.append(x[0])
                    x = parent[x]
                if satisfied(walk[::-1]):
                    out[(n, s2[2])] = d + 1
    return out


def _first_occurrences(walk, lab) -> tuple[str, ...]:
    seen: list[str] = []
    for c in walk:
        seen += [r for r in lab(c) if r not in seen]
    return tuple(seen)


# ----------------------------------------------------------------------------- Alg. 3
def decide(
    gl: Global,
    g_cur: tuple[Cell, str],
    cell: Cell,
    labels: Mapping[Cell, str],
    unknown: frozenset[Cell],
) -> Verdict:
    """Lines 8-22 with the issue's rules (served own cell, adaptive deferral)."""
    m = gl.m
    avoid = {r for r in labels.values() if r in m.spec.avoid}
    services = {r for r in labels.values() if r in m.spec.priority}
    best = _alg3(gl, g_cur, cell, labels, unknown, avoid | services)
    if not best.aborts or gl.heuristic == "manhattan":
        return best
    prio = m.spec.priority
    kept: set[str] = set()
    deferred = []
    for r in sorted(services, key=lambda r: (prio[r], r)):
        trial = _alg3(gl, g_cur, cell, labels, unknown, avoid | kept | {r})
        if trial.aborts:
            deferred.append(r)
        else:
            kept.add(r)
    best = _alg3(gl, g_cur, cell, labels, unknown, avoid | kept)
    if not best.aborts:  # an abort defers nothing: it is explained instead
        best.deferred, best.kept = tuple(deferred), frozenset(kept)
    return best


def _alg3(gl, g_cur, cell, labels, unknown, present) -> Verdict:
    phi = local_formula(present, gl.m)
    plans = []  # (d_plan, g_next[0], q, first, length)
    for g_next in gl.g.successors(g_cur):
        f = gl.fd[g_next]
        if f == INF:
            continue
        c_next = g_next[0]
        q_u, ends = local_system(gl.m, cell, g_cur[0], c_next, unknown)
        walks = shortest_satisfying(phi, cell, q_u, ends, labels)
        shortest = {}
        for (q, _), n in walks.items():
            shortest[q] = min(n, shortest.get(q, n))
        for (q, first), n in walks.items():
            if n != shortest[q]:
                continue  # line 19: the next cell of a *shortest* path to q
            d_cell = gl.dist(q, c_next)
            if d_cell == INF:
                continue
            own = (n or EPS) if gl.heuristic == "adaptive" else 0.0
            plans.append((d_cell + own + f, c_next, first))
    if not plans:
        return Verdict(INF)
    d_star = min(p[0] for p in plans)
    return Verdict(d_star, {(t, n) for d, t, n in plans if abs(d - d_star) <= 1e-9})
