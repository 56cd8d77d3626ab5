"""Parser for LTL in the syntax of spin and ltl2ba.

Grammar (loosest binding first; ``->`` and the binary temporal operators are
right-associative, ``&&``, ``||``, ``<->`` left-associative)::

    iff    := imp ('<->' imp)*
    imp    := or ('->' imp)?
    or     := and (('||' | '\\/') and)*
    and    := binop (('&&' | '/\\') binop)*
    binop  := unary (('U' | 'V' | 'R') binop)?
    unary  := ('!' | '[]' | '<>' | 'X' | 'G' | 'F') unary | atom
    atom   := 'true' | 'false' | proposition | '(' iff ')'

Design decisions: unary operators bind tightest, as in ``spin -f`` (``[] a U b`` is
``([] a) U b``). ``spin -f`` itself gives ``&&``, ``||``, ``->`` one precedence level and
associates to the left (it reads ``a || b && c`` as ``(a || b) && c``); we use the
conventional C/Promela order (``&&`` over ``||`` over ``->`` over ``<->``), which is what
spin's inline ``ltl`` blocks use and what every spec writer expects. ``U``/``V``/``R`` are
right-associative as the issue asks (spin -f associates them to the left); printing a
formula with ``str`` parenthesises every binary operator, so what we hand to spin is never
ambiguous. Propositions are lower case: ``[a-z_][a-z0-9_]*`` (``true``/``false`` reserved).
``G``/``F`` are aliases of ``[]``/``<>``. Errors are :class:`LtlSyntaxError` naming the
1-based column, with a ``caret`` attribute that shows the formula and a ``^`` under it.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

from ground_station.errors import GroundStationError
from ground_station.planner.ltl.syntax import (
    FALSE,
    TRUE,
    And,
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


class LtlSyntaxError(GroundStationError, ValueError):
    """A formula that does not parse. ``str()`` is one line naming the column."""

    def __init__(self, message: str, text: str, column: int) -> None:
        self.message = message
        self.text = text
        self.column = column  # 1-based
        self.caret = f"{text}\n{' ' * (column - 1)}^"
        super().__init__(f"column {column}: {message}")


@dataclass(frozen=True)
class _Token:
    kind: str  # an operator symbol, "(", ")", "ap", "const", "end"
    text: str
    column: int  # 1-based


_CANON = {"/\\": "&&", "\\/": "||"}
_PROP = re.compile(r"[a-z_][a-z0-9_]*\Z")
_WORD_OPERATORS = {"U": "U", "V": "V", "R": "V", "X": "X", "G": "[]", "F": "<>"}


def _describe(tok: _Token) -> str:
    return "end of formula" if tok.kind == "end" else repr(tok.text)


_TOKEN = re.compile(r"\s*(?:(<->|->|\[\]|<>|&&|\|\||/\\|\\/|!|\(|\))|([A-Za-z_][A-Za-z0-9_]*))")


def _tokenize(text: str) -> list[_Token]:
    tokens: list[_Token] = []
    i = 0
    n = len(text)
    while True:
        m = _TOKEN.match(text, i)
        if m is None:
            j = i
            while j < n and text[j].isspace():
                j += 1
            if j >= n:
                break
            _fail_at(text, j)
        assert m is not None
        sym, word = m.group(1), m.group(2)
        start = m.start(1) if sym else m.start(2)
        if sym:
            tokens.append(_Token(_CANON.get(sym, sym), sym, start + 1))
        elif word in _WORD_OPERATORS:
            tokens.append(_Token(_WORD_OPERATORS[word], word, start + 1))
        elif word in ("true", "false"):
            tokens.append(_Token("const", word, start + 1))
        elif _PROP.match(word):
            tokens.append(_Token("ap", word, start + 1))
        else:
            raise LtlSyntaxError(
                f"unknown name {word!r}: propositions are lower case ([a-z_][a-z0-9_]*); "
                "operators are [] <> X U V R G F ! && || -> <->",
                text,
                start + 1,
            )
        i = m.end()
    tokens.append(_Token("end", "", n + 1))
    return tokens


def _fail_at(text: str, i: int) -> None:
    ch = text[i]
    if ch.isdigit():
        m2 = re.compile(r"[0-9A-Za-z_]+").match(text, i)
        word = m2.group(0) if m2 else ch
        raise LtlSyntaxError(
            f"proposition {word!r} must start with a lower-case letter or '_'", text, i + 1
        )
    if ch in "&|-<[=":
        raise LtlSyntaxError(
            f"unknown operator starting with {ch!r} (expected one of && || -> <-> [] <>)",
            text,
            i + 1,
        )
    raise LtlSyntaxError(f"unexpected character {ch!r}", text, i + 1)


MAX_NESTING = 64  # operators and parentheses nested deeper than this are refused


class _Parser:
    def __init__(self, text: str) -> None:
        self.text = text
        self.tokens = _tokenize(text)
        self.pos = 0
        self.depth = 0

    def nest(self) -> None:
        """Enter one level of nesting; refuse absurd depths with a clear error instead of
        exhausting Python's recursion here or in the translators."""
        self.depth += 1
        if self.depth > MAX_NESTING:
            raise self.fail(f"formula nested deeper than {MAX_NESTING} levels", self.peek())

    def peek(self) -> _Token:
        return self.tokens[self.pos]

    def take(self) -> _Token:
        tok = self.tokens[self.pos]
        self.pos += 1
        return tok

    def fail(self, message: str, tok: _Token) -> LtlSyntaxError:
        return LtlSyntaxError(message, self.text, tok.column)

    def parse(self) -> Formula:
        if self.peek().kind == "end":
            raise self.fail("empty formula", self.peek())
        f = self.iff()
        tok = self.peek()
        if tok.kind == ")":
            raise self.fail("unbalanced ')' (no matching '(')", tok)
        if tok.kind != "end":
            raise self.fail(f"expected an operator or end of formula, found {_describe(tok)}", tok)
        return f

    def iff(self) -> Formula:
        f = self.imp()
        while self.peek().kind == "<->":
            self.take()
            f = Iff(f, self.imp())
        return f

    def imp(self) -> Formula:
        f = self.disj()
        if self.peek().kind == "->":
            self.take()
            self.nest()
            try:
                return Implies(f, self.imp())
            finally:
                self.depth -= 1
        return f

    def disj(self) -> Formula:
        f = self.conj()
        while self.peek().kind == "||":
            self.take()
            f = Or((f, self.conj()))
        return f

    def conj(self) -> Formula:
        f = self.binop()
        while self.peek().kind == "&&":
            self.take()
            f = And((f, self.binop()))
        return f

    def binop(self) -> Formula:
        f = self.unary()
        kind = self.peek().kind
        if kind not in ("U", "V"):
            return f
        self.take()
        self.nest()
        try:
            return Until(f, self.binop()) if kind == "U" else Release(f, self.binop())
        finally:
            self.depth -= 1

    def unary(self) -> Formula:
        self.nest()
        try:
            return self._unary()
        finally:
            self.depth -= 1

    def _unary(self) -> Formula:
        tok = self.peek()
        if tok.kind == "!":
            self.take()
            return Not(self.unary())
        if tok.kind == "[]":
            self.take()
            return Globally(self.unary())
        if tok.kind == "<>":
            self.take()
            return Eventually(self.unary())
        if tok.kind == "X":
            self.take()
            return Next(self.unary())
        return self.atom()

    def atom(self) -> Formula:
        tok = self.take()
        if tok.kind == "const":
            return TRUE if tok.text == "true" else FALSE
        if tok.kind == "ap":
            return Prop(tok.text)
        if tok.kind == "(":
            if self.peek().kind == ")":
                raise self.fail("empty parentheses", self.peek())
            f = self.iff()
            close = self.peek()
            if close.kind != ")":
                if close.kind == "end":
                    raise self.fail(f"unbalanced '(' at column {tok.column}: missing ')'", close)
                raise self.fail(f"expected ')' or an operator, found {_describe(close)}", close)
            self.take()
            return f
        if tok.kind == ")":
            raise self.fail("unbalanced ')' or missing operand before it", tok)
        if tok.kind == "end":
            raise self.fail("formula ends where an operand was expected", tok)
        raise self.fail(
            f"expected a proposition, 'true', 'false', '(' or a unary operator, found {_describe(tok)}",
            tok,
        )


def parse(text: str) -> Formula:
    """Parse an LTL formula in spin/ltl2ba syntax; raises :class:`LtlSyntaxError`."""
    if not isinstance(text, str):
        raise TypeError(f"parse() wants a str, got {type(text).__name__}")
    if "\n" in text.strip():
        col = text.index("\n") + 1
        raise LtlSyntaxError("a formula is one line", text.replace("\n", " "), col)
    return _Parser(text).parse()
