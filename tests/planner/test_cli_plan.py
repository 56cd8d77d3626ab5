"""`rhtl plan`: JSON Lines output and exit statuses 0 / 2 / 3 / 4."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from ground_station import cli_plan

MISSIONS = Path(__file__).resolve().parents[2] / "missions"


def _run(capsys, *argv):
    try:
        code = cli_plan.main([str(a) for a in argv])
    except SystemExit as exc:  # argparse's one-line usage error (bounded option types)
        code = int(exc.code or 0)
    out, err = capsys.readouterr()
    return code, [json.loads(line) for line in out.splitlines()], err


def test_paper_mission_json_lines(capsys, tmp_path):
    png = tmp_path / "paper.png"
    code, lines, err = _run(
        capsys, MISSIONS / "paper.toml", "--steps", 30, "--heuristic", "manhattan", "--plot", png
    )
    assert code == 0, err
    steps, status = lines[:-1], lines[-1]
    assert len(steps) == 30 and [s["step"] for s in steps] == list(range(30))
    assert steps[0] == {**steps[0], "cell": [3, 1], "serviced": ["photo"], "target": [5, 10]}
    assert set(steps[0]) == {"step", "cell", "serviced", "target", "d_star", "deferred", "plan_ms"}
    assert all(s["deferred"] == [] for s in steps)
    assert isinstance(steps[0]["d_star"], float) and steps[0]["plan_ms"] >= 0
    serviced = [r for s in steps for r in s["serviced"]]
    assert serviced[:4] == ["photo", "upload", "assist", "extinguish"]
    assert status == {
        "status": "ok",
        "reason": "",
        "steps": 30,
        "seed": 0,
        "served": len(serviced),
        "deferred": 0,
    }
    assert png.stat().st_size > 10_000 and png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_u_trap_stuck_in_paper_mode_and_solved_in_adaptive_mode(capsys):
    code, lines, _ = _run(
        capsys, MISSIONS / "u_trap.toml", "--steps", 200, "--heuristic", "manhattan"
    )
    assert code == 4 and lines[-1]["status"] == "stuck" and "no progress" in lines[-1]["reason"]
    assert not any("goal" in s["serviced"] for s in lines[:-1])
    code, lines, _ = _run(capsys, MISSIONS / "u_trap.toml", "--steps", 200)
    assert code == 0 and lines[-1]["status"] == "ok"
    serviced = [r for s in lines[:-1] for r in s["serviced"]]
    assert serviced.count("goal") >= 2 and serviced.count("home") >= 3


def test_unsatisfiable_exit_3(capsys):
    code, lines, err = _run(capsys, MISSIONS / "unsatisfiable.toml", "--steps", 5)
    assert code == 3 and lines == [{**lines[0], "status": "unsatisfiable", "steps": 0}]
    assert "survey" in err and len(err.strip().splitlines()) == 1


WALLED = (
    "[grid]\nsize = [9, 9]\n[static]\na = [[0, 0]]\nb = [[8, 8]]\n[vehicle]\nstart = [0, 0]\n"
    'sensing = [5, 5]\n[spec]\nglobal = "[]<> a && []<> b"\navoid = ["unsafe"]\n'
    'service = { assist = 0 }\n[colors]\na = "#101010"\nb = "#202020"\n'
    '[[dynamic]]\nrequest = "assist"\ncells = [[2, 4]]\n'
    '[[dynamic]]\nrequest = "unsafe"\ncells = [[1, 4], [3, 4], [2, 3], [2, 5]]\n'
)


def test_walled_in_request_aborts_in_paper_mode_naming_it(capsys, tmp_path):
    # a survivor walled in by unsafe cells: once in sight, Alg. 2 demands <> assist,
    # no local plan exists (Alg. 3 line 22) and the paper's run stops, saying why
    p = tmp_path / "walled.toml"
    p.write_text(WALLED)
    code, lines, _ = _run(capsys, p, "--steps", 60, "--heuristic", "manhattan")
    assert code == 4
    status = lines[-1]
    assert status["status"] == "aborted" and "no feasible local plan at cell" in status["reason"]
    # seen from [0, 2] (window x 0..2, y 0..4): the two unsafe cells in sight close it off
    assert lines[-2]["cell"] == [0, 2]
    assert (
        "'assist' at [2, 4] is walled in: no path inside the sensing window reaches it "
        "(closed off by unsafe at [1, 4], [2, 3])"
    ) in status["reason"]
    assert lines[-2]["d_star"] is None and status["steps"] == len(lines) - 1


def test_walled_in_request_is_deferred_in_adaptive_mode(capsys, tmp_path):
    p = tmp_path / "walled.toml"
    p.write_text(WALLED)
    code, lines, _ = _run(capsys, p, "--steps", 60)
    assert code == 0 and lines[-1]["status"] == "ok" and lines[-1]["deferred"] == 1
    steps = lines[:-1]
    deferring = [s for s in steps if s["deferred"]]
    assert deferring, "the walled-in survivor was never deferred"
    for s in deferring:
        assert s["d_star"] is not None
        (d,) = s["deferred"]
        assert d["request"] == "assist" and d["cell"] == [2, 4]
        assert d["why"].startswith("walled in")
    # deferred exactly while it is in sight
    in_sight = [s for s in steps if abs(s["cell"][0] - 2) <= 2 and abs(s["cell"][1] - 4) <= 2]
    assert [s["step"] for s in in_sight] == [s["step"] for s in deferring]
    served = [r for s in steps for r in s["serviced"]]
    assert served.count("a") >= 2 and served.count("b") >= 2  # the mission goes on


@pytest.mark.parametrize(
    ("argv", "needle"),
    [
        (["missing.toml", "--steps", "3"], "no such file"),
        ([str(MISSIONS / "paper.toml"), "--steps", "0"], "--steps"),
        ([str(MISSIONS / "timed.toml"), "--steps", "3"], "at_s"),
        ([str(MISSIONS / "paper.toml"), "--steps", "3", "--step-s", "-1"], "--step-s"),
    ],
)
def test_bad_input_exit_2(capsys, argv, needle):
    code, lines, err = _run(capsys, *argv)
    assert code == 2 and lines == [] and needle in err and len(err.strip().splitlines()) == 1


def test_bad_formula_exit_2(capsys, tmp_path):
    p = tmp_path / "f.toml"
    p.write_text(
        (MISSIONS / "paper.toml")
        .read_text()
        .replace('global = "[]<> photo', 'global = "[]<> (photo')
    )
    code, _, err = _run(capsys, p, "--steps", 3)
    assert code == 2 and "[spec].global" in err and len(err.strip().splitlines()) == 1


def test_timed_mission_with_step_duration(capsys):
    code, lines, _ = _run(capsys, MISSIONS / "timed.toml", "--steps", 80, "--step-s", "1.0")
    assert code == 0
    serviced = [r for s in lines[:-1] for r in s["serviced"]]
    assert "extinguish" in serviced


def test_console_script_end_to_end():
    """The installed `rhtl plan` entry point, as a user runs it."""
    proc = subprocess.run(
        [sys.executable, "-m", "rhtl.cli", "plan", str(MISSIONS / "paper.toml"), "--steps", "5"],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert proc.returncode == 0, proc.stderr
    lines = [json.loads(x) for x in proc.stdout.splitlines()]
    assert len(lines) == 6 and lines[-1]["status"] == "ok"
    bad = subprocess.run(
        [sys.executable, "-m", "rhtl.cli", "plan", str(MISSIONS / "paper.toml")],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert bad.returncode == 2 and "--steps" in bad.stderr


def test_static_cell_trap_stuck_in_paper_mode_and_solved_in_adaptive_mode(capsys):
    code, lines, _ = _run(
        capsys, MISSIONS / "static_trap.toml", "--steps", 150, "--heuristic", "manhattan"
    )
    assert code == 4 and lines[-1]["status"] == "stuck"
    assert not any("upload" in s["serviced"] for s in lines[:-1])
    code, lines, _ = _run(capsys, MISSIONS / "static_trap.toml", "--steps", 150)
    assert code == 0
    visits = [(s["cell"], r) for s in lines[:-1] for r in s["serviced"]]
    assert visits.count(([8, 1], "upload")) >= 5 and ([1, 4], "charge") not in visits
