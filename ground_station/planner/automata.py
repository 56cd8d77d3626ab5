"""Automata data structures shared by the translators and the planner (pure).

Guards stay symbolic: a :class:`Guard` is a disjunction of :class:`Cube` s, each a
conjunction of positive and negative literals over atomic propositions, as in ltl2ba's
never claims. A letter of the alphabet 2^AP is a set of the propositions that hold; the
automata never enumerate 2^AP.

* :class:`Buchi` is a (non-deterministic) Büchi automaton with state-based acceptance
  (Def. II.2 of the paper).
* :class:`Dfa` is a complete deterministic finite automaton (Def. II.3): the guards
  leaving a state are pairwise disjoint and cover every letter.

Both are frozen; states are strings with stable names for a given formula.
"""

from __future__ import annotations

from collections.abc import Iterable
from collections.abc import Set as AbstractSet
from dataclasses import dataclass, field


@dataclass(frozen=True, order=True)
class Cube:
    """A conjunction of literals: every proposition of ``pos`` holds and none of ``neg``.
    The empty cube is ``true``."""

    pos: frozenset[str] = frozenset()
    neg: frozenset[str] = frozenset()

    def holds(self, letter: AbstractSet[str]) -> bool:
        return self.pos <= letter and self.neg.isdisjoint(letter)

    def is_consistent(self) -> bool:
        return self.pos.isdisjoint(self.neg)

    def conjoin(self, other: Cube) -> Cube | None:
        """The conjunction, or None when it is unsatisfiable."""
        c = Cube(self.pos | other.pos, self.neg | other.neg)
        return c if c.is_consistent() else None

    def implies(self, other: Cube) -> bool:
        """True when every letter satisfying ``self`` satisfies ``other``."""
        return other.pos <= self.pos and other.neg <= self.neg

    def to_spin(self) -> str:
        lits = [*sorted(self.pos), *(f"!{p}" for p in sorted(self.neg))]
        if not lits:
            return "true"
        return " && ".join(lits)


TRUE_CUBE = Cube()


@dataclass(frozen=True)
class Guard:
    """A disjunction of cubes. No cubes is ``false``; a ``true`` cube is ``true``."""

    cubes: tuple[Cube, ...] = ()

    @staticmethod
    def of(cubes: Iterable[Cube]) -> Guard:
        """A guard with implied cubes removed and a canonical order."""
        uniq = sorted(
            set(cubes), key=lambda c: (len(c.pos) + len(c.neg), sorted(c.pos), sorted(c.neg))
        )
        kept: list[Cube] = []
        for c in uniq:
            if not any(c.implies(k) for k in kept):
                kept.append(c)
        return Guard(tuple(kept))

    def holds(self, letter: AbstractSet[str]) -> bool:
        return any(c.holds(letter) for c in self.cubes)

    @property
    def is_false(self) -> bool:
        return not self.cubes

    @property
    def is_true(self) -> bool:
        return any(not c.pos and not c.neg for c in self.cubes)

    def props(self) -> frozenset[str]:
        out: set[str] = set()
        for c in self.cubes:
            out |= c.pos | c.neg
        return frozenset(out)

    def to_spin(self) -> str:
        """Spin syntax: ``(a && !b) || (c)``; ``true``/``false``."""
        if not self.cubes:
            return "false"
        if self.is_true:
            return "true"
        if len(self.cubes) == 1:
            return self.cubes[0].to_spin()
        return " || ".join(f"({c.to_spin()})" for c in self.cubes)


@dataclass(frozen=True)
class Edge:
    src: str
    guard: Guard
    dst: str


def _edges_by_source(
    states: tuple[str, ...], edges: tuple[Edge, ...]
) -> dict[str, tuple[Edge, ...]]:
    """Every state's out-edges, in the order of ``edges`` (an empty tuple for none)."""
    out: dict[str, list[Edge]] = {s: [] for s in states}
    for e in edges:
        out[e.src].append(e)
    return {s: tuple(es) for s, es in out.items()}


@dataclass(frozen=True)
class Buchi:
    """A Büchi automaton over 2^props with accepting states."""

    props: tuple[str, ...]
    states: tuple[str, ...]
    initial: tuple[str, ...]
    accepting: frozenset[str]
    edges: tuple[Edge, ...]
    _out: dict[str, tuple[Edge, ...]] = field(default_factory=dict, compare=False, repr=False)

    def __post_init__(self) -> None:
        self._out.update(_edges_by_source(self.states, self.edges))

    def out_edges(self, state: str) -> tuple[Edge, ...]:
        return self._out[state]

    def successors(self, state: str, letter: AbstractSet[str]) -> tuple[str, ...]:
        """States reachable from ``state`` reading ``letter`` (in a stable order, no repeats)."""
        return tuple(dict.fromkeys(e.dst for e in self._out[state] if e.guard.holds(letter)))


@dataclass(frozen=True)
class Dfa:
    """A complete DFA over 2^props. ``step`` is total."""

    props: tuple[str, ...]
    states: tuple[str, ...]
    initial: str
    accepting: frozenset[str]
    edges: tuple[Edge, ...]
    _out: dict[str, tuple[Edge, ...]] = field(default_factory=dict, compare=False, repr=False)
    _memo: dict[tuple[str, frozenset[str]], str] = field(
        default_factory=dict, compare=False, repr=False
    )

    def __post_init__(self) -> None:
        self._out.update(_edges_by_source(self.states, self.edges))

    def out_edges(self, state: str) -> tuple[Edge, ...]:
        return self._out[state]

    def step(self, state: str, letter: AbstractSet[str]) -> str:
        """The unique successor of ``state`` on ``letter``. Propositions outside
        ``props`` are ignored."""
        key = (state, frozenset(letter) & frozenset(self.props))
        hit = self._memo.get(key)
        if hit is not None:
            return hit
        for e in self._out[state]:
            if e.guard.holds(key[1]):
                self._memo[key] = e.dst
                return e.dst
        raise ValueError(f"DFA is not complete: no edge from {state} on {sorted(key[1])}")

    def accepts(self, word: Iterable[AbstractSet[str]]) -> bool:
        s = self.initial
        for letter in word:
            s = self.step(s, letter)
        return s in self.accepting
