"""Parser: precedence, associativity, aliases, printing round trip, and error messages."""

from __future__ import annotations

import random

import pytest

from ground_station.planner.ltl import LtlSyntaxError, parse
from ground_station.planner.ltl.random_formulas import random_formula
from ground_station.planner.ltl.syntax import (
    And,
    Eventually,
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

a, b, c = Prop("a"), Prop("b"), Prop("c")


@pytest.mark.parametrize(
    ("text", "tree"),
    [
        ("a || b && c", Or((a, And((b, c))))),
        ("a && b || c", Or((And((a, b)), c))),
        ("a -> b -> c", Implies(a, Implies(b, c))),
        ("a -> b || c", Implies(a, Or((b, c)))),
        ("a <-> b -> c", Iff(a, Implies(b, c))),
        ("a U b U c", Until(a, Until(b, c))),
        ("a V b R c", Release(a, Release(b, c))),
        ("a U b && c", And((Until(a, b), c))),
        ("[] a U b", Until(Globally(a), b)),
        ("!a U b", Until(Not(a), b)),
        ("G F a", Globally(Eventually(a))),
        ("[]<>a", Globally(Eventually(a))),
        ("X !a", Next(Not(a))),
        ("a /\\ b \\/ c", Or((And((a, b)), c))),
        ("((a))", a),
        ("fire_2 && _x1", And((Prop("fire_2"), Prop("_x1")))),
    ],
)
def test_precedence_and_associativity(text: str, tree: object) -> None:
    assert parse(text) == tree


def test_printed_formula_reparses_to_the_same_tree() -> None:
    rng = random.Random(7)
    for _ in range(300):
        f = parse(random_formula(rng, 5))
        assert parse(str(f)) == f
        assert hash(parse(str(f))) == hash(f)


def test_nodes_are_immutable() -> None:
    f = parse("a U b")
    with pytest.raises(AttributeError):
        f.left = b  # type: ignore[misc]


@pytest.mark.parametrize(
    ("text", "column", "words"),
    [
        ("a U (b", 7, "unbalanced '('"),
        ("a && b)", 7, "unbalanced ')'"),
        ("Photo", 1, "lower case"),
        ("a & b", 3, "unknown operator"),
        ("a && && b", 6, "expected a proposition"),
        ("", 1, "empty formula"),
        ("a b", 3, "expected an operator"),
        ("()", 2, "empty parentheses"),
        ("2a", 1, "must start with a lower-case letter"),
        ("a U", 4, "ends where an operand"),
        ("a # b", 3, "unexpected character"),
    ],
)
def test_syntax_errors_name_the_column(text: str, column: int, words: str) -> None:
    with pytest.raises(LtlSyntaxError) as info:
        parse(text)
    err = info.value
    assert isinstance(err, ValueError)
    assert err.column == column
    assert str(err).startswith(f"column {column}: ")
    assert words in str(err)
    assert "\n" not in str(err)
    formula_line, caret_line = err.caret.split("\n")
    assert formula_line == text
    assert caret_line == " " * (column - 1) + "^"


@pytest.mark.parametrize(
    "text",
    [
        "(" * 200 + "a" + ")" * 200,
        "!" * 500 + "a",
        " U ".join(f"p{i}" for i in range(200)),
        "a -> " * 100 + "b",
    ],
)
def test_absurd_nesting_is_a_syntax_error_not_a_crash(text: str) -> None:
    with pytest.raises(LtlSyntaxError, match="nested deeper than"):
        parse(text)


def test_deep_but_reasonable_nesting_translates() -> None:
    from ground_station.planner.ltl import to_buchi

    assert to_buchi("(" * 50 + "[]<> a" + ")" * 50).accepting
