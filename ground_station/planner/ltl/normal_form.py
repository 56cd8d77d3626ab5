"""Negation normal form and language-preserving simplification.

:func:`normalize` pushes negations onto propositions (``->``/``<->`` expanded, ``!`` only
in front of a proposition, ``R`` dual of ``U``, ``[]`` dual of ``<>``) and simplifies with
smart constructors applied bottom-up. The rules are the classic ones of ltl2ba
(Etessami/Holzmann, Somenzi/Bloem) restricted to those that preserve **both** the
ω-language and the finite "informative prefix" semantics used for scLTL (see
:mod:`ground_station.planner.ltl.cosafe`); e.g. ``p || !p`` is deliberately *not* folded to
``true``. ``&&``/``||`` are flattened, deduplicated and sorted, so the result is a
canonical key for caching and a stable automaton state name.

Rules (a, b, c formulas): constants fold; ``X true = true``; ``<><>a = <>a``,
``[][]a = []a``, ``<>(a U b) = <>b``, ``[](a V b) = []b``, ``<>[]<>a = []<>a``,
``[]<>[]a = <>[]a``; ``false U b = b``, ``true U b = <>b``, ``a U <>b = <>b``,
``true V b = b``, ``false V b = []b``, ``a V []b = []b``, ``a U a = a V a = a``;
``X a && X b = X(a && b)`` (also for ``||``), ``[]a && []b = [](a && b)`` except for
``[]<>`` terms, which stay separate recurrence obligations (``[](<>a && b)`` is split into
``[]<>a && []b``), ``<>a || <>b = <>(a || b)``, ``[]<>a || []<>b = []<>(a || b)``,
``<>[]a && <>[]b = <>[](a && b)``, ``(a U c) && (b U c) = (a && b) U c``,
``(a U b) || (a U c) = a U (b || c)``, ``(a V b) && (a V c) = a V (b && c)``,
``(a V c) || (b V c) = (a || b) V c``; ``p && !p = false``.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable

from ground_station.planner.ltl.syntax import (
    FALSE,
    TRUE,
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
    is_literal,
)


def _is_gf(f: Formula) -> bool:
    return isinstance(f, Globally) and isinstance(f.arg, Eventually)


def _is_fg(f: Formula) -> bool:
    return isinstance(f, Eventually) and isinstance(f.arg, Globally)


def _complement(lit: Formula) -> Formula:
    return lit.arg if isinstance(lit, Not) else Not(lit)


def _and_merge_key(f: Formula) -> object | None:
    """Conjuncts with equal keys merge into one formula (see the module docstring)."""
    if isinstance(f, Next):
        return "X"
    if isinstance(f, Globally):
        return None if isinstance(f.arg, Eventually) else "G"
    if isinstance(f, Eventually):
        return "FG" if isinstance(f.arg, Globally) else None
    if isinstance(f, Until):
        return ("U", f.right)
    if isinstance(f, Release):
        return ("R", f.left)
    return None


def _merge_and(key: object, group: list[Formula]) -> Formula:
    if key == "X":
        return mk_next(mk_and(f.arg for f in group))  # type: ignore[attr-defined]
    if key == "G":
        return mk_globally(mk_and(f.arg for f in group))  # type: ignore[attr-defined]
    if key == "FG":
        return mk_eventually(mk_globally(mk_and(f.arg.arg for f in group)))  # type: ignore[attr-defined]
    assert isinstance(key, tuple)
    if key[0] == "U":
        return mk_until(mk_and(f.left for f in group), key[1])  # type: ignore[attr-defined]
    return mk_release(key[1], mk_and(f.right for f in group))  # type: ignore[attr-defined]


def _or_merge_key(f: Formula) -> object | None:
    """Disjuncts with equal keys merge into one formula (see the module docstring)."""
    if isinstance(f, Next):
        return "X"
    if isinstance(f, Eventually):
        return "F"
    if isinstance(f, Globally):
        return "GF" if isinstance(f.arg, Eventually) else None
    if isinstance(f, Until):
        return ("U", f.left)
    if isinstance(f, Release):
        return ("R", f.right)
    return None


def _merge_or(key: object, group: list[Formula]) -> Formula:
    if key == "X":
        return mk_next(mk_or(f.arg for f in group))  # type: ignore[attr-defined]
    if key == "F":
        return mk_eventually(mk_or(f.arg for f in group))  # type: ignore[attr-defined]
    if key == "GF":
        return mk_globally(mk_eventually(mk_or(f.arg.arg for f in group)))  # type: ignore[attr-defined]
    assert isinstance(key, tuple)
    if key[0] == "U":
        return mk_until(key[1], mk_or(f.right for f in group))  # type: ignore[attr-defined]
    return mk_release(mk_or(f.left for f in group), key[1])  # type: ignore[attr-defined]


def _merged(
    items: list[Formula],
    key_of: Callable[[Formula], object | None],
    merge: Callable[[object, list[Formula]], Formula],
) -> list[Formula] | None:
    """The items with same-key groups merged, or None when no two items share a key."""
    groups: dict[object, list[Formula]] = {}
    duplicate = False
    for f in items:
        k = key_of(f)
        if k is not None:
            g = groups.setdefault(k, [])
            g.append(f)
            duplicate = duplicate or len(g) > 1
    if not duplicate:
        return None
    out = [f for f in items if key_of(f) is None]
    for k, g in groups.items():
        out.append(g[0] if len(g) == 1 else merge(k, g))
    return out


def mk_and(args: Iterable[Formula]) -> Formula:
    flat: set[Formula] = set()
    stack = list(args)
    while stack:
        a = stack.pop()
        if isinstance(a, And):
            stack.extend(a.args)
        elif isinstance(a, Const):
            if not a.value:
                return FALSE
        else:
            flat.add(a)
    for a in flat:
        if is_literal(a) and _complement(a) in flat:
            return FALSE
    if not flat:
        return TRUE
    if len(flat) == 1:
        return next(iter(flat))
    merged = _merged(list(flat), _and_merge_key, _merge_and)
    if merged is not None:
        return mk_and(merged)
    return And(tuple(sorted(flat, key=str)))


def mk_or(args: Iterable[Formula]) -> Formula:
    flat: set[Formula] = set()
    stack = list(args)
    while stack:
        a = stack.pop()
        if isinstance(a, Or):
            stack.extend(a.args)
        elif isinstance(a, Const):
            if a.value:
                return TRUE
        else:
            flat.add(a)
    if not flat:
        return FALSE
    if len(flat) == 1:
        return next(iter(flat))
    merged = _merged(list(flat), _or_merge_key, _merge_or)
    if merged is not None:
        return mk_or(merged)
    return Or(tuple(sorted(flat, key=str)))


def mk_next(a: Formula) -> Formula:
    if isinstance(a, Const):
        return a
    return Next(a)


def mk_eventually(a: Formula) -> Formula:
    if isinstance(a, Const | Eventually):
        return a
    if isinstance(a, Until):
        return mk_eventually(a.right)
    if _is_gf(a):
        return a
    return Eventually(a)


def mk_globally(a: Formula) -> Formula:
    if isinstance(a, Const | Globally):
        return a
    if isinstance(a, Release):
        return mk_globally(a.right)
    if _is_fg(a):
        return a
    if isinstance(a, And):
        recurrent = [x for x in a.args if isinstance(x, Eventually)]
        if recurrent:
            rest = [x for x in a.args if not isinstance(x, Eventually)]
            parts = [mk_globally(x) for x in recurrent]
            if rest:
                parts.append(mk_globally(mk_and(rest)))
            return mk_and(parts)
    return Globally(a)


def mk_until(a: Formula, b: Formula) -> Formula:
    if isinstance(b, Const):
        return b
    if a == FALSE:
        return b
    if a == TRUE:
        return mk_eventually(b)
    if a == b or isinstance(b, Eventually):
        return b
    return Until(a, b)


def mk_release(a: Formula, b: Formula) -> Formula:
    if isinstance(b, Const):
        return b
    if a == TRUE:
        return b
    if a == FALSE:
        return mk_globally(b)
    if a == b or isinstance(b, Globally):
        return b
    return Release(a, b)


def _chain(g: Formula, cls: type[And] | type[Or]) -> list[Formula]:
    """The operands of a nest of ``cls`` nodes (the parser builds them binary)."""
    out: list[Formula] = []
    stack = [g]
    while stack:
        x = stack.pop()
        if isinstance(x, cls):
            stack.extend(reversed(x.args))
        else:
            out.append(x)
    return out


def normalize(f: Formula) -> Formula:
    """The simplified negation normal form of ``f`` (canonical, same language)."""
    memo: dict[tuple[Formula, bool], Formula] = {}

    def go(g: Formula, neg: bool) -> Formula:
        key = (g, neg)
        hit = memo.get(key)
        if hit is not None:
            return hit
        out: Formula
        if isinstance(g, Const):
            out = FALSE if g.value == neg else TRUE
        elif isinstance(g, Prop):
            out = Not(g) if neg else g
        elif isinstance(g, Not):
            out = go(g.arg, not neg)
        elif isinstance(g, And):
            parts = [go(a, neg) for a in _chain(g, And)]
            out = mk_or(parts) if neg else mk_and(parts)
        elif isinstance(g, Or):
            parts = [go(a, neg) for a in _chain(g, Or)]
            out = mk_and(parts) if neg else mk_or(parts)
        elif isinstance(g, Implies):
            if neg:
                out = mk_and([go(g.left, False), go(g.right, True)])
            else:
                out = mk_or([go(g.left, True), go(g.right, False)])
        elif isinstance(g, Iff):
            a, na = go(g.left, False), go(g.left, True)
            b, nb = go(g.right, False), go(g.right, True)
            if neg:
                out = mk_or([mk_and([a, nb]), mk_and([na, b])])
            else:
                out = mk_or([mk_and([a, b]), mk_and([na, nb])])
        elif isinstance(g, Next):
            out = mk_next(go(g.arg, neg))
        elif isinstance(g, Eventually):
            out = mk_globally(go(g.arg, True)) if neg else mk_eventually(go(g.arg, False))
        elif isinstance(g, Globally):
            out = mk_eventually(go(g.arg, True)) if neg else mk_globally(go(g.arg, False))
        elif isinstance(g, Until):
            if neg:
                out = mk_release(go(g.left, True), go(g.right, True))
            else:
                out = mk_until(go(g.left, False), go(g.right, False))
        elif isinstance(g, Release):
            if neg:
                out = mk_until(go(g.left, True), go(g.right, True))
            else:
                out = mk_release(go(g.left, False), go(g.right, False))
        else:  # pragma: no cover - all node types handled above
            raise TypeError(f"unknown formula node {g!r}")
        memo[key] = out
        return out

    return go(f, False)


def first_non_cosafe(nnf: Formula) -> Formula | None:
    """A ``[]`` or ``V`` subformula of a normal form, or None when it is syntactically
    co-safe (negations are only on propositions in a normal form)."""
    for g in nnf.walk():
        if isinstance(g, Globally | Release):
            return g
    return None
