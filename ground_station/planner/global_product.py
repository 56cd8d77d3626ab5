"""The global product automaton G = T ⊗ B (Def. IV.1) and the potential ``fd`` of
Alg. 3 lines 1-6.

Design decisions:

* G is built forward from its initial states, so only reachable states exist.
* The structure (states, transitions) is built once; the weights are looked up in T at
  :func:`potential` time, so the adaptive mode can re-weight G when the known map changes
  without rebuilding it (a transition whose T weight became infinite simply drops out).
* Alg. 3 line 2, "remove the accepting states that cannot reach themselves", is done with
  Tarjan's strongly connected components over the finite-weight transitions: an
  accepting state survives iff it lies on a cycle.
* ``fd`` is a multi-source Dijkstra (plain heap) from the surviving accepting states on
  the reversed transitions; ``fd(q) = inf`` when q cannot reach them.
* States are ``(cell, buchi_state)`` tuples; pure, no I/O.
"""

from __future__ import annotations

import heapq
from collections.abc import Mapping
from dataclasses import dataclass

from ground_station.planner.automata import Buchi
from ground_station.planner.graph_search import cyclic_components, explore
from ground_station.planner.transition_system import TransitionSystem
from rhtl.grid import Cell

GState = tuple[Cell, str]
INF = float("inf")


@dataclass(frozen=True)
class GlobalProduct:
    states: tuple[GState, ...]
    initial: tuple[GState, ...]
    accepting: frozenset[GState]  # F_G before pruning (B-accepting component)
    successors: Mapping[GState, tuple[GState, ...]]


@dataclass(frozen=True)
class Potential:
    """``fd`` and the pruned accepting set for one weighting of G."""

    fd: Mapping[GState, float]
    accepting: frozenset[GState]  # F_G after Alg. 3 line 2


def build_global_product(ts: TransitionSystem, buchi: Buchi) -> GlobalProduct:
    """G = T ⊗ B restricted to the states reachable from Q_G,init."""
    init_label = ts.labels[ts.initial]
    initial: list[GState] = []
    for b0 in buchi.initial:
        for b1 in buchi.successors(b0, init_label):
            initial.append((ts.initial, b1))
    initial = list(dict.fromkeys(initial))
    t_succ = {q: ts.successors(q) for q in ts.states}

    def step(g: GState) -> tuple[GState, ...]:
        q, b = g
        out = [(q2, b2) for q2 in t_succ[q] for b2 in buchi.successors(b, ts.labels[q2])]
        return tuple(dict.fromkeys(out))

    successors = explore(initial, step)
    accepting = frozenset(g for g in successors if g[1] in buchi.accepting)
    return GlobalProduct(
        states=tuple(sorted(successors)),
        initial=tuple(initial),
        accepting=accepting,
        successors=successors,
    )


def potential(g: GlobalProduct, ts: TransitionSystem) -> Potential:
    """Alg. 3 lines 2 and 5 for the weights of ``ts``."""
    w = ts.weights
    succ = {s: [s2 for s2 in g.successors[s] if (s[0], s2[0]) in w] for s in g.states}
    on_cycle = {s for comp in cyclic_components(g.states, succ) for s in comp}
    accepting = frozenset(s for s in g.accepting if s in on_cycle)
    preds: dict[GState, list[tuple[GState, float]]] = {s: [] for s in g.states}
    for s, outs in succ.items():
        for s2 in outs:
            preds[s2].append((s, w[(s[0], s2[0])]))
    fd: dict[GState, float] = {s: INF for s in g.states}
    heap: list[tuple[float, GState]] = []
    for s in accepting:
        fd[s] = 0.0
        heap.append((0.0, s))
    heapq.heapify(heap)
    while heap:
        d, s = heapq.heappop(heap)
        if d > fd[s]:
            continue
        for p, wp in preds[s]:
            nd = d + wp
            if nd < fd[p]:
                fd[p] = nd
                heapq.heappush(heap, (nd, p))
    return Potential(fd=fd, accepting=accepting)
