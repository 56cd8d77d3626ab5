"""Second opinion: exact language comparison with ``spin -f`` (skipped without spin).

L(ours(φ)) = L(spin(φ)) is checked exactly by the emptiness of ours(φ) ∩ spin(¬φ) and of
spin(φ) ∩ ours(¬φ). Formulas spin cannot do in 3 s (or with X, which spin lacks) are
skipped; the test insists that most of them are compared.
"""

from __future__ import annotations

import os
import random
import shutil

import pytest

from ground_station.planner.ltl import parse, to_buchi
from ground_station.planner.ltl.external import (
    ExternalTranslatorError,
    parse_never_claim,
    run_external,
)
from ground_station.planner.ltl.language import buchi_accepts_lasso, intersection_is_empty
from ground_station.planner.ltl.random_formulas import random_formula, random_lasso
from ground_station.planner.ltl.semantics import holds_on_lasso
from ground_station.planner.ltl.syntax import Not

pytestmark = pytest.mark.skipif(
    shutil.which("spin") is None and not os.environ.get("CI"),
    reason="spin is not installed (CI installs it and never skips)",
)

NO_X = ("!", "<>", "[]", "U", "V", "R", "&&", "||", "->", "<->")


def same_language_as_spin(formula: str) -> bool | None:
    f = parse(formula)
    try:
        theirs, theirs_neg = run_external("spin", f, 3.0), run_external("spin", Not(f), 3.0)
    except ExternalTranslatorError:
        return None
    return intersection_is_empty(to_buchi(f), theirs_neg) and intersection_is_empty(
        theirs, to_buchi(Not(f))
    )


def test_random_formulas_have_the_same_language_as_spin() -> None:
    rng = random.Random(99)
    compared = 0
    for _ in range(40):
        formula = random_formula(rng, rng.randint(1, 3), ("a", "b", "c"), NO_X)
        verdict = same_language_as_spin(formula)
        if verdict is not None:
            compared += 1
            assert verdict, formula
    assert compared >= 30


@pytest.mark.parametrize(
    "formula",
    [
        "[]<> photo && [](photo -> (photo U (!photo U upload)))",
        "[](a -> <>b)",
        "!b U a && !c U b",
        "<>[]a || []<>b",
        "(a V b) && <>c",
    ],
)
def test_standard_formulas_have_the_same_language_as_spin(formula: str) -> None:
    assert same_language_as_spin(formula) is True


def test_the_comparison_detects_different_languages() -> None:
    theirs_neg = run_external("spin", parse("!(a U b)"))
    assert not intersection_is_empty(to_buchi("<>b"), theirs_neg)


def test_spin_never_claims_read_back_correctly() -> None:
    rng = random.Random(5)
    for formula in ["a U b", "[]<>a && []<>b", "<>[]a", "[](a -> <>b)", "true", "false"]:
        b = run_external("spin", formula)
        for _ in range(100):
            prefix, loop = random_lasso(rng, ("a", "b"))
            assert buchi_accepts_lasso(b, prefix, loop) == holds_on_lasso(formula, prefix, loop), (
                formula
            )


def test_spin_refuses_next() -> None:
    with pytest.raises(ExternalTranslatorError, match="spin failed"):
        run_external("spin", "X a")


def test_never_claim_reader_handles_atomic_and_skip() -> None:
    text = """never {    /* <>b */
T0_init:
	do
	:: atomic { ((b)) -> assert(!((b))) }
	:: (1) -> goto T0_init
	od;
accept_all:
	skip
}
"""
    b = parse_never_claim(text)
    assert b.initial == ("T0_init",)
    assert b.accepting == {"accept_all"}
    assert buchi_accepts_lasso(b, [set()], [{"b"}])
    assert not buchi_accepts_lasso(b, [], [set()])
