"""The external-translator runner with stand-in ``ltl2ba`` executables (real processes):
ltl2ba's own never-claim layout, a translator that hangs (timeout), one that fails."""

from __future__ import annotations

import random
import stat
from pathlib import Path

import pytest

from ground_station.cli_automaton import main
from ground_station.planner.ltl.external import ExternalTranslatorError, run_external
from ground_station.planner.ltl.language import buchi_accepts_lasso
from ground_station.planner.ltl.random_formulas import random_lasso
from ground_station.planner.ltl.semantics import holds_on_lasso

# a never claim for "[]<>a && []<>b" in the layout ltl2ba prints (if/fi bodies, (1) for true)
LTL2BA_OUTPUT = """never { /* []<>a && []<>b */
T0_init:
	if
	:: (1) -> goto T0_init
	:: (a) -> goto T1_S2
	:: (a && b) -> goto accept_S1
	fi;
T1_S2:
	if
	:: (1) -> goto T1_S2
	:: (b) -> goto accept_S1
	fi;
accept_S1:
	if
	:: (1) -> goto T0_init
	:: (a) -> goto T1_S2
	:: (a && b) -> goto accept_S1
	fi;
}
"""


def fake_translator(tmp_path: Path, monkeypatch: pytest.MonkeyPatch, script: str) -> None:
    exe = tmp_path / "ltl2ba"
    exe.write_text("#!/bin/sh\n" + script)
    exe.chmod(exe.stat().st_mode | stat.S_IXUSR)
    monkeypatch.setenv("PATH", f"{tmp_path}:/usr/bin:/bin")


def test_reads_ltl2ba_layout(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    (tmp_path / "out.txt").write_text(LTL2BA_OUTPUT)
    fake_translator(tmp_path, monkeypatch, f'[ "$1" = "-f" ] || exit 3\ncat "{tmp_path}/out.txt"\n')
    b = run_external("ltl2ba", "[]<>a && []<>b")
    assert b.states == ("T0_init", "T1_S2", "accept_S1")
    assert b.accepting == {"accept_S1"}
    rng = random.Random(8)
    for _ in range(200):
        prefix, loop = random_lasso(rng, ("a", "b"))
        assert buchi_accepts_lasso(b, prefix, loop) == holds_on_lasso(
            "[]<>a && []<>b", prefix, loop
        )


def test_timeout(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    fake_translator(tmp_path, monkeypatch, "exec sleep 30\n")
    with pytest.raises(ExternalTranslatorError, match=r"timed out after 0\.5 s"):
        run_external("ltl2ba", "a", timeout_s=0.5)
    assert main(["--translator", "ltl2ba", "--timeout", "0.5", "a"]) == 1
    err = capsys.readouterr().err
    assert "timed out" in err and err.count("\n") == 1


def test_failure_is_reported(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    fake_translator(tmp_path, monkeypatch, 'echo "ltl2ba: syntax error" >&2\nexit 1\n')
    with pytest.raises(ExternalTranslatorError, match=r"ltl2ba failed .*syntax error"):
        run_external("ltl2ba", "a")


def test_garbage_never_claim_is_a_clear_error(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    fake_translator(
        tmp_path,
        monkeypatch,
        'printf "never {\\nT0_init:\\n\\tif\\n\\t:: what is this\\n\\tfi;\\n}\\n"\n',
    )
    assert main(["--translator", "ltl2ba", "a"]) == 1
    err = capsys.readouterr().err
    assert "cannot read" in err and "line 4" in err and err.count("\n") == 1
