"""LTL → Büchi checked against the exact lasso semantics (the oracle is not a translator)."""

from __future__ import annotations

import random

import pytest

from ground_station.planner.automata import Buchi
from ground_station.planner.ltl import alternating as alternating_module
from ground_station.planner.ltl import normalize, parse, to_buchi
from ground_station.planner.ltl.buchi import build_buchi
from ground_station.planner.ltl.language import buchi_accepts_lasso
from ground_station.planner.ltl.random_formulas import random_formula, random_lasso
from ground_station.planner.ltl.semantics import holds_on_lasso

PAPER = "[]<> photo && [](photo -> (photo U (!photo U upload)))"

STANDARD = [
    PAPER,
    "[](a -> <>b)",
    "[]<>a && []<>b && []<>c && []<>d && [](e -> <>a)",
    "<>(a && <>(b && <>(c && <>d)))",
    "!b U a && !c U b && !d U c",
    "<>[]a",
    "<>[]a || []<>b",
    "[](a -> X(!a U b))",
    "a U (b U (c U d))",
    "[](a -> (b U c)) && []<>d",
    "!(a U b) && [](c -> X c)",
    "(a V b) && <>c",
    "[]!a && []<>b",
    "[](a <-> X b)",
    "<>a -> <>b",
]


def first_mismatch(
    formula: str, automaton: Buchi, rng: random.Random, lassos: int, props: tuple[str, ...]
) -> tuple[object, ...] | None:
    for _ in range(lassos):
        prefix, loop = random_lasso(rng, props)
        expected = holds_on_lasso(formula, prefix, loop)
        if buchi_accepts_lasso(automaton, prefix, loop) != expected:
            return (formula, prefix, loop, expected)
    return None


def test_random_formulas_agree_with_lasso_semantics() -> None:
    rng = random.Random(20130624)
    props = ("a", "b", "c")
    for _ in range(300):
        formula = random_formula(rng, rng.randint(1, 4), props)
        assert first_mismatch(formula, to_buchi(formula), rng, 25, props) is None


@pytest.mark.parametrize("formula", STANDARD)
def test_standard_formulas_agree_with_lasso_semantics(formula: str) -> None:
    rng = random.Random(formula)
    props = tuple(sorted(parse(formula).props()))
    assert first_mismatch(formula, to_buchi(formula), rng, 300, props) is None


def test_the_check_detects_a_wrong_automaton() -> None:
    rng = random.Random(1)
    wrong = to_buchi("a V b")  # compared against a U b
    assert first_mismatch("a U b", wrong, rng, 200, ("a", "b")) is not None


def test_the_check_detects_a_broken_translator(monkeypatch: pytest.MonkeyPatch) -> None:
    """Mark every move of an eventuality as accepting (forgets that U must be met)."""
    real_moves = alternating_module.Unfolding.moves

    def broken(
        self: alternating_module.Unfolding, q: object
    ) -> tuple[alternating_module.Move, ...]:
        return tuple(alternating_module.Move(m.cube, m.targets, True) for m in real_moves(self, q))  # type: ignore[arg-type]

    monkeypatch.setattr(alternating_module.Unfolding, "moves", broken)
    rng = random.Random(2)
    found = 0
    for formula in ["a U b", "[]<>a", "<>a && []<>b", "[](a -> <>b)"]:
        automaton = build_buchi(normalize(parse(formula)), ("a", "b"))
        found += first_mismatch(formula, automaton, rng, 200, ("a", "b")) is not None
    assert found == 4


def test_paper_formula_is_as_small_as_ltl2ba() -> None:
    b = to_buchi(PAPER)
    assert len(b.states) <= 5
    assert b.props == ("photo", "upload")


def test_recurrence_conjunction_stays_linear() -> None:
    formula = " && ".join(f"[]<>p{i}" for i in range(1, 11))
    b = to_buchi(formula)
    assert len(b.states) == 11
    rng = random.Random(3)
    props = tuple(f"p{i}" for i in range(1, 11))
    for _ in range(50):
        prefix, loop = random_lasso(rng, props, max_loop=6)
        assert buchi_accepts_lasso(b, prefix, loop) == holds_on_lasso(formula, prefix, loop)
    everything = [set(props)]
    assert buchi_accepts_lasso(b, [], everything)


def test_same_formula_same_automaton_and_names() -> None:
    for formula in STANDARD:
        f = parse(formula)
        first = build_buchi(normalize(f), tuple(sorted(f.props())))
        second = build_buchi(normalize(parse(formula)), tuple(sorted(f.props())))
        assert first == second
        assert first.states[0] == "q0" and first.initial == ("q0",)
        assert [s for s in first.states] == [f"q{k}" for k in range(len(first.states))]


def test_trivial_formulas() -> None:
    assert to_buchi("false").accepting == frozenset() or not to_buchi("false").edges
    t = to_buchi("true")
    assert len(t.states) == 1 and t.accepting == {"q0"}
    assert buchi_accepts_lasso(t, [], [set()])
    assert not buchi_accepts_lasso(to_buchi("a && !a"), [], [{"a"}])
    assert to_buchi("p || true").props == ("p",)


def test_accepts_formula_object_and_text_alike() -> None:
    assert to_buchi(parse("a U b")) == to_buchi("a U b")
    with pytest.raises(TypeError):
        to_buchi(42)  # type: ignore[arg-type]


def test_same_automaton_in_processes_with_different_hash_seeds() -> None:
    import os
    import subprocess
    import sys

    code = (
        "from ground_station.planner.ltl import to_buchi, to_dfa\n"
        "from ground_station.planner.ltl.export import to_json\n"
        f"for f in {STANDARD!r}: print(to_json(to_buchi(f)))\n"
        "print(to_json(to_dfa('(true U end) && <>a && <>b && (!u U end) && (!b U a)')))\n"
    )
    outs = []
    for seed in ("1", "2"):
        env = {**os.environ, "PYTHONHASHSEED": seed}
        proc = subprocess.run(
            [sys.executable, "-c", code],
            capture_output=True,
            text=True,
            env=env,
            timeout=60,
            check=True,
        )
        outs.append(proc.stdout)
    assert outs[0] == outs[1]
    assert outs[0].count("\n") == len(STANDARD) + 1


@pytest.mark.parametrize(
    ("formula", "max_states"),
    [
        (PAPER, 5),  # ltl2ba: 5, spin: 8
        ("[](a -> <>b)", 2),  # spin: 4
        ("<>[]a", 2),
        ("[]<>a && []<>b && []<>c", 4),
        ("<>e && (!b U a) && (!c U b) && (!d U c) && (!e U d)", 6),
        ("([]<>a -> []<>b) && ([]<>c -> []<>d)", 12),  # spin: 15
        ("[](a -> (b U c)) && []<>d", 4),  # spin: 5
    ],
)
def test_sizes_do_not_regress(formula: str, max_states: int) -> None:
    assert len(to_buchi(formula).states) <= max_states
