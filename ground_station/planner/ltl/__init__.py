"""Temporal-logic core: our own LTL → Büchi and scLTL → DFA translators (pure Python).

Public API::

    from ground_station.planner.ltl import parse, to_buchi, to_dfa, LtlSyntaxError, NotCoSafeError

* ``parse(text) -> Formula`` — spin/ltl2ba syntax (see :mod:`.parser`).
* ``to_buchi(formula) -> Buchi`` — Gastin–Oddoux style translation (see :mod:`.buchi`).
* ``to_dfa(formula) -> Dfa`` — minimal complete DFA of the informative good prefixes of an
  scLTL formula (see :mod:`.cosafe`); raises :class:`NotCoSafeError`.

Modules: :mod:`.syntax` (AST), :mod:`.parser`, :mod:`.normal_form` (NNF and
simplification), :mod:`.alternating` (VWAA), :mod:`.buchi` (GBA/BA), :mod:`.reduction` (Büchi simplification), :mod:`.cosafe`
(DFA), :mod:`.semantics` (exact evaluation on lassos and finite words: the test oracle),
:mod:`.language` (lasso membership, emptiness of intersections), :mod:`.export` (never
claim, HOA, JSON), :mod:`.external` (spin/ltl2ba as a second opinion; the only module
that starts processes), :mod:`.random_formulas` (seeded generators for tests).

Both translators are deterministic (same formula, same automaton, same state names) and
memoised on the printed normal form of the formula, so the planner, which rebuilds the
same local formula at many cells, pays for each distinct formula once. The automata's
``props`` are the propositions of the formula as written (sorted), even those that a
simplification removes (``p || true``).
"""

from __future__ import annotations

from functools import lru_cache

from ground_station.errors import GroundStationError
from ground_station.planner.automata import Buchi, Dfa
from ground_station.planner.ltl.buchi import build_buchi
from ground_station.planner.ltl.cosafe import build_dfa
from ground_station.planner.ltl.normal_form import first_non_cosafe, normalize
from ground_station.planner.ltl.parser import LtlSyntaxError, parse
from ground_station.planner.ltl.syntax import Formula

__all__ = [
    "Formula",
    "LtlSyntaxError",
    "NotCoSafeError",
    "is_cosafe",
    "normalize",
    "parse",
    "to_buchi",
    "to_dfa",
]


class NotCoSafeError(GroundStationError, ValueError):
    """The formula is not syntactically co-safe, so it has no DFA of good prefixes."""


def _formula(formula: str | Formula) -> Formula:
    if isinstance(formula, Formula):
        return formula
    if isinstance(formula, str):
        return parse(formula)
    raise TypeError(f"expected an LTL formula (str or Formula), got {type(formula).__name__}")


def is_cosafe(formula: str | Formula) -> bool:
    """Whether the formula is syntactically co-safe (after pushing negations inward)."""
    return first_non_cosafe(normalize(_formula(formula))) is None


def to_buchi(formula: str | Formula) -> Buchi:
    """A Büchi automaton accepting exactly the infinite words that satisfy ``formula``."""
    if isinstance(formula, str):
        return _buchi_from_text(formula)
    return _buchi_cached(_formula(formula))


def to_dfa(formula: str | Formula) -> Dfa:
    """The minimal complete DFA accepting exactly the finite words after which the scLTL
    ``formula`` is satisfied (every eventuality met inside the word)."""
    if isinstance(formula, str):
        return _dfa_from_text(formula)
    return _dfa_cached(_formula(formula))


@lru_cache(maxsize=512)
def _buchi_from_text(text: str) -> Buchi:
    return _buchi_cached(parse(text))


@lru_cache(maxsize=4096)
def _dfa_from_text(text: str) -> Dfa:
    return _dfa_cached(parse(text))


@lru_cache(maxsize=512)
def _buchi_cached(f: Formula) -> Buchi:
    return build_buchi(normalize(f), tuple(sorted(f.props())))


@lru_cache(maxsize=4096)
def _dfa_cached(f: Formula) -> Dfa:
    nnf = normalize(f)
    bad = first_non_cosafe(nnf)
    if bad is not None:
        what = "[] (always)" if bad.op == "G" else "V/R (release)"
        raise NotCoSafeError(
            f"formula {f} is not syntactically co-safe: after pushing negations inward it "
            f"contains {what} in {bad}; a DFA needs scLTL (no [], no V/R, ! only on propositions)"
        )
    return build_dfa(nnf, tuple(sorted(f.props())))
