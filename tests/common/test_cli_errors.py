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


def rhtl(
    *args: str, timeout_s: float = 60.0, stdin: object = None, limited: bool = False
) -> subprocess.CompletedProcess[str]:
    """``rhtl ARGS`` as a process; ``limited``: under :data:`ADDRESS_SPACE_LIMIT`."""
    return subprocess.run(
        [sys.executable, "-m", "rhtl.cli", *args],
        capture_output=True,
        text=True,
        timeout=timeout_s,
        cwd=ROOT,
        stdin=stdin,
        preexec_fn=_limited if limited else None,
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


# --------------------------------------------------------------------------- files at the door
# Every command that takes a mission reads it through the one bounded reader
# (rhtl.mission_file). Issue 13 found /dev/zero read until memory ran out and nested arrays
# raising RecursionError; after the fleet loader arrived, `rhtl run` read the file with its
# own Path.read_text and grew to 7.6 GB on /dev/zero while the library test of
# load_mission still passed. So the oracle here is each command's process, under an address
# space limit so that a regression fails instead of eating the machine.

MISSION_COMMANDS = {
    "run": ("run", "{m}", "--record", "{tmp}/run"),
    "run --sitl": ("run", "{m}", "--sitl", "--record", "{tmp}/run"),
    "plan": ("plan", "{m}", "--steps", "1"),
    "sitl": ("sitl", "{m}", "--speed", "max"),
    "fly": ("fly", "{m}", "--path", "3,1;3,2", "--sitl"),
    "onboard": ("onboard", "{m}", "--autopilot", "udpout://127.0.0.1:9"),
    "vision": ("vision", "{m}", "--zenoh-connect", "tcp/127.0.0.1:9"),
    "vision calibrate": ("vision", "calibrate", "{m}", "--frames", "{tmp}"),
}
SINGLE_VEHICLE_COMMANDS = {"fly", "vision calibrate"}
PAPER_TEXT = Path(PAPER).read_text()
FLEET2_TEXT = (ROOT / "missions" / "paper_fleet2.toml").read_text()
BAD_FILES = {
    "dev_zero": (None, "larger than 1048576 bytes"),
    "nested_5000": ("x = " + "[" * 5000 + "]" * 5000 + "\n", "nested more than 8 levels"),
    "nested_in_a_key": (
        PAPER_TEXT.replace("start = [3, 1]", "start = " + "[" * 12 + "3" + "]" * 12),
        "vehicle.start[0][0]",
    ),
    "grid_2000": (PAPER_TEXT.replace("size = [11, 12]", "size = [2000, 2000]"), "too large"),
    "colors_file_dev_zero": ('colors = "/dev/zero"\n' + PAPER_TEXT, "colors: /dev/zero: larger"),
    # an outside tester: these passed the door and failed after children had started
    # (RTL_RETURN_ALT out of range, ZeroDivisionError in the SITL, fx = inf)
    "altitude_1e308": (
        PAPER_TEXT.replace("altitude_m = 1.2", "altitude_m = 1e308"),
        "[vehicle].altitude_m: expected a number within 100",
    ),
    "origin_1e308": (
        PAPER_TEXT.replace("origin_enu_m = [0.0, 0.0]", "origin_enu_m = [1e308, -1e308]"),
        "[grid].origin_enu_m[0]",
    ),
    "cell_1e300": (PAPER_TEXT.replace("cell_m = 0.6", "cell_m = 1e300"), "[grid].cell_m"),
    "fleet_window_41": (
        FLEET2_TEXT.replace("sensing = [5, 5]", "sensing = [41, 41]", 1),
        "'alpha'.sensing: [41, 41]: at most 15",
    ),
    "colour_clash": (
        PAPER_TEXT + '\n[colors]\nphoto = "#102030"\nupload = "#102030"\n',
        "same colour as 'photo'",
    ),
}
ADDRESS_SPACE_LIMIT = 4 << 30  # the old /dev/zero read passed this within seconds


def _limited() -> None:
    import resource

    resource.setrlimit(resource.RLIMIT_AS, (ADDRESS_SPACE_LIMIT, ADDRESS_SPACE_LIMIT))


def rhtl_limited(*args: str, stdin: object = None) -> subprocess.CompletedProcess[str]:
    return rhtl(*args, stdin=stdin, limited=True)


@pytest.mark.skipif(not Path("/dev/zero").exists(), reason="needs /dev/zero")
@pytest.mark.parametrize("bad", sorted(BAD_FILES))
@pytest.mark.parametrize("command", sorted(MISSION_COMMANDS))
def test_every_mission_command_refuses_bad_files_at_the_door(
    command: str, bad: str, tmp_path: Path
) -> None:
    text, needle = BAD_FILES[bad]
    if text is None:
        mission = "/dev/zero"
    else:
        mission = str(tmp_path / f"{bad}.toml")
        Path(mission).write_text(text)
    args = [a.format(m=mission, tmp=tmp_path) for a in MISSION_COMMANDS[command]]
    if bad.startswith("fleet_") and command in SINGLE_VEHICLE_COMMANDS:
        needle = "vehicles: unknown key"  # these take one vehicle's mission only
    proc = rhtl_limited(*args)
    assert_one_line(proc, 2, needle)
    assert not (tmp_path / "run").exists()  # nothing was started or recorded


def test_a_parameter_file_that_never_ends_is_refused() -> None:
    proc = rhtl_limited("sitl", PAPER, "--params", "/dev/zero")
    assert_one_line(proc, 2, "--params /dev/zero", "larger than")


def test_formulas_on_stdin_are_read_a_bounded_line_at_a_time(tmp_path: Path) -> None:
    """A line beyond the limit is one error line in its place; the next lines translate."""
    src = tmp_path / "formulas.txt"
    with open(src, "wb") as f:
        f.write(b"\0" * 300_000 + b"\n[]<> a\n")
    with open(src) as stdin:
        proc = rhtl_limited("automaton", "-", "--format", "json", stdin=stdin)
    assert proc.returncode == 1, proc.stderr
    first, second = proc.stdout.splitlines()
    assert "line longer than 65536 characters" in first
    assert '"kind": "buchi"' in second


@pytest.mark.parametrize("command", ["run", "plan"])
def test_a_formula_that_does_not_parse_names_its_key(command: str, tmp_path: Path) -> None:
    bad = tmp_path / "bad_formula.toml"
    bad.write_text(PAPER_TEXT.replace('global = "[]<> photo', 'global = "[]<> photo && ((', 1))
    extra = ["--record", str(tmp_path / "run")] if command == "run" else ["--steps", "3"]
    proc = rhtl_limited(command, str(bad), *extra)
    assert_one_line(proc, 2, "[spec].global: column")
    assert not (tmp_path / "run").exists()


def test_fly_refuses_a_path_into_a_cell_unsafe_from_the_start() -> None:
    """`rhtl fly` judges no violations afterwards, so it must not fly into one (an outside
    review flew [3, 7] of the paper mission and got status ok)."""
    proc = rhtl_limited("fly", PAPER, "--path", "3,6;3,7", "--sitl")
    assert_one_line(proc, 2, "--path item 2 [3, 7]", "'unsafe' from the start")
