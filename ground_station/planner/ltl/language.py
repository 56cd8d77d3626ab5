"""Language checks on automata: lasso membership and emptiness of an intersection.

Used by the tests (an automaton is checked against :mod:`.semantics` on lassos, and
against spin by exact language comparison) and available to other parts' tests.

* :func:`buchi_accepts_lasso` builds the product of the automaton with the lasso's
  position graph (position ``i`` steps to ``i + 1``, the last one back to the loop start)
  and searches an accepting cycle: a non-trivial strongly connected component, reachable
  from an initial product node, that contains an accepting state.
* :func:`intersection_is_empty` builds the product of two Büchi automata on the fly
  (guards conjoined cube by cube) and looks for a reachable non-trivial SCC that contains
  an accepting state of each; such an SCC has a cycle through both, i.e. a common word.
"""

from __future__ import annotations

from collections.abc import Sequence
from collections.abc import Set as AbstractSet

from ground_station.planner.automata import Buchi
from ground_station.planner.graph_search import cyclic_components, explore


def buchi_accepts_lasso(
    buchi: Buchi, prefix: Sequence[AbstractSet[str]], loop: Sequence[AbstractSet[str]]
) -> bool:
    """True iff ``buchi`` accepts the infinite word ``prefix · loop^ω``."""
    if not loop:
        raise ValueError("the loop of a lasso must not be empty")
    letters = [frozenset(x) for x in prefix] + [frozenset(x) for x in loop]
    n = len(letters)
    nxt_pos = [*range(1, n), len(prefix)]

    def step(v: tuple[str, int]) -> list[tuple[str, int]]:
        s, i = v
        return [(t, nxt_pos[i]) for t in buchi.successors(s, letters[i])]

    succ = explore([(s, 0) for s in buchi.initial], step)
    return any(
        any(s in buchi.accepting for s, _ in comp) for comp in cyclic_components(succ.keys(), succ)
    )


def intersection_is_empty(a: Buchi, b: Buchi) -> bool:
    """True iff no infinite word is accepted by both ``a`` and ``b``."""

    def step(v: tuple[str, str]) -> list[tuple[str, str]]:
        s, t = v
        out: list[tuple[str, str]] = []
        for e in a.out_edges(s):
            for f in b.out_edges(t):
                if any(c1.conjoin(c2) is not None for c1 in e.guard.cubes for c2 in f.guard.cubes):
                    out.append((e.dst, f.dst))
        return list(dict.fromkeys(out))

    succ = explore([(s, t) for s in a.initial for t in b.initial], step)
    for comp in cyclic_components(succ.keys(), succ):
        if any(s in a.accepting for s, _ in comp) and any(t in b.accepting for _, t in comp):
            return False
    return True
