"""Seeded random formulas and words, for property tests and benchmarks (pure).

Formulas are built as text (spin syntax) so that the parser is exercised too; the
generator covers every operator, constants, negated propositions and nesting. Co-safe
formulas use only literals, ``&&``, ``||``, ``X``, ``<>``, ``U`` and ``->`` with a
literal antecedent, so they are syntactically co-safe by construction.
"""

from __future__ import annotations

import random
from collections.abc import Sequence

ALL_OPERATORS = ("!", "X", "<>", "[]", "U", "V", "R", "&&", "||", "->", "<->", "G", "F")
COSAFE_OPERATORS = ("X", "<>", "F", "U", "&&", "||", "&&", "||", "lit->")


def random_formula(
    rng: random.Random,
    depth: int,
    props: Sequence[str] = ("a", "b", "c"),
    operators: Sequence[str] = ALL_OPERATORS,
) -> str:
    """A random formula of nesting depth at most ``depth``."""
    if depth <= 0 or rng.random() < 0.2:
        return _random_literal(rng, props)
    op = rng.choice(operators)
    if op == "lit->":
        return f"{_random_literal(rng, props, constants=False)} -> ({random_formula(rng, depth - 1, props, operators)})"
    if op in ("!", "X", "<>", "[]", "G", "F"):
        sep = " " if op.isalpha() else ""
        return f"{op}{sep}({random_formula(rng, depth - 1, props, operators)})"
    left = random_formula(rng, depth - 1, props, operators)
    right = random_formula(rng, depth - 1, props, operators)
    return f"({left}) {op} ({right})"


def random_cosafe_formula(
    rng: random.Random, depth: int, props: Sequence[str] = ("a", "b", "c")
) -> str:
    return random_formula(rng, depth, props, COSAFE_OPERATORS)


def _random_literal(rng: random.Random, props: Sequence[str], constants: bool = True) -> str:
    if constants and rng.random() < 0.06:
        return rng.choice(("true", "false"))
    p = rng.choice(props)
    return f"!{p}" if rng.random() < 0.3 else p


def random_word(
    rng: random.Random, length: int, props: Sequence[str] = ("a", "b", "c")
) -> list[set[str]]:
    return [{p for p in props if rng.random() < 0.5} for _ in range(length)]


def random_lasso(
    rng: random.Random,
    props: Sequence[str] = ("a", "b", "c"),
    max_prefix: int = 3,
    max_loop: int = 4,
) -> tuple[list[set[str]], list[set[str]]]:
    """A random ultimately periodic word ``(prefix, loop)`` with a non-empty loop."""
    return (
        random_word(rng, rng.randint(0, max_prefix), props),
        random_word(rng, rng.randint(1, max_loop), props),
    )
