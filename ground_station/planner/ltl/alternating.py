"""Very-weak alternating automaton (VWAA) of an LTL formula in normal form (Gastin–Oddoux).

States are the temporal subformulas (``U``, ``V``, ``<>``, ``[]``, ``X`` operands,
literals under ``X``); a configuration is a set of states read as their conjunction. A
*move* of a state is a pair (cube, set of successor states) from the one-step unfolding
of the formula, kept symbolic: a cube is a conjunction of literals, never a set of
letters.

Design decisions:

* Acceptance is transition-based, on the moves of *acceptance states*: a ``U`` or ``<>``
  state's move is *marked* when it leaves the state (the eventuality is met), as in
  Gastin–Oddoux. ``[]<>φ`` is a state of its own (a *recurrence* state, as in the
  LTL3BA line of work): its moves are ``δ(φ) ⊗ {self}`` (marked) and ``(true, {self})``
  (unmarked), and a run must take marked moves infinitely often. This keeps
  ``[]<>p1 && ... && []<>pn`` at one configuration instead of ltl2ba's 2^n.
* Move lists are pruned by domination: (c1, S1) is dropped when some (c2, S2) has
  c1 ⇒ c2, S2 ⊆ S1 and is marked whenever the first is.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass

from ground_station.planner.automata import TRUE_CUBE, Cube
from ground_station.planner.graph_search import explore
from ground_station.planner.ltl.syntax import (
    And,
    Const,
    Eventually,
    Formula,
    Globally,
    Next,
    Not,
    Or,
    Prop,
    Release,
    Until,
)

Config = frozenset[Formula]
Transition = tuple[Cube, Config]
EMPTY: Config = frozenset()


@dataclass(frozen=True)
class Move:
    cube: Cube
    targets: Config
    marked: bool


def is_recurrence(f: Formula) -> bool:
    return isinstance(f, Globally) and isinstance(f.arg, Eventually)


def is_acceptance_state(f: Formula) -> bool:
    """States that carry an acceptance condition (eventualities and recurrences)."""
    return isinstance(f, Until | Eventually) or is_recurrence(f)


def cube_size(c: Cube) -> int:
    return len(c.pos) + len(c.neg)


def prune(transitions: Iterable[Transition]) -> list[Transition]:
    """Drop duplicate and dominated transitions (weaker cube and fewer targets wins)."""
    # Sizes suffice for correctness (a dominating transition is never larger); callers
    # that need a deterministic order sort the result themselves.
    uniq = sorted(set(transitions), key=lambda t: len(t[0].pos) + len(t[0].neg) + len(t[1]))
    kept: list[Transition] = []
    for c, s in uniq:
        if not any(k_s <= s and c.implies(k_c) for k_c, k_s in kept):
            kept.append((c, s))
    return kept


def product(a: Sequence[Transition], b: Sequence[Transition]) -> list[Transition]:
    out: list[Transition] = []
    for c1, s1 in a:
        for c2, s2 in b:
            c = c1.conjoin(c2)
            if c is not None:
                out.append((c, s1 | s2))
    return prune(out)


def bar(f: Formula) -> list[Config]:
    """The configurations (sets of states) whose disjunction is equivalent to ``f``."""
    if isinstance(f, Const):
        return [EMPTY] if f.value else []
    if isinstance(f, And):
        acc: list[Config] = [EMPTY]
        for a in f.args:
            acc = [x | y for x in acc for y in bar(a)]
        return _minimal_sets(acc)
    if isinstance(f, Or):
        return _minimal_sets([c for a in f.args for c in bar(a)])
    return [frozenset([f])]


def _minimal_sets(sets: Iterable[Config]) -> list[Config]:
    ordered = sorted(set(sets), key=lambda s: (len(s), sorted(map(str, s))))
    kept: list[Config] = []
    for s in ordered:
        if not any(k <= s for k in kept):
            kept.append(s)
    return kept


class Unfolding:
    """One-step unfoldings (``delta``) and state moves, computed lazily and memoised."""

    def __init__(self) -> None:
        self._delta: dict[Formula, list[Transition]] = {}
        self._moves: dict[Formula, tuple[Move, ...]] = {}

    def delta(self, f: Formula) -> list[Transition]:
        """One-step unfolding of any normal-form formula as pruned (cube, targets) pairs."""
        hit = self._delta.get(f)
        if hit is not None:
            return hit
        out: list[Transition]
        if isinstance(f, Const):
            out = [(TRUE_CUBE, EMPTY)] if f.value else []
        elif isinstance(f, Prop):
            out = [(Cube(pos=frozenset([f.name])), EMPTY)]
        elif isinstance(f, Not) and isinstance(f.arg, Prop):
            out = [(Cube(neg=frozenset([f.arg.name])), EMPTY)]
        elif isinstance(f, And):
            out = [(TRUE_CUBE, EMPTY)]
            for a in f.args:
                out = product(out, self.delta(a))
                if not out:
                    break
        elif isinstance(f, Or):
            out = prune(t for a in f.args for t in self.delta(a))
        else:
            out = prune((m.cube, m.targets) for m in self.moves(f))
        self._delta[f] = out
        return out

    def moves(self, q: Formula) -> tuple[Move, ...]:
        """The moves of state ``q`` (marked = accepting for an acceptance state)."""
        hit = self._moves.get(q)
        if hit is not None:
            return hit
        me: Config = frozenset([q])
        raw: list[Move]
        if isinstance(q, Until):
            raw = [Move(c, s, True) for c, s in self.delta(q.right)]
            raw += [Move(c, s | me, False) for c, s in self.delta(q.left)]
        elif isinstance(q, Eventually):
            raw = [Move(c, s, True) for c, s in self.delta(q.arg)]
            raw.append(Move(TRUE_CUBE, me, False))
        elif is_recurrence(q):
            assert isinstance(q, Globally) and isinstance(q.arg, Eventually)
            raw = [Move(c, s | me, True) for c, s in self.delta(q.arg.arg)]
            raw.append(Move(TRUE_CUBE, me, False))
        elif isinstance(q, Globally):
            raw = [Move(c, s | me, False) for c, s in self.delta(q.arg)]
        elif isinstance(q, Release):
            raw = [Move(c, s, False) for c, s in product(self.delta(q.right), self.delta(q.left))]
            raw += [Move(c, s | me, False) for c, s in self.delta(q.right)]
        elif isinstance(q, Next):
            raw = [Move(TRUE_CUBE, s, False) for s in bar(q.arg)]
        elif isinstance(q, Prop | Not | Const):
            raw = [Move(c, s, False) for c, s in self.delta(q)]
        else:  # pragma: no cover - And/Or are never states (bar splits them)
            raise TypeError(f"{q} is not a VWAA state")
        moves = tuple(_prune_moves(raw))
        self._moves[q] = moves
        return moves


class Vwaa(Unfolding):
    """The VWAA of a formula in normal form: initial configurations and the ordered
    acceptance states reachable from them."""

    def __init__(self, formula: Formula) -> None:
        super().__init__()
        self.formula = formula
        self.initial: list[Config] = bar(formula)
        self.acceptance: tuple[Formula, ...] = tuple(
            sorted((q for q in self.reachable_states() if is_acceptance_state(q)), key=str)
        )

    def reachable_states(self) -> list[Formula]:
        """The states reachable from the initial configurations, in depth-first order."""
        roots = [q for c in self.initial for q in sorted(c, key=str)]
        return list(explore(roots, lambda q: [t for m in self.moves(q) for t in m.targets]))


def _prune_moves(moves: list[Move]) -> list[Move]:
    uniq = sorted(
        set(moves),
        key=lambda m: (
            cube_size(m.cube) + len(m.targets),
            not m.marked,
            sorted(m.cube.pos),
            sorted(m.cube.neg),
            sorted(map(str, m.targets)),
        ),
    )
    if len(uniq) == 1:
        return uniq
    kept: list[Move] = []
    for m in uniq:
        if not any(
            k.targets <= m.targets and m.cube.implies(k.cube) and (k.marked or not m.marked)
            for k in kept
        ):
            kept.append(m)
    return kept
