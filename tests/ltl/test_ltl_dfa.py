"""scLTL → DFA checked against the finite-word semantics; completeness and minimality."""

from __future__ import annotations

import itertools
import random

import pytest

from ground_station.planner.automata import Buchi, Dfa
from ground_station.planner.ltl import NotCoSafeError, is_cosafe, parse, to_buchi, to_dfa
from ground_station.planner.ltl.language import intersection_is_empty
from ground_station.planner.ltl.random_formulas import random_cosafe_formula, random_word
from ground_station.planner.ltl.semantics import holds_on_finite_cosafe
from ground_station.planner.ltl.syntax import Not


def local_formula(service: list[str], avoid: list[str], order: list[tuple[str, str]]) -> str:
    """The shape Alg. 2 of the paper produces."""
    parts = ["(true U end)"]
    parts += [f"(<> {s})" for s in service]
    parts += [f"(!{a} U end)" for a in avoid]
    parts += [f"(!{hi} U {lo})" for lo, hi in order]
    return " && ".join(parts)


LOCAL = [
    "(true U end) && (<> assist) && (<> extinguish) && (!unsafe U end) && (!extinguish U assist)",
    local_formula(
        ["s1", "s2", "s3"], ["a1", "a2", "a3"], [("s1", "s2"), ("s1", "s3"), ("s2", "s3")]
    ),
    local_formula(["s1", "s2"], ["a1"], []),
    local_formula([], ["a1", "a2"], []),
]


def letters(props: tuple[str, ...]) -> list[frozenset[str]]:
    return [
        frozenset(p for p, bit in zip(props, bits, strict=True) if bit)
        for bits in itertools.product((0, 1), repeat=len(props))
    ]


def assert_complete_deterministic(dfa: Dfa) -> None:
    for s in dfa.states:
        for letter in letters(dfa.props):
            holding = [e for e in dfa.out_edges(s) if e.guard.holds(letter)]
            assert len(holding) == 1, (s, sorted(letter), holding)


def assert_minimal(dfa: Dfa) -> None:
    """Every state reachable, no two states equivalent (explicit Moore refinement)."""
    alphabet = letters(dfa.props)
    reach = {dfa.initial}
    todo = [dfa.initial]
    while todo:
        s = todo.pop()
        for a in alphabet:
            t = dfa.step(s, a)
            if t not in reach:
                reach.add(t)
                todo.append(t)
    assert reach == set(dfa.states)
    block = {s: s in dfa.accepting for s in dfa.states}
    while True:
        sig = {s: (block[s], tuple(block[dfa.step(s, a)] for a in alphabet)) for s in dfa.states}
        ids: dict[object, int] = {}
        new = {s: ids.setdefault(sig[s], len(ids)) for s in dfa.states}
        if len(set(new.values())) == len(set(block.values())):
            break
        block = new  # type: ignore[assignment]
    assert len(set(block.values())) == len(dfa.states)


def test_random_cosafe_formulas_agree_with_finite_semantics() -> None:
    rng = random.Random(2013)
    for _ in range(300):
        formula = random_cosafe_formula(rng, rng.randint(1, 4))
        dfa = to_dfa(formula)
        for _ in range(30):
            word = random_word(rng, rng.randint(0, 7))
            assert dfa.accepts(word) == holds_on_finite_cosafe(formula, word), (formula, word)


def test_random_dfas_are_complete_deterministic_and_minimal() -> None:
    rng = random.Random(11)
    for _ in range(80):
        dfa = to_dfa(random_cosafe_formula(rng, rng.randint(1, 4)))
        assert_complete_deterministic(dfa)
        assert_minimal(dfa)


@pytest.mark.parametrize("formula", LOCAL)
def test_local_formulas(formula: str) -> None:
    dfa = to_dfa(formula)
    assert dfa.props == tuple(sorted(parse(formula).props()))
    assert_complete_deterministic(dfa)
    assert_minimal(dfa)
    rng = random.Random(formula)
    for _ in range(400):
        word = random_word(rng, rng.randint(0, 6), dfa.props)
        assert dfa.accepts(word) == holds_on_finite_cosafe(formula, word), word
    # accepting states are closed under successors: once satisfied, always satisfied
    for e in dfa.edges:
        if e.src in dfa.accepting:
            assert e.dst in dfa.accepting


def test_paper_example_request_order() -> None:
    dfa = to_dfa(LOCAL[0])
    assert dfa.accepts([{"assist"}, {"extinguish"}, {"end"}])
    assert not dfa.accepts([{"extinguish"}, {"assist"}, {"end"}])  # wrong order
    assert not dfa.accepts([{"assist"}, {"unsafe"}, {"extinguish"}, {"end"}])  # unsafe before end
    assert not dfa.accepts([{"assist"}, {"extinguish"}])  # never reached end
    assert dfa.accepts([{"end"}, {"assist"}, {"extinguish"}])


def test_step_ignores_other_propositions() -> None:
    dfa = to_dfa("a U b")
    s = dfa.step(dfa.initial, {"a", "zzz", "photo"})
    assert s == dfa.step(dfa.initial, {"a"})
    assert dfa.accepts([{"a", "other"}, {"b", "other"}])


def test_cached_by_formula() -> None:
    assert to_dfa(LOCAL[1]) is to_dfa(LOCAL[1])


@pytest.mark.parametrize(
    "formula", ["[]a", "a V b", "!(a U b)", "<>[]a", "a -> []b", "a <-> <>b", "!<>a"]
)
def test_refuses_non_cosafe(formula: str) -> None:
    assert not is_cosafe(formula)
    with pytest.raises(NotCoSafeError) as info:
        to_dfa(formula)
    assert "not syntactically co-safe" in str(info.value)
    assert "\n" not in str(info.value)


def test_accepts_cosafe_negations() -> None:
    assert is_cosafe("!(a -> []b)")  # = a && <>!b
    dfa = to_dfa("!(a -> []b)")
    assert dfa.accepts([{"a", "b"}, set()])
    assert not dfa.accepts([{"a", "b"}, {"b"}])


def test_constant_formulas() -> None:
    t = to_dfa("true")
    assert t.accepts([]) and len(t.states) == 1
    f = to_dfa("false")
    assert not f.accepts([]) and not f.accepts([set()]) and len(f.states) == 1


def test_the_check_detects_a_wrong_dfa() -> None:
    rng = random.Random(4)
    wrong = to_dfa("a U b")
    mismatches = 0
    for _ in range(200):
        word = random_word(rng, rng.randint(0, 5))
        mismatches += wrong.accepts(word) != holds_on_finite_cosafe("<>b", word)
    assert mismatches > 0


def test_the_check_detects_a_broken_translator(monkeypatch: pytest.MonkeyPatch) -> None:
    """Pretend an until is met when the word ends (forgets that eventualities must be met)."""
    from ground_station.planner.ltl import cosafe
    from ground_station.planner.ltl.normal_form import normalize
    from ground_station.planner.ltl.syntax import Until

    real = cosafe.holds_after_end

    def broken(f: object) -> bool:
        return True if isinstance(f, Until) else real(f)  # type: ignore[arg-type]

    monkeypatch.setattr(cosafe, "holds_after_end", broken)
    formula = "<>a && (!u U end)"
    dfa = cosafe.build_dfa(normalize(parse(formula)), ("a", "end", "u"))
    rng = random.Random(5)
    mismatches = 0
    for _ in range(300):
        word = random_word(rng, rng.randint(0, 5), ("a", "end", "u"))
        mismatches += dfa.accepts(word) != holds_on_finite_cosafe(formula, word)
    assert mismatches > 0


def _dfa_as_buchi(dfa: Dfa, complement: bool) -> Buchi:
    """The DFA read as a Büchi automaton (accepting states are closed under successors,
    so this accepts the words with an accepted prefix); with ``complement`` the
    non-accepting states accept instead (the words without one)."""
    accepting = frozenset(s for s in dfa.states if (s in dfa.accepting) != complement)
    return Buchi(
        props=dfa.props,
        states=dfa.states,
        initial=(dfa.initial,),
        accepting=accepting,
        edges=dfa.edges,
    )


def test_dfa_and_buchi_translators_agree_exactly() -> None:
    """For scLTL every satisfying word has an informative prefix, so the DFA read as a
    Büchi automaton must have exactly the language of the Büchi translation."""
    rng = random.Random(21)
    for _ in range(120):
        formula = random_cosafe_formula(rng, rng.randint(1, 4))
        dfa = to_dfa(formula)
        f = parse(formula)
        assert intersection_is_empty(_dfa_as_buchi(dfa, complement=False), to_buchi(Not(f))), (
            formula
        )
        assert intersection_is_empty(_dfa_as_buchi(dfa, complement=True), to_buchi(f)), formula
    for formula in LOCAL:
        dfa = to_dfa(formula)
        assert intersection_is_empty(_dfa_as_buchi(dfa, complement=True), to_buchi(formula))
