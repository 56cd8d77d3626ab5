"""Second opinions: run ``spin -f`` or ``ltl2ba -f`` and read their never claim back.

This is the only module of the package that starts processes; the translators never use
it. :func:`run_external` hands the formula over in fully parenthesised spin syntax (``R``
printed as ``V``; spin has no ``X``, so it refuses such formulas with its own message),
with a timeout, and :func:`parse_never_claim` turns the claim into a :class:`Buchi`.

Never-claim conventions understood: states are introduced by one or more labels
(``accept_init:`` followed by ``T0_init:`` is one state); a label starting with
``accept_`` makes the state accepting, one ending in ``_init`` makes it initial; a state
body is ``if``/``do`` with options ``:: (guard) -> goto label``; spin's
``:: atomic { (g) -> assert(!(g)) }`` means an edge on ``g`` to the universal accepting
state ``accept_all``; ``skip`` is a ``true`` self-loop; ``false;`` is a state without
edges. Guards are boolean expressions in spin syntax (``1``/``0`` are true/false).
"""

from __future__ import annotations

import re
import resource
import shutil
import subprocess
import tempfile
from collections.abc import Iterable

from ground_station.errors import GroundStationError
from ground_station.planner.automata import TRUE_CUBE, Buchi, Cube, Edge, Guard
from ground_station.planner.ltl.parser import LtlSyntaxError, parse
from ground_station.planner.ltl.syntax import And, Const, Formula, Not, Or, Prop

TRANSLATORS = ("spin", "ltl2ba")


class ExternalTranslatorError(GroundStationError, RuntimeError):
    """The external translator is missing, failed, timed out or printed no never claim."""


class NeverClaimError(GroundStationError, ValueError):
    """A never claim that cannot be read (names the line)."""


def _dnf(f: Formula, neg: bool = False) -> list[Cube]:
    if isinstance(f, Const):
        return [TRUE_CUBE] if f.value != neg else []
    if isinstance(f, Prop):
        return [Cube(neg=frozenset([f.name]))] if neg else [Cube(pos=frozenset([f.name]))]
    if isinstance(f, Not):
        return _dnf(f.arg, not neg)
    if isinstance(f, And | Or):
        conj = isinstance(f, And) != neg
        parts = [_dnf(a, neg) for a in f.args]
        if not conj:
            return [c for p in parts for c in p]
        acc = [TRUE_CUBE]
        for p in parts:
            acc = [x for a in acc for b in p if (x := a.conjoin(b)) is not None]
        return acc
    raise NeverClaimError(f"guard {f} is not a boolean expression")


def parse_guard(text: str) -> Guard:
    """A spin guard expression as a :class:`Guard`."""
    spin_text = re.sub(r"\b1\b", "true", re.sub(r"\b0\b", "false", text))
    try:
        f = parse(spin_text)
    except LtlSyntaxError as exc:
        raise NeverClaimError(f"guard {text!r}: {exc}") from None
    return Guard.of(_dnf(f))


_OPTION = re.compile(r"::\s*(?P<guard>.*?)\s*->\s*goto\s+(?P<dst>\w+)\s*$")
_ATOMIC = re.compile(r"::\s*atomic\s*\{\s*(?P<guard>.*?)\s*->\s*assert\s*\(.*\)\s*\}\s*$")
_LABEL = re.compile(r"^(\w+)\s*:\s*$")


def parse_never_claim(text: str, props: Iterable[str] = ()) -> Buchi:
    """Read a spin/ltl2ba never claim into a Büchi automaton over ``props`` ∪ guard props."""
    body = re.sub(r"/\*.*?\*/", "", text, flags=re.S)
    start = body.find("never")
    if start < 0:
        raise NeverClaimError("no 'never {' block found")
    lines = body[start:].splitlines()
    state_of_label: dict[str, str] = {}
    states: list[str] = []
    accepting: set[str] = set()
    initial: list[str] = []
    edges: list[tuple[str, Guard, str]] = []
    current: str | None = None
    pending_labels: list[str] = []
    universal_used = False

    def open_state() -> str:
        nonlocal current, pending_labels
        if pending_labels:
            name = pending_labels[0]
            states.append(name)
            for lab in pending_labels:
                state_of_label[lab] = name
                if lab.startswith("accept_"):
                    accepting.add(name)
                if lab.endswith("_init"):
                    initial.append(name)
            pending_labels = []
            current = name
        if current is None:
            raise NeverClaimError("a transition before the first state label")
        return current

    for lineno, raw in enumerate(lines[1:], start=2):
        line = raw.strip()
        if not line or line in ("if", "do", "fi;", "od;", "fi", "od", "}", "{"):
            continue
        m = _LABEL.match(line)
        if m:
            pending_labels.append(m.group(1))
            continue
        src = open_state()
        if line in ("skip", "skip;"):
            edges.append((src, Guard((TRUE_CUBE,)), src))
            continue
        if line in ("false", "false;") or re.fullmatch(r"::\s*\(?\s*(false|0)\s*\)?\s*;?", line):
            continue
        m = _ATOMIC.match(line)
        if m:
            edges.append((src, parse_guard(m.group("guard")), "accept_all"))
            universal_used = True
            continue
        m = _OPTION.match(line)
        if m:
            edges.append((src, parse_guard(m.group("guard")), m.group("dst")))
            continue
        raise NeverClaimError(f"line {lineno}: cannot read {line!r}")
    if pending_labels:
        open_state()
    if universal_used and "accept_all" not in state_of_label:
        states.append("accept_all")
        state_of_label["accept_all"] = "accept_all"
        accepting.add("accept_all")
        edges.append(("accept_all", Guard((TRUE_CUBE,)), "accept_all"))
    if not initial:
        raise NeverClaimError("no initial state (a label ending in '_init')")
    out: list[Edge] = []
    merged: dict[tuple[str, str], list[Cube]] = {}
    for src, guard, dst in edges:
        if dst not in state_of_label:
            raise NeverClaimError(f"goto {dst}: no such label")
        if guard.is_false:
            continue
        merged.setdefault((src, state_of_label[dst]), []).extend(guard.cubes)
    for (src, dst), cubes in merged.items():
        out.append(Edge(src, Guard.of(cubes), dst))
    all_props = set(props)
    for e in out:
        all_props |= e.guard.props()
    return Buchi(
        props=tuple(sorted(all_props)),
        states=tuple(states),
        initial=tuple(initial),
        accepting=frozenset(accepting),
        edges=tuple(out),
    )


def _limit_memory(limit_bytes: int) -> None:
    resource.setrlimit(resource.RLIMIT_AS, (limit_bytes, limit_bytes))


def run_external(
    translator: str, formula: str | Formula, timeout_s: float = 10.0, memory_mb: int = 1024
) -> Buchi:
    """Translate with the external ``spin`` or ``ltl2ba`` binary (must be on PATH), within
    ``timeout_s`` seconds and ``memory_mb`` MiB of address space (spin can exhaust the
    machine's memory on until chains)."""
    if translator not in TRANSLATORS:
        raise ExternalTranslatorError(
            f"unknown translator {translator!r} (expected one of {', '.join(TRANSLATORS)})"
        )
    exe = shutil.which(translator)
    if exe is None:
        raise ExternalTranslatorError(f"{translator} is not on PATH")
    f = parse(formula) if isinstance(formula, str) else formula
    try:
        with tempfile.TemporaryDirectory(prefix="rhtl-ltl-") as scratch:  # spin may write files
            proc = subprocess.run(
                [exe, "-f", str(f)],
                capture_output=True,
                text=True,
                timeout=timeout_s,
                check=False,
                cwd=scratch,
                preexec_fn=lambda: _limit_memory(memory_mb * 1024 * 1024),
            )
    except subprocess.TimeoutExpired:
        raise ExternalTranslatorError(
            f"{translator} timed out after {timeout_s:g} s on {f}"
        ) from None
    out = proc.stdout
    if proc.returncode != 0 or "never" not in out or "}" not in out:
        msg = [ln for ln in (out + proc.stderr).strip().splitlines() if ln.strip()]
        first = msg[0] if msg else f"exit status {proc.returncode}"
        if "out of memory" in (out + proc.stderr).lower() or proc.returncode < 0:
            first = f"out of memory or killed ({memory_mb} MiB limit): {first}"
        raise ExternalTranslatorError(f"{translator} failed on {f}: {first}")
    return parse_never_claim(out, f.props())
