"""Language-preserving reductions of Büchi automata given as graphs with cube guards.

A graph maps each state (an int) to its successors, each with the list of cubes (a
disjunction) labelling that edge; ``accepting`` is the set of accepting states. Used by
:mod:`.buchi` on the degeneralised automaton.

* :func:`simplified`: states that cannot reach an accepting cycle (Tarjan SCCs) or are
  unreachable are dropped and bisimilar states (same acceptance, same guarded successors
  by block) merged, repeated to a fixpoint.
* :func:`simulation_reduced`: a direct simulation, checked cube by cube (conservative,
  so still a simulation), merges mutually simulating states and drops edges to "little
  brothers"; quadratic, so only for automata of at most ``SIMULATION_MAX_STATES``.
* :func:`merge_cubes`: a canonical, simplified disjunction of cubes (memoised).
"""

from __future__ import annotations

from collections.abc import Iterable
from functools import lru_cache

from ground_station.planner.automata import Cube, Guard
from ground_station.planner.graph_search import cyclic_components, reachable

Graph = dict[int, dict[int, list[Cube]]]
Reduced = tuple[Graph, set[int], int]


def merge_cubes(cubes: Iterable[Cube]) -> tuple[Cube, ...]:
    """A simplified, canonically ordered disjunction: implied cubes removed and pairs
    ``x && c`` / ``!x && c`` merged into ``c`` until nothing changes."""
    key = frozenset(cubes)
    if len(key) == 1:
        return tuple(key)
    return _merge_cubes(key)


@lru_cache(maxsize=8192)
def _merge_cubes(cubes: frozenset[Cube]) -> tuple[Cube, ...]:
    cur = set(cubes)
    changed = True
    while changed:
        changed = False
        kept = Guard.of(cur).cubes
        cur = set(kept)
        for c in kept:
            for p in c.pos:
                other = Cube(c.pos - {p}, c.neg | {p})
                if other in cur:
                    cur.discard(c)
                    cur.discard(other)
                    cur.add(Cube(c.pos - {p}, c.neg))
                    changed = True
                    break
            if changed:
                break
    return Guard.of(cur).cubes


def _useful_states(graph: Graph, accepting: set[int]) -> set[int]:
    """States from which an accepting cycle is reachable."""
    nodes = sorted(graph)
    succ = {v: sorted(graph[v]) for v in nodes}
    good: set[int] = set()
    for comp in cyclic_components(nodes, succ):
        if any(v in accepting for v in comp):
            good.update(comp)
    pred: dict[int, set[int]] = {v: set() for v in nodes}
    for v in nodes:
        for w in succ[v]:
            pred[w].add(v)
    return reachable(good, pred)


def _quotient_bisimilar(graph: Graph, accepting: set[int], initial: int) -> Reduced:
    nodes = sorted(graph)
    block = {v: (1 if v in accepting else 0) for v in nodes}
    count = len(set(block.values()))
    while True:
        sigs: dict[int, tuple[object, ...]] = {}
        for v in nodes:
            by_block: dict[int, list[Cube]] = {}
            for w, cubes in graph[v].items():
                by_block.setdefault(block[w], []).extend(cubes)
            sig = tuple(sorted((b, merge_cubes(cs)) for b, cs in by_block.items()))
            sigs[v] = (block[v], sig)
        ids: dict[tuple[object, ...], int] = {}
        new_block = {v: ids.setdefault(sigs[v], len(ids)) for v in nodes}
        if len(ids) == count:
            break
        block, count = new_block, len(ids)
    first_of_block: dict[int, int] = {}
    for v in nodes:
        first_of_block.setdefault(block[v], v)
    return _quotient(graph, accepting, initial, {v: first_of_block[block[v]] for v in nodes})


def _quotient(graph: Graph, accepting: set[int], initial: int, rep: dict[int, int]) -> Reduced:
    """Every state replaced by its representative ``rep[v]`` (a representative is its own):
    a representative keeps its own edges, redirected to representatives, cubes merged."""
    out: Graph = {}
    for v in sorted(graph):
        if rep[v] != v:
            continue
        edges: dict[int, list[Cube]] = {}
        for w, cubes in graph[v].items():
            edges.setdefault(rep[w], []).extend(cubes)
        out[v] = {w: list(merge_cubes(cs)) for w, cs in edges.items()}
    return out, {v for v in out if v in accepting}, rep[initial]


def simplified(graph: Graph, accepting: set[int], initial: int) -> Reduced:
    """Useless and unreachable states removed, bisimilar states merged, to a fixpoint."""
    while True:
        size = (len(graph), sum(len(es) for es in graph.values()))
        reached: set[int] = reachable([initial], graph)
        keep = _useful_states(graph, accepting) & reached
        keep.add(initial)
        graph = {
            v: {w: cs for w, cs in es.items() if w in keep} for v, es in graph.items() if v in keep
        }
        accepting = accepting & keep
        graph, accepting, initial = _quotient_bisimilar(graph, accepting, initial)
        if (len(graph), sum(len(es) for es in graph.values())) == size:
            break
    return graph, accepting, initial


SIMULATION_MAX_STATES = 64


def _direct_simulation(graph: Graph, accepting: set[int]) -> set[tuple[int, int]]:
    """Pairs (q, r), q != r, such that r directly simulates q: r accepts if q does, and
    every cube of every edge of q is implied by a cube of an edge of r whose target
    simulates q's target (a conservative, cube-wise check: still a simulation)."""
    states = sorted(graph)
    rel = {
        (q, r) for q in states for r in states if q != r and (q not in accepting or r in accepting)
    }
    changed = True
    while changed:
        changed = False
        for q, r in sorted(rel):
            ok = all(
                any(
                    (q2 == r2 or (q2, r2) in rel) and any(c.implies(c2) for c2 in cs2)
                    for r2, cs2 in graph[r].items()
                )
                for q2, cs in graph[q].items()
                for c in cs
            )
            if not ok:
                rel.discard((q, r))
                changed = True
    return rel


def simulation_reduced(graph: Graph, accepting: set[int], initial: int) -> Reduced:
    """Merge mutually simulating states, then drop edge cubes to a simulated state when a
    covering cube of the same state leads to a state simulating it (little brothers)."""
    if len(graph) > SIMULATION_MAX_STATES:
        return graph, accepting, initial
    rel = _direct_simulation(graph, accepting)
    rep = {v: v for v in graph}
    for v in sorted(graph):
        for w in sorted(graph):
            if w < v and (v, w) in rel and (w, v) in rel and rep[w] == w:
                rep[v] = w
                break
    if any(rep[v] != v for v in graph):
        graph, accepting, initial = _quotient(graph, accepting, initial, rep)
        rel = _direct_simulation(graph, accepting)
    pruned: Graph = {}
    for v, es in graph.items():
        out: dict[int, list[Cube]] = {}
        for w, cubes in es.items():
            kept = [
                c
                for c in cubes
                if not any(
                    (w, w2) in rel and (w2, w) not in rel and any(c.implies(c2) for c2 in cs2)
                    for w2, cs2 in es.items()
                    if w2 != w
                )
            ]
            if kept:
                out[w] = kept
        pruned[v] = out
    return pruned, accepting, initial
