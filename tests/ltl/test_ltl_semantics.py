"""The oracle itself, on hand-checked words (so the translator tests rest on solid ground)."""

from __future__ import annotations

import pytest

from ground_station.planner.ltl.semantics import holds_on_finite_cosafe, holds_on_lasso

E: set[str] = set()
A, B, AB = {"a"}, {"b"}, {"a", "b"}


@pytest.mark.parametrize(
    ("formula", "prefix", "loop", "expected"),
    [
        ("[]<>a", [A], [E], False),
        ("[]<>a", [E], [E, A], True),
        ("<>[]a", [E, E], [A], True),
        ("<>[]a", [], [A, E], False),
        ("a U b", [A, A], [B], True),
        ("a U b", [A, E], [B], False),
        ("a U b", [], [A], False),
        ("a V b", [], [B], True),
        ("a V b", [B, AB], [E], True),
        ("a V b", [B, A], [B], False),
        ("X a", [E], [A], True),
        ("X X a", [], [A, E], True),
        ("X X a", [], [E, A], False),
        ("X X X a", [], [E, A], True),
        ("[](a -> X b)", [], [A, B], True),
        ("[](a -> X b)", [], [A, E], False),
        ("a <-> X a", [A], [A], True),
        ("!(a U b) <-> (!b V (!a && !b) || []!b)", [A], [B, E], True),
        (
            "[]<> photo && [](photo -> (photo U (!photo U upload)))",
            [],
            [{"photo"}, E, {"upload"}],
            True,
        ),
        (
            "[]<> photo && [](photo -> (photo U (!photo U upload)))",
            [],
            [{"photo"}, E, {"photo"}, {"upload"}],
            False,
        ),
    ],
)
def test_lasso_semantics(
    formula: str, prefix: list[set[str]], loop: list[set[str]], expected: bool
) -> None:
    assert holds_on_lasso(formula, prefix, loop) is expected


@pytest.mark.parametrize(
    ("formula", "word", "expected"),
    [
        ("<>a", [], False),
        ("<>a", [E, A], True),
        ("a U b", [A, A], False),
        ("a U b", [A, B], True),
        ("X a", [A], False),
        ("X a", [E, A], True),
        ("X true", [E], True),
        ("X true", [], True),  # nothing is left to check
        ("true", [], True),
        ("<>a || <>!a", [], False),  # a good prefix of a valid formula, but not informative
        ("<>a || <>!a", [E], True),
        ("(true U end) && (!unsafe U end) && <>assist", [{"assist"}, {"end"}], True),
        ("(true U end) && (!unsafe U end) && <>assist", [{"unsafe"}, {"assist"}, {"end"}], False),
        ("(true U end) && (!unsafe U end) && <>assist", [{"end"}, {"assist"}], True),
        ("a -> <>b", [E], True),
        ("a -> <>b", [A, E], False),
    ],
)
def test_finite_cosafe_semantics(formula: str, word: list[set[str]], expected: bool) -> None:
    assert holds_on_finite_cosafe(formula, word) is expected


def test_finite_semantics_refuses_non_cosafe() -> None:
    with pytest.raises(ValueError, match="co-safe"):
        holds_on_finite_cosafe("[]a", [A])
    with pytest.raises(ValueError, match="co-safe"):
        holds_on_finite_cosafe("!(a U b)", [A])


def test_lasso_needs_a_loop() -> None:
    with pytest.raises(ValueError):
        holds_on_lasso("a", [A], [])
