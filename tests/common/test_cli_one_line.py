"""Issue 15 item 5: one-line argument errors on every command, suggestions for a misspelt
command or proposition (exit 2), output paths and endpoints checked before work starts."""

from __future__ import annotations

import subprocess
import sys
import time
from pathlib import Path

import pytest

from rhtl.cli import SUBCOMMANDS

ROOT = Path(__file__).resolve().parents[2]
PAPER = ROOT / "missions" / "paper.toml"


def rhtl(*args: str, timeout_s: float = 60.0) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "rhtl.cli", *args],
        capture_output=True,
        text=True,
        timeout=timeout_s,
        cwd=ROOT,
    )


def one_line(proc: subprocess.CompletedProcess[str], status: int = 2) -> str:
    assert proc.returncode == status, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1, proc.stderr
    assert "Traceback" not in proc.stderr and not lines[0].startswith("usage:")
    return lines[0]


@pytest.mark.parametrize("command", sorted(SUBCOMMANDS))
def test_an_unknown_option_is_one_line(command: str) -> None:
    line = one_line(rhtl(command, "--no-such-option"))
    assert line.startswith(f"rhtl {command}"), line


@pytest.mark.parametrize(
    ("typed", "meant"), [("rn", "run"), ("replya", "replay"), ("plna", "plan")]
)
def test_a_misspelt_command_gets_a_suggestion(typed: str, meant: str) -> None:
    assert f"did you mean '{meant}'" in one_line(rhtl(typed))


def test_a_misspelt_proposition_is_bad_input_not_unsatisfiable(tmp_path: Path) -> None:
    text = PAPER.read_text().replace('global = "[]<> photo', 'global = "[]<> phot')
    assert "phot " in text
    mission = tmp_path / "typo.toml"
    mission.write_text(text)
    for cmd in (
        ("plan", str(mission), "--steps", "3"),
        ("run", str(mission), "--record", str(tmp_path / "r")),
    ):
        line = one_line(rhtl(*cmd))
        assert "'phot'" in line and "did you mean 'photo'" in line and str(mission) in line
    assert not (tmp_path / "r" / "summary.json").exists()
    # a name like no request stays an unsatisfiable mission (the bundled example)
    assert (
        rhtl("plan", str(ROOT / "missions" / "unsatisfiable.toml"), "--steps", "3").returncode == 3
    )


def test_plan_refuses_an_unwritable_plot_before_planning(tmp_path: Path) -> None:
    t0 = time.monotonic()
    proc = rhtl("plan", str(PAPER), "--steps", "400", "--plot", "/nonexistent/x.png")
    assert "no such directory /nonexistent" in one_line(proc)
    assert proc.stdout == ""  # not one step was planned
    assert time.monotonic() - t0 < 20
    assert "is a directory" in one_line(
        rhtl("plan", str(PAPER), "--steps", "3", "--plot", str(tmp_path))
    )


def test_fly_autopilot_without_zenoh_is_refused_at_once() -> None:
    t0 = time.monotonic()
    line = one_line(
        rhtl("fly", str(PAPER), "--path", "3,1;3,2", "--autopilot", "udpin://127.0.0.1:19540")
    )
    assert "--zenoh-connect" in line
    assert time.monotonic() - t0 < 20  # not the 60 s wait for a pose


def test_run_live_port_checked_at_the_door(tmp_path: Path) -> None:
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        busy = s.getsockname()[1]
        line = one_line(
            rhtl("run", str(PAPER), "--record", str(tmp_path / "r"), "--live", str(busy))
        )
    assert f"--live {busy}" in line
    assert not (tmp_path / "r" / "processes.json").exists()  # nothing was started
    assert "TCP port" in one_line(rhtl("run", str(PAPER), "--live", "70000"))
