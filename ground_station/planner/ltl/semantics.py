"""Exact LTL semantics, evaluated directly on words: the test oracle for the translators.

Deliberately independent of the translators (it does not use the normal form, the
automata or any simplification), so that a bug there cannot hide itself:

* :func:`holds_on_lasso` decides ``u·v^ω ⊨ φ`` for an ultimately periodic word. The word
  has ``len(u) + len(v)`` distinct positions; position ``i``'s successor is ``i + 1``
  except that the last one loops back to ``len(u)``. Every subformula is evaluated at all
  positions bottom-up; ``U`` is the least and ``V``/``R`` the greatest fixpoint of its
  one-step unfolding on that finite graph.
* :func:`holds_on_finite_cosafe` decides whether a finite word is an *informative good
  prefix* of an scLTL formula: its eventualities are all met inside the word (so every
  extension satisfies the formula). It is the strong finite semantics of the negation
  normal form where, past the end of the word, no proposition holds *and no negated
  proposition holds either* (nothing is known there): ``true`` holds, literals do not,
  ``X φ``, ``φ U ψ`` and ``<> ψ`` reduce to ``φ``/``ψ`` there. ``X`` is strong.
"""

from __future__ import annotations

from collections.abc import Sequence
from collections.abc import Set as AbstractSet

from ground_station.planner.ltl.parser import parse
from ground_station.planner.ltl.syntax import (
    And,
    Const,
    Eventually,
    Formula,
    Globally,
    Iff,
    Implies,
    Next,
    Not,
    Or,
    Prop,
    Release,
    Until,
)

Word = Sequence[AbstractSet[str]]


def _as_formula(formula: str | Formula) -> Formula:
    return parse(formula) if isinstance(formula, str) else formula


def holds_on_lasso(formula: str | Formula, prefix: Word, loop: Word) -> bool:
    """True iff the infinite word ``prefix · loop^ω`` satisfies ``formula``."""
    if not loop:
        raise ValueError("the loop of a lasso must not be empty")
    f = _as_formula(formula)
    letters = [frozenset(x) for x in prefix] + [frozenset(x) for x in loop]
    n = len(letters)
    succ = [*range(1, n), len(prefix)]
    memo: dict[Formula, list[bool]] = {}

    def ev(g: Formula) -> list[bool]:
        hit = memo.get(g)
        if hit is not None:
            return hit
        out: list[bool]
        if isinstance(g, Const):
            out = [g.value] * n
        elif isinstance(g, Prop):
            out = [g.name in a for a in letters]
        elif isinstance(g, Not):
            out = [not x for x in ev(g.arg)]
        elif isinstance(g, And):
            vals = [ev(a) for a in g.args]
            out = [all(v[i] for v in vals) for i in range(n)]
        elif isinstance(g, Or):
            vals = [ev(a) for a in g.args]
            out = [any(v[i] for v in vals) for i in range(n)]
        elif isinstance(g, Implies):
            a, b = ev(g.left), ev(g.right)
            out = [(not a[i]) or b[i] for i in range(n)]
        elif isinstance(g, Iff):
            a, b = ev(g.left), ev(g.right)
            out = [a[i] == b[i] for i in range(n)]
        elif isinstance(g, Next):
            a = ev(g.arg)
            out = [a[succ[i]] for i in range(n)]
        elif isinstance(g, Until | Eventually):
            a = [True] * n if isinstance(g, Eventually) else ev(g.left)
            b = ev(g.arg if isinstance(g, Eventually) else g.right)
            out = [False] * n
            changed = True
            while changed:  # least fixpoint
                changed = False
                for i in reversed(range(n)):
                    v = b[i] or (a[i] and out[succ[i]])
                    if v != out[i]:
                        out[i] = v
                        changed = True
        elif isinstance(g, Release | Globally):
            a = [False] * n if isinstance(g, Globally) else ev(g.left)
            b = ev(g.arg if isinstance(g, Globally) else g.right)
            out = [True] * n
            changed = True
            while changed:  # greatest fixpoint
                changed = False
                for i in reversed(range(n)):
                    v = b[i] and (a[i] or out[succ[i]])
                    if v != out[i]:
                        out[i] = v
                        changed = True
        else:  # pragma: no cover
            raise TypeError(f"unknown formula node {g!r}")
        memo[g] = out
        return out

    return ev(f)[0]


def holds_on_finite_cosafe(formula: str | Formula, word: Word) -> bool:
    """True iff the finite ``word`` is an informative good prefix of the scLTL ``formula``
    (raises ValueError if the formula is not syntactically co-safe)."""
    f = _as_formula(formula)
    letters = [frozenset(x) for x in word]
    n = len(letters)
    memo: dict[tuple[Formula, bool], list[bool]] = {}

    # ev(g, neg) evaluates g (negated if neg) in negation normal form at positions 0..n,
    # position n standing for "after the word".
    def ev(g: Formula, neg: bool) -> list[bool]:
        key = (g, neg)
        hit = memo.get(key)
        if hit is not None:
            return hit
        out: list[bool]
        if isinstance(g, Const):
            out = [g.value != neg] * (n + 1)
        elif isinstance(g, Prop):
            out = [(g.name in a) != neg for a in letters] + [False]
        elif isinstance(g, Not):
            out = ev(g.arg, not neg)
        elif isinstance(g, And | Or):
            vals = [ev(a, neg) for a in g.args]
            conj = isinstance(g, And) != neg
            out = [(all if conj else any)(v[i] for v in vals) for i in range(n + 1)]
        elif isinstance(g, Implies):
            out = ev(Or((Not(g.left), g.right)), neg)
        elif isinstance(g, Iff):
            both = Or((And((g.left, g.right)), And((Not(g.left), Not(g.right)))))
            differ = Or((And((g.left, Not(g.right))), And((Not(g.left), g.right))))
            out = ev(differ if neg else both, False)
        elif isinstance(g, Next):
            a = ev(g.arg, neg)
            out = [a[min(i + 1, n)] for i in range(n + 1)]
        elif (isinstance(g, Until | Eventually) and not neg) or (
            isinstance(g, Release | Globally) and neg
        ):
            if isinstance(g, Eventually | Globally):
                a, b = [True] * (n + 1), ev(g.arg, neg)
            else:
                a, b = ev(g.left, neg), ev(g.right, neg)
            out = [False] * (n + 1)
            out[n] = b[n]
            for i in reversed(range(n)):
                out[i] = b[i] or (a[i] and out[i + 1])
        else:
            raise ValueError(
                f"not syntactically co-safe: {g} occurs {'negated ' if neg else ''}"
                "(no [] or V/R after pushing negations inward)"
            )
        memo[key] = out
        return out

    return ev(f, False)[0]
