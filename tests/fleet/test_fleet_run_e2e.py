"""``rhtl run FLEET.toml --sitl`` end to end: the fleet SITL, a vision process and a flight
interface per vehicle, one fleet planner. Checked from the run's own outputs and the
SITL's rigid bodies: every vehicle ok, no collision, never two in one cell, at least half a
cell between any two over the flight, the fire and the survivor each served once, each
vehicle's photo/upload order kept (the paper's formula on its static visits), and the
recording replays decision for decision."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest
from fleet_oracle import violates_photo_upload

pytestmark = [pytest.mark.slow, pytest.mark.timeout(420)]

MISSIONS = Path(__file__).resolve().parents[2] / "missions"


@pytest.mark.parametrize("n", [2, 4])
def test_fleet_flies_the_paper_mission_on_the_sitl(tmp_path, n):
    run_dir = tmp_path / "run"
    r = subprocess.run(
        [sys.executable, "-m", "rhtl.cli", "run", str(MISSIONS / f"paper_fleet{n}.toml"),
         "--sitl", "--speed", "3", "--duration-s", "60", "--record", str(run_dir)],
        capture_output=True, text=True, timeout=400,
    )  # fmt: skip
    assert r.returncode == 0, r.stderr[-3000:]
    summary = json.loads((run_dir / "summary.json").read_text())
    assert summary["status"] == "ok" and summary["violations"] == [], summary
    assert summary["min_distance_m"] >= 0.3  # half a 0.6 m cell, from motion capture
    assert summary["sitl_min_distance_m"] >= 0.3  # and from the SITL's rigid bodies
    served = summary["served_by"]
    assert sorted(served) == ["assist@9,2", "extinguish@9,4"]
    assert all(len(who) == 1 for who in served.values())
    for v in summary["vehicles"]:
        own = json.loads((run_dir / v / "summary.json").read_text())
        assert own["status"] == "ok" and own["cells_visited"] >= 10
        word = [s["request"] for s in own["served"] if s["request"] in ("photo", "upload")]
        assert word and violates_photo_upload(word, "photo", "upload") is None, (v, word)
        assert (run_dir / v / "decisions.jsonl").stat().st_size > 0
    assert (run_dir / "trajectory.png").stat().st_size > 0
    # one MCAP with every vehicle, and rhtl replay reproduces every decision of each
    from ground_station.recording_reader import raw_messages

    topics = {m.topic for m in raw_messages(run_dir / "run.mcap")}
    assert {f"rhtl/{v}/mocap/pose" for v in summary["vehicles"]} <= topics
    rep = subprocess.run(
        [sys.executable, "-m", "rhtl.cli", "replay", str(run_dir)],
        capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert rep.returncode == 0, rep.stderr
    doc = json.loads(rep.stdout)
    assert doc["ok"] and set(doc["by_vehicle"]) == set(summary["vehicles"])
    assert sum(doc["by_vehicle"].values()) == sum(
        json.loads((run_dir / v / "summary.json").read_text())["decisions"]
        for v in summary["vehicles"]
    )
