"""A fleet run loses one vehicle's ``rhtl onboard`` process mid-flight (``kill -9``): that
vehicle's status is "failed" with the reason, the other vehicle flies its mission on and
lands, the fleet's summary is not "ok" and names the lost vehicle, and nobody collides.

The kill is timed from the outside, as an operator would see it: the SITL's motion capture
of the victim (a zenoh session of this test connected to the SITL's endpoint, read from
the run's ``processes.json``) shows it airborne and one cell away from its start."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from rhtl import keys
from rhtl.fleet import load_fleet
from rhtl.messages import MocapPose

pytestmark = [pytest.mark.slow, pytest.mark.timeout(400)]

FLEET2 = Path(__file__).resolve().parents[2] / "missions" / "paper_fleet2.toml"


def _wait_for(predicate, timeout_s: float, what: str, proc: subprocess.Popen) -> None:
    deadline = time.monotonic() + timeout_s
    while not predicate():
        if proc.poll() is not None:
            raise AssertionError(f"rhtl run exited ({proc.returncode}) before {what}")
        if time.monotonic() > deadline:
            raise AssertionError(f"no {what} within {timeout_s:.0f} s")
        time.sleep(0.1)  # polling a condition, not waiting blindly


def _fleet_run(run_dir: Path, duration_s: float) -> subprocess.Popen[str]:
    return subprocess.Popen(
        [sys.executable, "-m", "rhtl.cli", "run", str(FLEET2), "--sitl", "--speed", "2",
         "--duration-s", str(duration_s), "--record", str(run_dir)],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip


def _children(run_dir: Path) -> dict[str, dict]:
    path = run_dir / "processes.json"
    if not path.exists():
        return {}
    try:
        return {c["name"]: c for c in json.loads(path.read_text())}
    except json.JSONDecodeError:  # being written
        return {}


def test_kill_9_of_one_onboard_child_fails_that_vehicle_only(tmp_path):
    import zenoh

    from rhtl.zenoh_config import make_config

    fleet = load_fleet(FLEET2)
    victim, other = fleet.vehicles[1], fleet.vehicles[0]
    grid = fleet.shared.grid
    run_dir = tmp_path / "run"
    proc = _fleet_run(run_dir, duration_s=40)
    session = None
    try:
        _wait_for(
            lambda: f"onboard-{victim.name}" in _children(run_dir), 180, "onboard children", proc
        )
        sitl_argv = _children(run_dir)["sitl"]["argv"]
        endpoint = sitl_argv[sitl_argv.index("--zenoh-listen") + 1]
        session = zenoh.open(make_config(listen=[], connect=[endpoint]))
        latest: list[MocapPose] = []
        moved = threading.Event()

        def on_pose(sample) -> None:
            p = MocapPose.from_bytes(sample.payload.to_bytes())
            latest[:] = [p]
            cell = grid.cell_at_enu_m(p.pos_enu_m[0], p.pos_enu_m[1])
            if p.pos_enu_m[2] > 0.8 and cell is not None and cell != victim.vehicle.start:
                moved.set()

        sub = session.declare_subscriber(keys.mocap_pose(victim.name), on_pose)
        _wait_for(moved.is_set, 180, f"{victim.name} airborne and one cell out", proc)
        pid = _children(run_dir)[f"onboard-{victim.name}"]["pid"]
        os.kill(pid, signal.SIGKILL)
        _out, err = proc.communicate(timeout=300)
        sub.undeclare()
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        if session is not None:
            session.close()
    assert proc.returncode == 1, err[-2000:]  # a part failed, as for one vehicle
    summary = json.loads((run_dir / "summary.json").read_text())
    assert summary["status"] != "ok", summary
    lost = summary["vehicles"][victim.name]
    assert lost["status"] == "failed", lost
    assert "onboard" in lost["reason"] and "lost" in lost["reason"], lost
    assert victim.name in summary["reason"], summary["reason"]
    flown = summary["vehicles"][other.name]
    assert flown["status"] == "ok", flown  # flew its mission and landed (the runner waits)
    assert flown["cells_visited"] >= 5
    assert summary["violations"] == [], summary["violations"]
    # the victim's autopilot lost its offboard setpoints: it came down on its own
    assert latest and latest[0].pos_enu_m[2] < 0.3, latest


def test_sigterm_lands_every_vehicle_and_the_summary_says_interrupted(tmp_path):
    """Before the issue-13 review a fleet run had no SIGTERM handler (the process died where
    it stood, no summary) and on Ctrl-C closed its flight clients without landing anyone;
    while flying it wrote no summary at all. Judged from the SITL's motion capture."""
    import zenoh

    from rhtl.zenoh_config import make_config

    fleet = load_fleet(FLEET2)
    grid = fleet.shared.grid
    run_dir = tmp_path / "run"
    proc = _fleet_run(run_dir, duration_s=60)
    session = None
    latest: dict[str, MocapPose] = {}
    out_of_start = {v.name: threading.Event() for v in fleet.vehicles}
    try:
        _wait_for(lambda: "onboard-bravo" in _children(run_dir), 180, "onboard children", proc)
        sitl_argv = _children(run_dir)["sitl"]["argv"]
        endpoint = sitl_argv[sitl_argv.index("--zenoh-listen") + 1]
        session = zenoh.open(make_config(listen=[], connect=[endpoint]))
        subs = []
        for v in fleet.vehicles:

            def on_pose(sample, v=v) -> None:
                p = MocapPose.from_bytes(sample.payload.to_bytes())
                latest[v.name] = p
                cell = grid.cell_at_enu_m(p.pos_enu_m[0], p.pos_enu_m[1])
                if p.pos_enu_m[2] > 0.8 and cell is not None and cell != v.vehicle.start:
                    out_of_start[v.name].set()

            subs.append(session.declare_subscriber(keys.mocap_pose(v.name), on_pose))
        _wait_for(
            lambda: all(e.is_set() for e in out_of_start.values()), 180, "both airborne", proc
        )
        running = json.loads((run_dir / "summary.json").read_text())
        assert running["status"] == "running" and running["violations"] is None, running
        proc.send_signal(signal.SIGTERM)
        _out, err = proc.communicate(timeout=200)
        heights = {v: p.pos_enu_m[2] for v, p in latest.items()}
        for s in subs:
            s.undeclare()
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        if session is not None:
            session.close()
    assert proc.returncode == 130, err[-2000:]
    summary = json.loads((run_dir / "summary.json").read_text())
    assert summary["status"] == "interrupted", summary
    assert "every vehicle was landed" in summary["reason"], summary["reason"]
    assert all(z < 0.3 for z in heights.values()), heights  # both on the floor, per mocap
    assert summary["violations"] == [], summary["violations"]
