"""Generated scenarios flown by ``rhtl run --sitl`` (vision in the loop), checked against
``rhtl plan``'s grid world decision by decision, then replayed.

The issue's scenario (the paper mission with ``extinguish`` on the return path and
``assist`` behind it, out of sight until the vehicle stands on the fire) aborted here in
both modes; it must now run on, serve both, and report both in ``summary.json``. A random
``hidden`` variant runs in each mode, and a ``walled`` one in adaptive mode, whose
deferral must reach ``summary.json`` with its reason. The SITL clears a served request
on entry while the grid world still shows it at the decision: the decisions must be the
same all the same (the planner, not the runner, owns "serviced means gone").
"""

from __future__ import annotations

import json
import os
import random
import subprocess
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "planner"))
from scenarios import PRIORITY, random_world, scenario
from test_scenarios import fly, issue_mission

SPEED = os.environ.get("RHTL_E2E_SPEED", "3")  # see test_run_e2e.py
STEP_S = 1.8  # simulated seconds per cell, with margin (bench_flight: 1.70 s mean)
TAKEOFF_S = 8.0

pytestmark = [pytest.mark.slow, pytest.mark.timeout(300)]


def _rhtl(*args: str, timeout: float) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "rhtl.cli", *args], capture_output=True, text=True, timeout=timeout
    )


def _flight_scenario(family: str, heuristic: str, seed: int):
    """The first ``family`` scenario of a small world whose requests come into play in the
    first steps (so the flight stays short)."""
    rng = random.Random(seed)
    for _ in range(400):
        world = random_world(rng, heuristic, steps=60)
        if world is None or max(world.mission.grid.size) > 12:
            continue
        if world.mission.vehicle.sensing not in ((3, 3), (5, 5)):
            continue
        scn = scenario(family, world, heuristic, rng, flight=True)
        if scn is None:
            continue
        if family == "walled" or _first_step(scn) <= 14:
            return scn
    raise AssertionError(f"no {family} scenario found for seed {seed}")


def _first_step(scn) -> int:
    """The first step of the undisturbed path on a cell holding one of the requests."""
    return min(
        (scn.world.path.index(c) for _, c in scn.requests if c in scn.world.path), default=99
    )


def _fly(tmp_path: Path, text: str, heuristic: str, duration_s: float) -> tuple[dict, list, Path]:
    mission = tmp_path / "mission.toml"
    mission.write_text(text)
    run_dir = tmp_path / "run"
    proc = _rhtl(
        "run",
        str(mission),
        "--sitl",
        "--speed",
        SPEED,
        "--duration-s",
        str(duration_s),
        "--heuristic",
        heuristic,
        "--record",
        str(run_dir),
        "--no-plot",
        "--seed",
        "1",
        timeout=240,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    summary = json.loads((run_dir / "summary.json").read_text())
    from ground_station.recording_reader import read_recording

    return summary, read_recording(run_dir).decisions, run_dir


def _same_as_plan(mission, heuristic: str, decisions: list) -> None:
    """Every flown decision is the grid world's (cell, next cell, target, served, deferred)."""
    plan = fly(mission, heuristic, steps=len(decisions)).decisions
    for flown, planned in zip(decisions, plan, strict=True):
        assert flown["input_cell"] == list(planned.cell), (flown, planned)
        assert flown["next_cell"] == list(planned.next_cell), (flown, planned)
        assert flown["target_cell"] == list(planned.target_cell), (flown, planned)
        assert flown["serviced"] == list(planned.serviced), (flown, planned)
        assert flown["deferred"] == [x.to_json() for x in planned.deferred], (flown, planned)


def _replays(run_dir: Path) -> None:
    proc = _rhtl("replay", str(run_dir), timeout=120)
    assert proc.returncode == 0, proc.stderr
    report = json.loads(proc.stdout)
    assert report["ok"] and report["reproduced"] == report["decisions"] > 10


@pytest.mark.parametrize("heuristic", ["adaptive", "manhattan"])
def test_issue_scenario_flies_on(tmp_path: Path, heuristic: str) -> None:
    m = issue_mission()
    text = (Path(__file__).resolve().parents[2] / "missions" / "paper.toml").read_text()
    text = text.replace("cells = [[9, 4]]", "cells = [[8, 4]]").replace(
        "cells = [[9, 2]]", "cells = [[8, 2]]"
    )
    summary, decisions, run_dir = _fly(tmp_path, text, heuristic, duration_s=50)
    assert summary["status"] == "ok", summary["reason"]
    assert summary["violations"] == [] and summary["deferred"] == []
    served = [(s["request"], s["cell"]) for s in summary["served"]]
    assert served[:4] == [
        ("photo", [3, 1]),
        ("upload", [9, 7]),
        ("extinguish", [8, 4]),  # served on arrival, before assist was in sight
        ("assist", [8, 2]),
    ], served
    _same_as_plan(m, heuristic, decisions)
    _replays(run_dir)


@pytest.mark.parametrize(("heuristic", "seed"), [("adaptive", 11), ("manhattan", 12)])
def test_hidden_request_variant(tmp_path: Path, heuristic: str, seed: int) -> None:
    scn = _flight_scenario("hidden", heuristic, seed)
    summary, decisions, run_dir = _fly(
        tmp_path, scn.text, heuristic, duration_s=TAKEOFF_S + STEP_S * (_first_step(scn) + 10)
    )
    assert summary["status"] == "ok", summary["reason"]
    assert summary["violations"] == []
    dynamic = [s["request"] for s in summary["served"] if s["request"] in PRIORITY]
    assert dynamic == ["extinguish", "assist"], (dynamic, scn.text)
    _same_as_plan(scn.mission, heuristic, decisions)
    _replays(run_dir)


def test_walled_in_request_is_deferred_in_flight(tmp_path: Path) -> None:
    scn = _flight_scenario("walled", "adaptive", 21)
    plan = fly(scn.mission, "adaptive", steps=60)
    k = next((i for i, d in enumerate(plan.decisions) if d.deferred), None)
    assert k is not None, scn.text
    summary, decisions, run_dir = _fly(
        tmp_path, scn.text, "adaptive", duration_s=TAKEOFF_S + STEP_S * (k + 6)
    )
    assert summary["status"] == "ok", summary["reason"]
    assert summary["violations"] == []
    ((request, cell),) = scn.requests
    (entry,) = summary["deferred"]
    assert entry["request"] == request and entry["cell"] == list(cell)
    assert entry["why"].startswith("walled in") and entry["decisions"] >= 1
    assert entry["served_after"] is False
    _same_as_plan(scn.mission, "adaptive", decisions)
    _replays(run_dir)
