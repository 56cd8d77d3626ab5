"""``rhtl automaton``: translate LTL to a Büchi automaton, or scLTL to a DFA (``--cosafe``).

Usage::

    rhtl automaton FORMULA [--cosafe] [--format never|hoa|json] [--translator builtin|spin|ltl2ba]
    rhtl automaton - < formulas.txt       # one formula a line, one result a line

Exit status: 0 on success; 2 for bad input (a formula that does not parse, a formula
that is not co-safe with ``--cosafe``, an impossible option combination); 1 when an
external translator is missing, fails or times out, and, with ``-``, when any line
failed (such a line prints ``{"formula": ..., "error": ...}`` in its place and the other
lines are still translated). Errors are one line on standard error, never a traceback.
"""

from __future__ import annotations

import argparse
import json
import logging
import sys
import textwrap
from collections.abc import Callable, Iterator
from typing import TextIO

from ground_station.planner.automata import Buchi, Dfa
from ground_station.planner.ltl import LtlSyntaxError, NotCoSafeError, parse, to_buchi, to_dfa
from ground_station.planner.ltl.export import to_hoa, to_json, to_never
from ground_station.planner.ltl.external import (
    ExternalTranslatorError,
    NeverClaimError,
    run_external,
)
from rhtl.cli_options import positive_seconds
from rhtl.cli_usage import OneLineParser

log = logging.getLogger(__name__)

BAD_INPUT = 2
FAILED = 1
MAX_FORMULA_CHARS = 1 << 16  # a line of ``-`` input; /dev/zero must not be read to the end


class _BadInput(Exception):
    """Bad input: ``str()`` is the one-line error; ``caret`` (if any) is the formula with a
    caret under the offending column, printed below it on a terminal."""

    def __init__(self, message: str, caret: str = "") -> None:
        super().__init__(message)
        self.caret = caret


def _parser() -> argparse.ArgumentParser:
    p = OneLineParser(
        prog="rhtl automaton",
        description="Translate an LTL formula to a Büchi automaton, or an scLTL formula to a DFA.",
    )
    p.add_argument(
        "formula",
        metavar="FORMULA",
        help="the formula in spin syntax, or - to read formulas from stdin, one a line",
    )
    p.add_argument(
        "--cosafe",
        action="store_true",
        help="build the minimal DFA of an scLTL formula's good prefixes",
    )
    p.add_argument(
        "--format",
        choices=("never", "hoa", "json"),
        default="never",
        help="output format (default: never)",
    )
    p.add_argument(
        "--translator",
        choices=("builtin", "spin", "ltl2ba"),
        default="builtin",
        help="who translates (default: builtin)",
    )
    p.add_argument(
        "--timeout",
        type=positive_seconds,
        default=30.0,
        metavar="S",
        help="timeout for an external translator in seconds (default 30)",
    )
    return p


def _translate(text: str, args: argparse.Namespace) -> Buchi | Dfa:
    try:
        formula = parse(text)
        if args.translator != "builtin":
            return run_external(args.translator, formula, timeout_s=args.timeout)
        return to_dfa(formula) if args.cosafe else to_buchi(formula)
    except LtlSyntaxError as exc:
        raise _BadInput(f"bad formula {text!r}: {exc}", caret=exc.caret) from None
    except NotCoSafeError as exc:
        raise _BadInput(str(exc)) from None


def _formatter(args: argparse.Namespace) -> Callable[[Buchi | Dfa, str], str]:
    if args.format == "json":
        return lambda a, _text: to_json(a)
    if args.format == "hoa":
        return lambda a, text: to_hoa(a, name=text).rstrip("\n")
    return lambda a, text: to_never(a, formula=text).rstrip("\n")


def formula_lines(stream: TextIO, limit: int) -> Iterator[str | None]:
    """The lines of ``stream``, each read with at most ``limit + 1`` characters in memory;
    a longer line is given as None (one output line for it, at once) and skipped to its end."""
    while True:
        line = stream.readline(limit + 1)
        if not line:
            return
        if len(line) <= limit or line.endswith("\n"):
            yield line
            continue
        yield None
        while line and not line.endswith("\n"):  # the rest of the long line, in pieces
            line = stream.readline(limit + 1)


def main(argv: list[str]) -> int:
    args = _parser().parse_args(argv)
    if args.cosafe and args.translator != "builtin":
        print(
            f"rhtl automaton: --cosafe builds a DFA, which {args.translator} cannot; use --translator builtin",
            file=sys.stderr,
        )
        return BAD_INPUT
    if args.timeout <= 0:
        print("rhtl automaton: --timeout must be positive", file=sys.stderr)
        return BAD_INPUT
    fmt = _formatter(args)
    if args.formula != "-":
        try:
            print(fmt(_translate(args.formula, args), args.formula))
        except _BadInput as exc:
            print(f"rhtl automaton: {exc}", file=sys.stderr)
            if exc.caret:
                print(textwrap.indent(exc.caret, "  "), file=sys.stderr)
            return BAD_INPUT
        except (ExternalTranslatorError, NeverClaimError) as exc:
            print(f"rhtl automaton: {exc}", file=sys.stderr)
            return FAILED
        return 0
    status = 0
    for raw in formula_lines(sys.stdin, MAX_FORMULA_CHARS):
        text = raw.strip() if raw is not None else "..."
        try:
            if raw is None:
                raise _BadInput(f"line longer than {MAX_FORMULA_CHARS} characters")
            if not text:  # keep line N of the output for line N of the input
                raise _BadInput("empty formula")
            out = fmt(_translate(text, args), text)
        except (_BadInput, ExternalTranslatorError, NeverClaimError) as exc:
            out = json.dumps({"formula": text, "error": str(exc)})
            status = FAILED
        print(out, flush=True)
    return status
