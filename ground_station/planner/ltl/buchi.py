"""LTL → Büchi automaton (Gastin–Oddoux: VWAA → generalized Büchi → Büchi, on the fly).

The generalized Büchi automaton (GBA) has the VWAA configurations as states; it has one
acceptance set per acceptance state β of the VWAA, satisfied by a transition when β is
not in the target configuration or β took a marked move. Degeneralisation uses a level
counter 0..n (n acceptance sets; level n is accepting and restarts at 0).

Design decisions (what keeps it small and fast):

* **Projected products.** The Büchi edges of (Q, i) towards level j are computed as the
  product of the moves of Q's states in which the acceptance sets i..j-1 are *required*
  (those states may only take marked moves; an absent β must stay absent), and all other
  acceptance sets are ignored, so the dominated moves vanish during the product. The
  2^n GBA transitions of ``[]<>p1 && ... && []<>pn`` are never enumerated.
* **Domination** (valid by the monotonicity of GBA languages in the configuration): an
  edge (c, Q', j) is dropped if there is an edge (c', Q'', j') from the same state with
  c ⇒ c', Q'' ⊆ Q', j' ≥ j.
* **Simplification** of the result (:mod:`.reduction`): useless and unreachable states
  removed and bisimilar states merged to a fixpoint, then a direct-simulation reduction;
  guards are disjunctions of cubes with adjacent cubes merged.
* **Stable names.** States are numbered ``q0`` (initial) ``q1``… in breadth-first order,
  edges are ordered by target; the construction iterates in sorted orders only, so the
  same formula always yields the same automaton.
"""

from __future__ import annotations

from collections import deque

from ground_station.planner.automata import TRUE_CUBE, Buchi, Cube, Edge, Guard
from ground_station.planner.ltl.alternating import Config, Vwaa, cube_size, prune
from ground_station.planner.ltl.reduction import (
    Graph,
    Reduced,
    merge_cubes,
    simplified,
    simulation_reduced,
)
from ground_station.planner.ltl.syntax import Formula

BaState = tuple[Config, int]


class _Builder:
    def __init__(self, vwaa: Vwaa) -> None:
        self.vwaa = vwaa
        self.acc = vwaa.acceptance
        self.n = len(self.acc)
        self._products: dict[
            tuple[Config, frozenset[Formula], frozenset[Formula]], list[tuple[Cube, Config]]
        ] = {}
        self._spawnable: dict[Config, frozenset[Formula]] = {}

    def spawnable(self, q: Config) -> frozenset[Formula]:
        """States that a move of ``q`` can lead to."""
        hit = self._spawnable.get(q)
        if hit is None:
            hit = frozenset(t for s in q for m in self.vwaa.moves(s) for t in m.targets)
            self._spawnable[q] = hit
        return hit

    def product(
        self, q: Config, must_mark: frozenset[Formula], forbidden: frozenset[Formula]
    ) -> list[tuple[Cube, Config]]:
        """The pruned product of the moves of ``q``'s states, states in ``must_mark``
        taking marked moves only and no target in ``forbidden`` (memoised: BA states at
        different levels share their configuration)."""
        key = (q, must_mark, forbidden)
        hit = self._products.get(key)
        if hit is not None:
            return hit
        partial: list[tuple[Cube, Config]] = [(TRUE_CUBE, frozenset())]
        for s in sorted(q, key=str):
            moves = self.vwaa.moves(s)
            if s in must_mark:
                moves = tuple(m for m in moves if m.marked)
            nxt: list[tuple[Cube, Config]] = []
            for c, t in partial:
                for m in moves:
                    c2 = c.conjoin(m.cube)
                    if c2 is None:
                        continue
                    t2 = t | m.targets
                    if forbidden and not forbidden.isdisjoint(t2):
                        continue
                    nxt.append((c2, t2))
            partial = prune(nxt)
            if not partial:
                break
        self._products[key] = partial
        return partial

    def edges(self, state: BaState) -> list[tuple[Cube, Config, int]]:
        q, i = state
        n = self.n
        i0 = 0 if i == n else i
        spawnable = self.spawnable(q)
        results: list[tuple[Cube, Config, int]] = []
        for j in range(i0, n + 1):
            required = self.acc[i0:j]
            must_mark = frozenset(b for b in required if b in q)
            forbidden = frozenset(b for b in required if b not in q and b in spawnable)
            partial = self.product(q, must_mark, forbidden)
            if not partial:
                break  # more requirements cannot give more edges
            results.extend((c, t, j) for c, t in partial)
        results.sort(
            key=lambda e: (
                cube_size(e[0]) + len(e[1]),
                -e[2],
                sorted(e[0].pos),
                sorted(e[0].neg),
                sorted(map(str, e[1])),
            )
        )
        kept: list[tuple[Cube, Config, int]] = []
        for c, t, j in results:
            if not any(kj >= j and kt <= t and c.implies(kc) for kc, kt, kj in kept):
                kept.append((c, t, j))
        return kept


def build_buchi(formula: Formula, props: tuple[str, ...]) -> Buchi:
    """The Büchi automaton of a formula in normal form, over ``props``.

    All levels of a configuration have the same language, so the initial level is free:
    level n (accepting, as ltl2ba does) often lets the initial state merge with its
    accepting twin, level 0 with its waiting one. Both are built (the second mostly from
    memoised products) and the smaller automaton is kept, level 0 on a tie."""
    builder = _Builder(Vwaa(formula))
    best = _reduced(builder, 0)
    if builder.n > 0:
        other = _reduced(builder, builder.n)
        if _size(other) < _size(best):
            best = other
    reduced = simplified(*simulation_reduced(*best))
    if _size(reduced) < _size(best):
        best = reduced
    return _named(*best, props)


def _size(r: Reduced) -> tuple[int, int]:
    return len(r[0]), sum(len(es) for es in r[0].values())


def _reduced(builder: _Builder, initial_level: int) -> Reduced:
    """Degeneralised automaton from ``initial_level``, then simplified to a fixpoint."""
    n = builder.n
    ids: dict[BaState, int] = {}
    graph: Graph = {}
    accepting: set[int] = set()
    todo: deque[BaState] = deque()

    def node(s: BaState) -> int:
        k = ids.get(s)
        if k is None:
            k = ids[s] = len(ids) + 1
            graph[k] = {}
            if s[1] == n:
                accepting.add(k)
            todo.append(s)
        return k

    init_ids = [node((c, initial_level)) for c in builder.vwaa.initial]
    while todo:
        s = todo.popleft()
        src = ids[s]
        for c, t, j in builder.edges(s):
            graph[src].setdefault(node((t, j)), []).append(c)
    # one initial state: 0 is a fresh copy of the union of the initial states' edges
    # (or the single initial state itself)
    if len(init_ids) == 1:
        initial = init_ids[0]
    else:
        initial = 0
        graph[0] = {}
        for k in init_ids:
            for w, cubes in graph[k].items():
                graph[0].setdefault(w, []).extend(cubes)
    graph = {v: {w: list(merge_cubes(cs)) for w, cs in es.items()} for v, es in graph.items()}
    return simplified(graph, accepting, initial)


def _named(graph: Graph, accepting: set[int], initial: int, props: tuple[str, ...]) -> Buchi:
    order: list[int] = [initial]
    seen = {initial}
    i = 0
    while i < len(order):
        v = order[i]
        i += 1
        for w in sorted(graph[v], key=lambda w: (min(_cube_key(c) for c in graph[v][w]), w)):
            if w not in seen:
                seen.add(w)
                order.append(w)
    name = {v: f"q{k}" for k, v in enumerate(order)}
    edges = [
        Edge(name[v], Guard(tuple(graph[v][w])), name[w])
        for v in order
        for w in sorted(graph[v], key=lambda w: order.index(w))
    ]
    return Buchi(
        props=props,
        states=tuple(name[v] for v in order),
        initial=(name[initial],),
        accepting=frozenset(name[v] for v in order if v in accepting),
        edges=tuple(edges),
    )


def _cube_key(c: Cube) -> tuple[int, list[str], list[str]]:
    return (cube_size(c), sorted(c.pos), sorted(c.neg))
