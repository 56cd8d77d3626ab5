"""Exports: our never claim reads back to the same language, HOA header, JSON schema."""

from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
from pathlib import Path

import pytest

from ground_station.planner.automata import Guard
from ground_station.planner.ltl import parse, to_buchi, to_dfa
from ground_station.planner.ltl.export import to_hoa, to_json, to_json_dict, to_never
from ground_station.planner.ltl.external import parse_guard, parse_never_claim
from ground_station.planner.ltl.language import intersection_is_empty
from ground_station.planner.ltl.syntax import Not

FORMULAS = [
    "[]<> photo && [](photo -> (photo U (!photo U upload)))",
    "[](a -> <>b)",
    "<>[]a || []<>b",
    "!b U a && !c U b",
    "false",
    "true",
    "X (a || !b)",
]


@pytest.mark.parametrize("formula", FORMULAS)
def test_never_claim_round_trip(formula: str) -> None:
    b = to_buchi(formula)
    text = to_never(b, formula)
    assert text.startswith("never {")
    back = parse_never_claim(text, b.props)
    assert len(back.states) == len(b.states)
    assert len(back.accepting) == len(b.accepting)
    assert all(s.startswith("accept_") for s in back.accepting)
    # same language: back ∩ ours(¬φ) = ∅ and ours(φ) ∩ ... is the identity, so check both ways
    neg = to_buchi(Not(parse(formula)))
    assert intersection_is_empty(back, neg)
    assert intersection_is_empty(b, neg)
    if formula not in ("false",):
        assert not intersection_is_empty(back, b)


def test_never_claim_labels() -> None:
    text = to_never(to_buchi("[]<>a"), "[]<>a")
    labels = re.findall(r"^(\w+):$", text, flags=re.M)
    assert labels[0].endswith("_init")
    assert any(lab.startswith("accept_") for lab in labels)
    assert "/* []<>a */" in text


@pytest.mark.parametrize("formula", FORMULAS)
def test_hoa_header_and_body(formula: str) -> None:
    b = to_buchi(formula)
    text = to_hoa(b, name=formula)
    lines = text.splitlines()
    assert lines[0] == "HOA: v1"
    header = lines[: lines.index("--BODY--")]
    fields = {ln.split(":", 1)[0]: ln.split(":", 1)[1].strip() for ln in header}
    assert fields["States"] == str(len(b.states))
    assert fields["Start"] == "0"
    assert fields["acc-name"] == "Buchi"
    assert fields["Acceptance"] == "1 Inf(0)"
    ap = fields["AP"].split()
    assert int(ap[0]) == len(b.props) and [p.strip('"') for p in ap[1:]] == list(b.props)
    assert lines[-1] == "--END--"
    body = lines[lines.index("--BODY--") + 1 : -1]
    states = [ln for ln in body if ln.startswith("State:")]
    assert len(states) == len(b.states)
    assert sum(ln.endswith("{0}") for ln in states) == len(b.accepting)
    assert sum(ln.startswith("[") for ln in body) == len(b.edges)
    for ln in body:
        if ln.startswith("["):
            assert re.fullmatch(r"\[(t|f|!?\d+(&!?\d+)*( \| !?\d+(&!?\d+)*)*)\] \d+", ln), ln


def test_hoa_of_a_dfa() -> None:
    text = to_hoa(to_dfa("a U b"))
    assert "rhtl-kind: dfa" in text
    assert "deterministic complete" in text


def test_json_schema() -> None:
    b = to_buchi("[](a -> <>b)")
    doc = json.loads(to_json(b))
    assert set(doc) == {"kind", "props", "states", "initial", "accepting", "transitions"}
    assert doc["kind"] == "buchi" and doc["props"] == ["a", "b"]
    assert doc["initial"] == ["q0"]
    assert set(doc["accepting"]) <= set(doc["states"])
    for t in doc["transitions"]:
        assert set(t) == {"from", "to", "guard"}
        assert t["from"] in doc["states"] and t["to"] in doc["states"]
    # guards are spin expressions that parse back to the same guard
    for e, t in zip(b.edges, doc["transitions"], strict=True):
        assert parse_guard(t["guard"]).cubes == Guard.of(e.guard.cubes).cubes
    d = to_json_dict(to_dfa("a U b"))
    assert d["kind"] == "dfa" and d["initial"] == ["q0"]
    assert "\n" not in to_json(b)


@pytest.mark.skipif(
    shutil.which("spin") is None and not os.environ.get("CI"),
    reason="spin is not installed (CI installs it and never skips)",
)
@pytest.mark.parametrize(
    "formula", ["[]<> photo && [](photo -> (photo U (!photo U upload)))", "false", "<>[]photo"]
)
def test_spin_accepts_our_never_claim_in_a_model(formula: str, tmp_path: Path) -> None:
    model = tmp_path / "model.pml"
    model.write_text(
        "bool photo, upload;\n"
        "active proctype world() { do :: photo = !photo :: upload = !upload od }\n"
        + to_never(to_buchi(formula), formula)
    )
    proc = subprocess.run(
        ["spin", "-a", "model.pml"],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=60,
        check=False,
    )
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "error" not in (proc.stdout + proc.stderr).lower()
    assert (tmp_path / "pan.c").exists()
