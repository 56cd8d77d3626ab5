"""Faults of whole runs (slow lane): `rhtl run` on the SITL with one child killed -9 in
flight, the camera dropping every frame, and the runner itself killed -9 against an
external SITL. Expected: a dead child is named, the vehicle lands, exit 1 with
``status: failed``/``end: child_exited`` in summary.json; no frames -> the planner has no
observation, the vehicle lands, exit 4; a killed runner leaves the autopilot to its own
offboard-loss failsafe, which lands it (the record of that run is issue 15b's)."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
PAPER = REPO / "missions" / "paper.toml"
pytestmark = [pytest.mark.slow, pytest.mark.timeout(240)]


def _rhtl(*args: str) -> list[str]:
    return [sys.executable, "-m", "rhtl.cli", *args]


def _start(run_dir: Path, *extra: str) -> subprocess.Popen[str]:
    return subprocess.Popen(
        _rhtl("run", str(PAPER), "--speed", "3", "--duration-s", "120", "--record",
              str(run_dir), "--no-plot", *extra),
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip


def _wait_step(proc: subprocess.Popen[str], step: int = 2) -> None:
    assert proc.stderr is not None
    for line in proc.stderr:  # the console's " step N " (older: padded to 4)
        if f" step {step} " in line or f" step {step:4d} " in line:
            return
    pytest.fail(f"rhtl run ended before flying: {proc.wait()}")


def _pid(run_dir: Path, name: str) -> int:
    manifest = json.loads((run_dir / "processes.json").read_text())
    return next(int(c["pid"]) for c in manifest if c["name"] == name)


@pytest.mark.parametrize("child", ["vision", "sitl", "onboard"])
def test_a_child_killed_in_flight_is_named_and_the_run_fails(tmp_path: Path, child: str) -> None:
    run_dir = tmp_path / child
    proc = _start(run_dir)
    try:
        _wait_step(proc)
        t_kill = time.monotonic()
        os.kill(_pid(run_dir, child), signal.SIGKILL)
        _, err = proc.communicate(timeout=90)
        ended_s = time.monotonic() - t_kill
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 1, err[-2000:]
    s = json.loads((run_dir / "summary.json").read_text())
    assert s["status"] == "failed" and s["end"] == "child_exited", s["reason"]
    assert s["reason"].startswith(f"{child} exited unexpectedly"), s["reason"]
    kinds = [f["kind"] for f in s["failsafes"]]
    assert "child_exited" in kinds
    if child == "vision":  # the autopilot is still there: a clean landing
        assert "land_failed" not in kinds
    assert ended_s < 60.0  # not after a 10 s clock stall and a 30 s move timeout


def test_camera_dropping_every_frame_lands_without_observations(tmp_path: Path) -> None:
    run_dir = tmp_path / "camera"
    proc = _start(run_dir, "--startup-timeout-s", "60")
    try:
        _wait_step(proc, 1)
        sitl_argv = next(
            c["argv"] for c in json.loads((run_dir / "processes.json").read_text())
            if c["name"] == "sitl"
        )  # fmt: skip
        listen = sitl_argv[sitl_argv.index("--zenoh-listen") + 1]
        from rhtl import keys
        from rhtl.zenoh_config import open_session

        sess = open_session(connect=[listen])
        try:
            replies = sess.get(
                keys.sim_control(),
                payload=json.dumps({"op": "faults", "set": {"camera_drop_rate": 1.0}}).encode(),
                timeout=5.0,
            )
            assert any(r.ok is not None for r in replies)
        finally:
            sess.close()
        _, err = proc.communicate(timeout=90)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 4, err[-2000:]
    s = json.loads((run_dir / "summary.json").read_text())
    assert s["status"] == "aborted" and "no vision observation" in s["reason"], s
    assert s["violations"] == []


def test_the_runner_killed_in_flight_leaves_the_vehicle_to_land(tmp_path: Path) -> None:
    """kill -9 of `rhtl run` flying an external autopilot (the SITL standing in for a real
    PX4 with the lab parameter set): no setpoints any more, the autopilot's offboard-loss
    failsafe lands the vehicle. Whether the record survives is issue 15b's."""
    from rhtl.processes import free_tcp_port
    from sitl.testing import start_sitl

    lab = str(REPO / "onboard" / "params" / "px4_mocap.params")
    sitl = start_sitl(PAPER, speed=1.0, camera=True, extra_args=["--params", lab], timeout_s=30)
    try:
        proc = subprocess.Popen(
            _rhtl("run", str(PAPER), "--autopilot", sitl.mavlink_client_url, "--mocap", "zenoh",
                  "--zenoh-listen", f"tcp/127.0.0.1:{free_tcp_port()}", "--zenoh-connect",
                  sitl.zenoh_endpoint, "--duration-s", "60", "--record", str(tmp_path / "r"),
                  "--no-plot"),
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        )  # fmt: skip
        try:
            _wait_step(proc, 1)
            assert sitl.truth()["armed"] and not sitl.truth()["on_ground"]
            proc.kill()
            proc.wait(10)
        finally:
            if proc.poll() is None:
                proc.kill()
        deadline = time.monotonic() + 40.0
        truth = sitl.truth()
        while time.monotonic() < deadline and not truth["on_ground"]:
            time.sleep(0.5)
            truth = sitl.truth()
        assert truth["on_ground"], truth
        assert truth["pos_enu_m"][2] < 0.1
    finally:
        sitl.stop()
