"""Graph searches shared by the automaton constructions and the products.

The global product (Alg. 3 line 2: accepting states on a cycle), the local product (live
DFA states), the Büchi reductions (useful and reachable states) and the language checks
(accepting cycles of a product) all need the same three searches; they are here once.

Design decisions:

* A graph is a mapping from a node to its successors; nodes are any hashable values.
  Nothing is materialised that the caller did not ask for.
* Everything is iterative (no recursion limit on large automata) and deterministic: roots
  and successors are visited in the order given, so a caller that wants a canonical order
  passes sorted input.
* Pure: no I/O, no clocks.
"""

from __future__ import annotations

from collections.abc import Callable, Collection, Hashable, Iterable, Mapping
from typing import TypeVar

N = TypeVar("N", bound=Hashable)


def reachable(roots: Iterable[N], succ: Mapping[N, Iterable[N]]) -> set[N]:
    """The roots and every node reachable from them along ``succ`` (depth first)."""
    seen = set(roots)
    todo = list(seen)
    while todo:
        v = todo.pop()
        for w in succ[v]:
            if w not in seen:
                seen.add(w)
                todo.append(w)
    return seen


def explore(roots: Iterable[N], step: Callable[[N], Iterable[N]]) -> dict[N, tuple[N, ...]]:
    """The part of an implicit graph reachable from ``roots``: each reached node mapped to
    ``tuple(step(node))``, keys in the order the nodes were expanded (depth first);
    ``step`` is called once per reached node."""
    succ: dict[N, tuple[N, ...]] = {}
    todo = list(roots)
    while todo:
        v = todo.pop()
        if v in succ:
            continue
        nxt = tuple(step(v))
        succ[v] = nxt
        todo.extend(w for w in nxt if w not in succ)
    return succ


def cyclic_components(nodes: Iterable[N], succ: Mapping[N, Collection[N]]) -> list[list[N]]:
    """The strongly connected components that contain a cycle (more than one node, or one
    node with a self-loop), by Tarjan's algorithm (iterative), in the order it completes
    them (successors before predecessors). Every successor must be a key of ``succ``."""
    index: dict[N, int] = {}
    low: dict[N, int] = {}
    on_stack: set[N] = set()
    stack: list[N] = []
    out: list[list[N]] = []
    counter = 0
    for root in nodes:
        if root in index:
            continue
        index[root] = low[root] = counter
        counter += 1
        stack.append(root)
        on_stack.add(root)
        work = [(root, iter(succ[root]))]
        while work:
            v, it = work[-1]
            pushed = False
            for w in it:
                if w not in index:
                    index[w] = low[w] = counter
                    counter += 1
                    stack.append(w)
                    on_stack.add(w)
                    work.append((w, iter(succ[w])))
                    pushed = True
                    break
                if w in on_stack:
                    low[v] = min(low[v], index[w])
            if pushed:
                continue
            work.pop()
            if work:
                parent = work[-1][0]
                low[parent] = min(low[parent], low[v])
            if low[v] == index[v]:
                comp: list[N] = []
                while True:
                    x = stack.pop()
                    on_stack.discard(x)
                    comp.append(x)
                    if x == v:
                        break
                if len(comp) > 1 or v in succ[v]:
                    out.append(comp)
    return out
