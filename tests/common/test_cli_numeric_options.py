"""No numeric option of any command takes NaN, an infinity or an absurd magnitude.

An outside tester found `--speed 1e9`, `--camera-rate 1e9`, `--duration-s 1e308`, `--seed -1`,
`--ceiling-m nan` (every safety comparison then false) and SITL fault knobs of NaN accepted,
some failing only inside a child after the run had started. The oracle here does not list
the options: it collects every argparse parser the commands build (by intercepting
``parse_args``), finds every option whose type turns "1" into a number, and feeds each the
same hostile texts. A new option with a bare ``type=float`` fails this test.
"""

from __future__ import annotations

import argparse
import contextlib
import importlib
import math
from typing import Any

import pytest

from rhtl.cli import SUBCOMMANDS

HOSTILE = ["nan", "NaN", "inf", "-inf", "1e308", "-1e308", "1e400", "9" * 400]
# documented exceptions: what the help text says the option takes
ALLOWED = {
    ("rhtl sitl", "--max-lag-ms"): {"inf", "1e308", "1e400", "9" * 400}
}  # 'inf': never slow down
# how to reach each parser: a command with sub-commands is called once per sub-command
ARGV = {"vision": [[], ["classify"], ["calibrate"]], "signing": [["setup"]], "security": [["init"]]}


class _Captured(Exception):
    pass


def _parsers() -> dict[str, argparse.ArgumentParser]:
    found: dict[str, argparse.ArgumentParser] = {}
    original = argparse.ArgumentParser.parse_args

    def capture(self: argparse.ArgumentParser, *a: Any, **k: Any) -> Any:
        found[self.prog] = self
        raise _Captured

    argparse.ArgumentParser.parse_args = capture  # type: ignore[method-assign]
    try:
        for name, (module, _help) in SUBCOMMANDS.items():
            try:
                main = importlib.import_module(module).main
            except ImportError:  # an optional extra (natnet) not installed
                continue
            for argv in ARGV.get(name, [[]]):
                with contextlib.suppress(_Captured, SystemExit):
                    main(argv)
    finally:
        argparse.ArgumentParser.parse_args = original  # type: ignore[method-assign]
    # sub-commands' parsers (signing setup, security init)
    todo = list(found.values())
    while todo:
        p = todo.pop()
        for action in p._actions:
            if isinstance(action, argparse._SubParsersAction):
                for sub in action.choices.values():
                    if sub.prog not in found:
                        found[sub.prog] = sub
                        todo.append(sub)
    return found


PARSERS = _parsers()


def _numeric_options() -> list[tuple[str, str, Any]]:
    out = []
    for prog, p in sorted(PARSERS.items()):
        for action in p._actions:
            t = action.type
            if t is None or t is str or not callable(t) or not action.option_strings:
                continue
            try:
                v = t("1")
            except Exception:
                continue
            if isinstance(v, int | float) or hasattr(v, "factor"):
                out.append((prog, action.option_strings[-1], t))
    return out


NUMERIC = _numeric_options()


def test_the_commands_parsers_were_found() -> None:
    progs = set(PARSERS)
    for want in ("rhtl run", "rhtl sitl", "rhtl onboard", "rhtl plan", "rhtl fly"):
        assert want in progs, progs
    assert len(NUMERIC) >= 40, NUMERIC  # every command's numbers, not a handful


@pytest.mark.parametrize(
    ("prog", "option", "parse"), NUMERIC, ids=[f"{p}:{o}" for p, o, _ in NUMERIC]
)
def test_no_numeric_option_takes_nan_inf_or_absurd_values(prog: str, option: str, parse) -> None:
    allowed = ALLOWED.get((prog, option), set())
    for text in HOSTILE:
        if text in allowed:
            continue
        try:
            v = parse(text)
        except (argparse.ArgumentTypeError, ValueError, TypeError):
            continue
        value = getattr(v, "factor", v)
        pytest.fail(f"{prog} {option} {text[:20]} was taken as {value!r:.40}")


def test_bare_float_and_int_types_are_not_used() -> None:
    bare = [
        f"{prog} {a.option_strings[-1]}"
        for prog, p in PARSERS.items()
        for a in p._actions
        if a.type in (float, int) and a.option_strings
    ]
    assert bare == [], bare


def test_a_bounded_type_names_the_range() -> None:
    from rhtl.cli_options import number_in

    with pytest.raises(argparse.ArgumentTypeError, match=r"in \[0, 1\], got 'nan'"):
        number_in(0.0, 1.0)("nan")
    assert math.isinf(number_in(0.0, math.inf)("inf"))
