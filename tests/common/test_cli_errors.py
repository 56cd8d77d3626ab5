"""Bad input on every command gives one line and the documented exit status, before any
process starts; never a traceback."""

from __future__ import annotations

import importlib.util
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
PAPER = str(ROOT / "missions" / "paper.toml")

AT_STEP_MISSION = """
[grid]
size = [6, 6]
[static]
photo = [[1, 1]]
[vehicle]
start = [0, 0]
sensing = [3, 3]
[spec]
global = "[]<> photo"
avoid = ["unsafe"]
[[dynamic]]
request = "unsafe"
cells = [[3, 3]]
appear = { at_step = 4 }
"""


def rhtl(*args: str, timeout_s: float = 60.0) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "rhtl.cli", *args],
        capture_output=True,
        text=True,
        timeout=timeout_s,
        cwd=ROOT,
    )


def assert_one_line(proc: subprocess.CompletedProcess[str], status: int, *needles: str) -> None:
    assert proc.returncode == status, proc.stderr
    assert "Traceback" not in proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1, proc.stderr
    for n in needles:
        assert n in lines[0]


@pytest.fixture()
def at_step_mission(tmp_path: Path) -> str:
    p = tmp_path / "at_step.toml"
    p.write_text(AT_STEP_MISSION)
    return str(p)


@pytest.mark.parametrize(
    "argv",
    [
        ("run", "{m}", "--record", "{tmp}/run"),
        ("fly", "{m}", "--path", "0,0;0,1", "--sitl"),
        ("sitl", "{m}"),
    ],
)
def test_at_step_is_refused_before_any_flight_starts(
    argv, at_step_mission: str, tmp_path: Path
) -> None:
    args = [a.format(m=at_step_mission, tmp=tmp_path) for a in argv]
    proc = rhtl(*args)
    assert_one_line(proc, 2, "[[dynamic]] #1.appear", "at_step")
    assert not (tmp_path / "run").exists()  # nothing was started or recorded


@pytest.mark.parametrize(
    "argv, needle",
    [
        (
            (
                "fly",
                PAPER,
                "--path",
                "3,1;3,2",
                "--autopilot",
                "udpin://0.0.0.0:14999",
                "--zenoh-connect",
                "bogus",
            ),
            "bogus",
        ),
        (("sitl", PAPER, "--zenoh-listen", "notalocator"), "notalocator"),
        (
            (
                "run",
                PAPER,
                "--autopilot",
                "udpin://0.0.0.0:14999",
                "--mocap",
                "zenoh",
                "--zenoh-listen",
                "nope",
            ),
            "nope",
        ),
        (("sitl", PAPER, "--signing-key", ""), "--signing-key"),
        (("run", PAPER, "--signing-key", ""), "--signing-key"),
        (("fly", PAPER, "--path", "3,1;3,2", "--sitl", "--signing-key", ""), "--signing-key"),
        (
            (
                "fly",
                PAPER,
                "--path",
                "3,1;3,2",
                "--sitl",
                "--backend",
                "mavsdk",
                "--signing-key",
                "k",
            ),
            "pymavlink",
        ),
        (
            (
                "fly",
                PAPER,
                "--path",
                "3,1;3,2",
                "--sitl",
                "--backend",
                "mavsdk",
                "--tlog",
                "x.tlog",
            ),
            "pymavlink",
        ),
    ],
)
def test_bad_endpoints_and_keys_are_bad_input(argv, needle: str) -> None:
    assert_one_line(rhtl(*argv), 2, needle)


@pytest.mark.parametrize(
    "cmd",
    [
        "vision",
        pytest.param(
            "mocap-bridge",
            marks=pytest.mark.skipif(
                importlib.util.find_spec("natnet") is None,
                reason="the natnet extra is not installed (pip install 'rhtl[natnet]'; CI installs it)",
            ),
        ),
    ],
)
def test_an_endpoint_this_machine_cannot_bind_is_one_line(cmd: str) -> None:
    # 192.0.2.1 (TEST-NET-1) is never an address of this machine: zenoh refuses to bind it.
    args = [PAPER] if cmd == "vision" else []
    proc = rhtl(cmd, *args, "--zenoh-listen", "tcp/192.0.2.1:7447")
    assert_one_line(proc, 1, "cannot open a zenoh session", "192.0.2.1")


def test_unknown_command_and_no_command() -> None:
    assert rhtl("frobnicate").returncode == 2
    assert rhtl().returncode == 2
    assert rhtl("--help").returncode == 0
