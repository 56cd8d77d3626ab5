"""The LTL abstract syntax tree: frozen, hashable, structurally compared nodes.

Design decisions:

* One class per operator, all subclasses of :class:`Formula`, each with a short ``op``
  tag so code can dispatch with ``match``/``if`` on the class or on ``op``.
* Nodes are immutable and cache their hash and their printed form, because the
  translators use formulas as dictionary keys (automaton states are formulas) and compare
  them very often. Equality is structural.
* ``And``/``Or`` are n-ary (the parser builds binary ones; the normal form flattens and
  sorts them). ``str(f)`` prints spin/ltl2ba syntax that re-parses to the same tree:
  every binary operator is parenthesised except at the top level, ``R`` is printed as
  ``V`` (spin only knows ``V``), ``[]``/``<>`` for always/eventually.
"""

from __future__ import annotations

from collections.abc import Iterator
from typing import ClassVar


class Formula:
    """Base class of all LTL formula nodes (immutable)."""

    __slots__ = ("_hash", "_str")
    op: ClassVar[str] = "?"
    _hash: int
    _str: str

    def children(self) -> tuple[Formula, ...]:
        return ()

    def _key(self) -> tuple[object, ...]:
        return (self.op, *self.children())

    def __hash__(self) -> int:
        try:
            return self._hash
        except AttributeError:
            h = hash(self._key())
            object.__setattr__(self, "_hash", h)
            return h

    def __eq__(self, other: object) -> bool:
        if self is other:
            return True
        if not isinstance(other, Formula) or type(self) is not type(other):
            return False
        if hash(self) != hash(other):
            return False
        return self._key() == other._key()

    def __setattr__(self, name: str, value: object) -> None:
        raise AttributeError(f"{type(self).__name__} is immutable")

    def __str__(self) -> str:
        try:
            return self._str
        except AttributeError:
            s = self._render()
            object.__setattr__(self, "_str", s)
            return s

    def __repr__(self) -> str:
        return f"{type(self).__name__}({str(self)!r})"

    def __lt__(self, other: Formula) -> bool:
        return str(self) < str(other)

    def _render(self) -> str:
        raise NotImplementedError

    def _wrapped(self) -> str:
        """The printed form, parenthesised if this is a binary operator."""
        return str(self)

    def walk(self) -> Iterator[Formula]:
        """This node and all its descendants (pre-order, repeats possible)."""
        stack: list[Formula] = [self]
        while stack:
            f = stack.pop()
            yield f
            stack.extend(reversed(f.children()))

    def props(self) -> frozenset[str]:
        """The atomic propositions occurring in the formula."""
        return frozenset(f.name for f in self.walk() if isinstance(f, Prop))


class Const(Formula):
    __slots__ = ("value",)
    op = "const"
    value: bool

    def __init__(self, value: bool) -> None:
        object.__setattr__(self, "value", bool(value))

    def _key(self) -> tuple[object, ...]:
        return ("const", self.value)

    def _render(self) -> str:
        return "true" if self.value else "false"


TRUE = Const(True)
FALSE = Const(False)


class Prop(Formula):
    __slots__ = ("name",)
    op = "ap"
    name: str

    def __init__(self, name: str) -> None:
        object.__setattr__(self, "name", name)

    def _key(self) -> tuple[object, ...]:
        return ("ap", self.name)

    def _render(self) -> str:
        return self.name


class _Unary(Formula):
    __slots__ = ("arg",)
    symbol: ClassVar[str] = "?"
    arg: Formula

    def __init__(self, arg: Formula) -> None:
        object.__setattr__(self, "arg", arg)

    def children(self) -> tuple[Formula, ...]:
        return (self.arg,)

    def _render(self) -> str:
        sep = " " if self.symbol.isalpha() else ""
        return f"{self.symbol}{sep}{self.arg._wrapped()}"


class Not(_Unary):
    __slots__ = ()
    op = "!"
    symbol = "!"


class Next(_Unary):
    __slots__ = ()
    op = "X"
    symbol = "X"


class Eventually(_Unary):
    __slots__ = ()
    op = "F"
    symbol = "<>"


class Globally(_Unary):
    __slots__ = ()
    op = "G"
    symbol = "[]"


class _Binary(Formula):
    __slots__ = ("left", "right")
    symbol: ClassVar[str] = "?"
    left: Formula
    right: Formula

    def __init__(self, left: Formula, right: Formula) -> None:
        object.__setattr__(self, "left", left)
        object.__setattr__(self, "right", right)

    def children(self) -> tuple[Formula, ...]:
        return (self.left, self.right)

    def _render(self) -> str:
        return f"{self.left._wrapped()} {self.symbol} {self.right._wrapped()}"

    def _wrapped(self) -> str:
        return f"({self})"


class Implies(_Binary):
    __slots__ = ()
    op = "->"
    symbol = "->"


class Iff(_Binary):
    __slots__ = ()
    op = "<->"
    symbol = "<->"


class Until(_Binary):
    __slots__ = ()
    op = "U"
    symbol = "U"


class Release(_Binary):
    __slots__ = ()
    op = "R"
    symbol = "V"


class _Nary(Formula):
    __slots__ = ("args",)
    symbol: ClassVar[str] = "?"
    args: tuple[Formula, ...]

    def __init__(self, args: tuple[Formula, ...]) -> None:
        if len(args) < 2:
            raise ValueError(f"{type(self).__name__} needs at least two operands")
        object.__setattr__(self, "args", tuple(args))

    def children(self) -> tuple[Formula, ...]:
        return self.args

    def _render(self) -> str:
        return f" {self.symbol} ".join(a._wrapped() for a in self.args)

    def _wrapped(self) -> str:
        return f"({self})"


class And(_Nary):
    __slots__ = ()
    op = "&&"
    symbol = "&&"


class Or(_Nary):
    __slots__ = ()
    op = "||"
    symbol = "||"


def is_literal(f: Formula) -> bool:
    """A proposition or a negated proposition."""
    return isinstance(f, Prop) or (isinstance(f, Not) and isinstance(f.arg, Prop))
