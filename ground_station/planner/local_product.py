"""The local product automaton L = U ⊗ A (Def. IV.2) and its search (Alg. 3 lines 13-19).

Design decisions:

* L is never materialised: a breadth-first search (all weights of U are 1) runs over the
  pairs (cell, DFA state) reachable from ``q_L,init = (init, δ_A(q_A,init, h_U(init)))``.
* DFA states from which no accepting state is reachable are pruned (they can never end a
  satisfying local plan).
* An accepting state of L always has the ``end`` cell; following the issue, a plan's
  ``d_cell`` is measured from the cell from which ``end`` is entered. So the search
  returns, for every cell that may enter ``end`` with an accepting DFA successor, the
  shortest such plan: its length and its first move.
* Ties between equally short paths are broken by a fixed move order — south, west,
  north, east, stay — so the first move is the first one in that order that lies on a
  shortest path. Deterministic, documented, and it is what the paper's Fig. 3 shows.
* Staying in place is a move of U (legal, weight 1). A plan that enters ``end`` from the
  initial cell has the vehicle stay where it is.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

from ground_station.planner.automata import Dfa
from ground_station.planner.graph_search import reachable
from ground_station.planner.local_formula import END
from ground_station.planner.local_system import LocalSystem
from rhtl.grid import Cell

_END_LETTER = frozenset({END})
_EMPTY: frozenset[str] = frozenset()


@dataclass(frozen=True)
class LocalPlan:
    end_cell: Cell  # the cell from which `end` is entered
    length: int  # moves from the initial cell to end_cell
    next_cell: Cell  # first cell of the plan (the initial cell when length == 0)
    trace: Callable[[], tuple[Cell, ...]] | None = field(default=None, compare=False, repr=False)

    def cells(self) -> tuple[Cell, ...]:
        """The whole plan, initial cell to ``end_cell`` (rebuilt on demand)."""
        if self.trace is None:
            return (self.next_cell,) if self.length == 0 else ()
        return self.trace()


class DfaTables:
    """Memoised transitions, live states and end-acceptance of one DFA."""

    def __init__(self, dfa: Dfa) -> None:
        self.dfa = dfa
        self._step: dict[tuple[str, frozenset[str]], str] = {}
        self.live = _live_states(dfa)
        self.accepts_end = {s: dfa.step(s, _END_LETTER) in dfa.accepting for s in dfa.states}

    def step(self, state: str, letter: frozenset[str]) -> str:
        key = (state, letter)
        nxt = self._step.get(key)
        if nxt is None:
            nxt = self.dfa.step(state, letter)
            self._step[key] = nxt
        return nxt


def search_local_product(u: LocalSystem, tables: DfaTables) -> dict[Cell, LocalPlan]:
    """Shortest accepting plans of L, one per ``end``-entering cell."""
    w = u.window
    if w is None or not w.order:
        raise ValueError("the local system must come from build_local_system (it needs its window)")
    order, index, nbrs = w.order, w.index, w.nbrs
    n = len(order)
    allowed = bytearray(n)
    for cell in u.cells:
        allowed[index[cell]] = 1
    # letters: 0 is the empty label
    letter_ids: dict[frozenset[str], int] = {_EMPTY: 0}
    letter_of = [0] * n
    for cell, lab in u.labels.items():
        i = index.get(cell)
        if i is not None and lab:
            letter_of[i] = letter_ids.setdefault(lab, len(letter_ids))
    letters = list(letter_ids)
    # the DFA restricted to live states, as integer tables
    dfa = tables.dfa
    live = [s for s in dfa.states if s in tables.live]
    a_id = {s: k for k, s in enumerate(live)}
    na = len(live)
    trans = [[a_id.get(tables.step(s, lab), -1) for lab in letters] for s in live]
    acc_end = [tables.accepts_end[s] for s in live]
    is_end = bytearray(n)
    for cell in u.end_cells:
        is_end[index[cell]] = 1
    remaining = len(u.end_cells)
    init = index[u.init]
    a0 = a_id.get(tables.step(dfa.initial, letters[letter_of[init]]), -1)
    plans: dict[Cell, LocalPlan] = {}
    if a0 < 0:
        return plans
    # a letter that kills every live state (an avoidance request) blocks its cell outright
    for i in range(n):
        lid = letter_of[i]
        if lid and allowed[i] and all(trans[a][lid] < 0 for a in range(na)):
            allowed[i] = 0
    found = bytearray(n)
    seen = bytearray(n * na)
    first = [0] * (n * na)
    parent = [-1] * (n * na)

    def tracer(state: int) -> Callable[[], tuple[Cell, ...]]:
        def trace() -> tuple[Cell, ...]:
            out = []
            x = state
            while x >= 0:
                out.append(order[x // na])
                x = parent[x]
            return tuple(reversed(out))

        return trace

    seen[init * na + a0] = 1
    first[init * na + a0] = init
    frontier = [(init, a0)]
    d = 0
    while frontier:
        nxt: list[tuple[int, int]] = []
        for c, a in frontier:
            s = c * na + a
            f = first[s] if d else -1
            if is_end[c] and acc_end[a] and not found[c]:
                found[c] = 1
                plans[order[c]] = LocalPlan(
                    end_cell=order[c], length=d, next_cell=order[first[s]], trace=tracer(s)
                )
                remaining -= 1
                if remaining == 0:
                    return plans
            row = trans[a]
            for m in nbrs[c]:
                if allowed[m]:
                    a2 = row[letter_of[m]]
                    if a2 >= 0:
                        s2 = m * na + a2
                        if not seen[s2]:
                            seen[s2] = 1
                            first[s2] = m if f < 0 else f
                            parent[s2] = s
                            nxt.append((m, a2))
            a2 = row[letter_of[c]]  # stay: a new state only if re-reading the label moves A
            if a2 >= 0 and a2 != a:
                s2 = c * na + a2
                if not seen[s2]:
                    seen[s2] = 1
                    first[s2] = c if f < 0 else f
                    parent[s2] = s
                    nxt.append((c, a2))
        frontier = nxt
        d += 1
    return plans


def _live_states(dfa: Dfa) -> frozenset[str]:
    """DFA states from which an accepting state is reachable."""
    preds: dict[str, set[str]] = {s: set() for s in dfa.states}
    for e in dfa.edges:
        if not e.guard.is_false:
            preds[e.dst].add(e.src)
    return frozenset(reachable(dfa.accepting, preds))
