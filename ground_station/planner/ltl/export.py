"""Exports of automata: spin/ltl2ba never claim, HOA v1, and the project's JSON.

Design decisions:

* **Never claim.** One label per state in state order: the initial state is
  ``accept_init`` or ``T0_init``, the others ``accept_S<k>`` / ``T0_S<k>`` (k = the
  state's index); each body is ``if :: (guard) -> goto label ... fi;`` and a state without
  edges is ``false;``. Guards are spin syntax (``&&``, ``||``, ``!``, ``true``/``false``).
  A never claim has one initial state; an automaton with several gets a fresh ``init``
  state with the union of their edges.
* **HOA v1** with state-based Büchi acceptance (``Acceptance: 1 Inf(0)``), ``AP`` in
  ``props`` order, labels over AP indices. A DFA is written in the same form: its
  accepting states are closed under successors, so read as a Büchi automaton it accepts
  exactly the infinite words that have an accepted prefix, i.e. the scLTL formula's
  ω-language; the ignorable header ``rhtl-kind: dfa`` says so, with
  ``deterministic complete`` properties.
* **JSON** exactly as issue 2 specifies: ``kind``, ``props``, ``states``, ``initial``,
  ``accepting``, ``transitions`` (``from``, ``to``, ``guard`` in spin syntax).
"""

from __future__ import annotations

import json
from typing import Any

from ground_station.planner.automata import Buchi, Dfa, Edge, Guard

Automaton = Buchi | Dfa


def _initial_states(a: Automaton) -> tuple[str, ...]:
    return (a.initial,) if isinstance(a, Dfa) else a.initial


def to_json_dict(a: Automaton) -> dict[str, Any]:
    """The issue-2 JSON document as a dict."""
    return {
        "kind": "dfa" if isinstance(a, Dfa) else "buchi",
        "props": list(a.props),
        "states": list(a.states),
        "initial": list(_initial_states(a)),
        "accepting": [s for s in a.states if s in a.accepting],
        "transitions": [{"from": e.src, "to": e.dst, "guard": e.guard.to_spin()} for e in a.edges],
    }


def to_json(a: Automaton) -> str:
    """The JSON document on one line."""
    return json.dumps(to_json_dict(a), separators=(", ", ": "))


def _comment_safe(text: str) -> str:
    return text.replace("*/", "* /")


def to_never(a: Automaton, formula: str | None = None) -> str:
    """A spin never claim (``accept_`` labels mark accepting states)."""
    states = list(a.states)
    edges: dict[str, list[Edge]] = {s: [] for s in states}
    for e in a.edges:
        edges[e.src].append(e)
    initial = _initial_states(a)
    if len(initial) == 1:
        init = initial[0]
    else:
        init = "init"
        while init in edges:
            init += "_"
        edges[init] = [Edge(init, e.guard, e.dst) for s in initial for e in edges[s]]
        states.insert(0, init)
    order = [init] + [s for s in states if s != init]
    label: dict[str, str] = {}
    for k, s in enumerate(order):
        prefix = "accept" if s in a.accepting else "T0"
        label[s] = f"{prefix}_init" if s == init else f"{prefix}_S{k}"
    head = f"never {{ /* {_comment_safe(formula)} */" if formula else "never {"
    lines = [head]
    for s in order:
        lines.append(f"{label[s]}:")
        if not edges[s]:
            lines.append("\tfalse;")
            continue
        lines.append("\tif")
        for e in edges[s]:
            lines.append(f"\t:: ({e.guard.to_spin()}) -> goto {label[e.dst]}")
        lines.append("\tfi;")
    lines.append("}")
    return "\n".join(lines) + "\n"


def _hoa_label(guard: Guard, ap_index: dict[str, int]) -> str:
    if guard.is_false:
        return "f"
    if guard.is_true:
        return "t"
    cubes = []
    for c in guard.cubes:
        lits = [str(ap_index[p]) for p in sorted(c.pos, key=ap_index.__getitem__)]
        lits += [f"!{ap_index[p]}" for p in sorted(c.neg, key=ap_index.__getitem__)]
        cubes.append("&".join(lits))
    return " | ".join(cubes)


def _quote(text: str) -> str:
    return '"' + text.replace("\\", "\\\\").replace('"', '\\"') + '"'


def to_hoa(a: Automaton, name: str | None = None) -> str:
    """The automaton in the Hanoi Omega-Automata format, version 1."""
    idx = {s: k for k, s in enumerate(a.states)}
    props = list(a.props)
    for e in a.edges:  # guards may mention propositions outside props (foreign automata)
        for p in sorted(e.guard.props()):
            if p not in props:
                props.append(p)
    ap_index = {p: k for k, p in enumerate(props)}
    lines = ["HOA: v1"]
    if name:
        lines.append(f"name: {_quote(name)}")
    lines.append(f"States: {len(a.states)}")
    for s in _initial_states(a):
        lines.append(f"Start: {idx[s]}")
    lines.append(" ".join([f"AP: {len(props)}", *(_quote(p) for p in props)]))
    lines.append("acc-name: Buchi")
    lines.append("Acceptance: 1 Inf(0)")
    properties = ["trans-labels", "explicit-labels", "state-acc"]
    if isinstance(a, Dfa):
        properties += ["deterministic", "complete"]
        lines.append("rhtl-kind: dfa")
    lines.append("properties: " + " ".join(properties))
    lines.append("--BODY--")
    out: dict[str, list[Edge]] = {s: [] for s in a.states}
    for e in a.edges:
        out[e.src].append(e)
    for s in a.states:
        acc = " {0}" if s in a.accepting else ""
        lines.append(f"State: {idx[s]} {_quote(s)}{acc}")
        for e in out[s]:
            lines.append(f"[{_hoa_label(e.guard, ap_index)}] {idx[e.dst]}")
    lines.append("--END--")
    return "\n".join(lines) + "\n"
