"""``rhtl automaton``: formats, stdin mode, external translators, bad input."""

from __future__ import annotations

import io
import json
import os
import shutil
import subprocess
import sys

import pytest

from ground_station.cli_automaton import main

PAPER = "[]<> photo && [](photo -> (photo U (!photo U upload)))"


def run_cli(*args: str, stdin: str | None = None) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "rhtl.cli", "automaton", *args],
        input=stdin,
        capture_output=True,
        text=True,
        timeout=60,
        check=False,
    )


@pytest.mark.parametrize(
    "formula", ["a U (b", "a && b)", "Photo", "a & b", "a && && b", "", "a U", "[]<>Fire"]
)
def test_bad_formulas_exit_2_with_one_line(
    formula: str, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main([formula]) == 2
    out, err = capsys.readouterr()
    assert out == ""
    first, *caret = err.splitlines()
    assert "column" in first and len(caret) == 2  # the error line, then the formula and a caret
    assert "Traceback" not in err


def test_bad_formula_through_the_real_entry_point() -> None:
    proc = run_cli("a U (b")
    assert proc.returncode == 2
    assert proc.stdout == ""
    first, formula_line, caret_line = proc.stderr.rstrip("\n").split("\n")
    assert "column 7" in first and "Traceback" not in proc.stderr
    # the caret stands under column 7 of the formula as shown
    assert caret_line.index("^") - formula_line.index("a U (b") == 6


def test_not_cosafe_exits_2(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["--cosafe", "[]a"]) == 2
    err = capsys.readouterr().err
    assert "not syntactically co-safe" in err and err.count("\n") == 1


def test_formats(capsys: pytest.CaptureFixture[str]) -> None:
    assert main([PAPER]) == 0
    assert capsys.readouterr().out.startswith("never { /* " + PAPER)
    assert main([PAPER, "--format", "hoa"]) == 0
    assert capsys.readouterr().out.startswith("HOA: v1\n")
    assert main([PAPER, "--format", "json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["kind"] == "buchi" and len(doc["states"]) <= 5
    assert main(["--cosafe", "--format", "json", "(true U end) && <>a"]) == 0
    assert json.loads(capsys.readouterr().out)["kind"] == "dfa"


def test_stdin_mode_one_result_a_line(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    lines = ["a U b", "(a", "", "[]<>a && []<>b", "A"]
    monkeypatch.setattr(sys, "stdin", io.StringIO("\n".join(lines) + "\n"))
    assert main(["-", "--format", "json"]) == 1
    out = capsys.readouterr().out.splitlines()
    docs = [json.loads(x) for x in out]
    assert len(docs) == len(lines)  # line N of the output answers line N of the input
    assert docs[0]["kind"] == "buchi"
    assert docs[1]["formula"] == "(a" and "column" in docs[1]["error"]
    assert docs[2] == {"formula": "", "error": "empty formula"}
    assert docs[3]["kind"] == "buchi"
    assert docs[4]["formula"] == "A" and "error" in docs[4]


def test_stdin_mode_all_good_exits_0() -> None:
    proc = run_cli("-", "--format", "json", "--cosafe", stdin="a U b\n<>a && <>b\n")
    assert proc.returncode == 0, proc.stderr
    assert [json.loads(x)["kind"] for x in proc.stdout.splitlines()] == ["dfa", "dfa"]


@pytest.mark.skipif(
    shutil.which("spin") is None and not os.environ.get("CI"),
    reason="spin is not installed (CI installs it and never skips)",
)
def test_spin_translator(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["--translator", "spin", "--format", "json", "a U b"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["kind"] == "buchi" and doc["accepting"]
    assert main(["--translator", "spin", "X a"]) == 1  # spin has no X
    assert "spin failed" in capsys.readouterr().err


def test_missing_translator_and_bad_combination(
    capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setenv("PATH", "/nonexistent")
    assert main(["--translator", "ltl2ba", "a"]) == 1
    assert "not on PATH" in capsys.readouterr().err
    assert main(["--translator", "spin", "--cosafe", "<>a"]) == 2
