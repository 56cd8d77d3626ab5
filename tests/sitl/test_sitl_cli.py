"""``rhtl sitl`` as a process: bad input is one line and exit status 2, the ready line is
one JSON object, SIGTERM stops it cleanly (exit 0)."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest
from tests_paths import PAPER_MISSION

from sitl.testing import free_tcp_port, start_sitl


def _run(*args: str, timeout: float = 30.0) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "rhtl.cli", "sitl", *args],
        capture_output=True,
        text=True,
        timeout=timeout,
    )


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (["/nonexistent/mission.toml"], "no such file"),
        ([str(PAPER_MISSION), "--mavlink", "tcp:1.2.3.4"], "--mavlink"),
        ([str(PAPER_MISSION), "--speed", "fast"], "--speed"),
        ([str(PAPER_MISSION), "--autopilot", "inav"], "--autopilot"),
        ([str(PAPER_MISSION), "--mavlink-loss-in", "1.5"], "--mavlink-loss-in"),
        ([str(PAPER_MISSION), "--mocap-dropout", "3"], "T0:T1"),
    ],
)
def test_bad_input_is_one_line_and_status_2(args, needle):
    r = _run(*args)
    assert r.returncode == 2, r.stderr
    assert r.stdout == ""
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and needle in lines[0] and "Traceback" not in r.stderr


def test_at_step_trigger_is_refused(tmp_path):
    text = (
        PAPER_MISSION.read_text(encoding="utf-8")
        + '\n[[dynamic]]\nrequest = "assist"\ncells = [[1, 1]]\nappear = { at_step = 3 }\n'
    )
    mission = tmp_path / "at_step.toml"
    mission.write_text(text, encoding="utf-8")
    r = _run(
        str(mission),
        "--no-camera",
        "--gcs",
        "none",
        "--zenoh-listen",
        f"tcp/127.0.0.1:{free_tcp_port()}",
    )
    assert r.returncode == 2
    assert len(r.stderr.strip().splitlines()) == 1 and "at_step" in r.stderr


@pytest.mark.slow
def test_duration_run_prints_one_ready_line_and_exits_0():
    port = free_tcp_port()
    r = _run(
        str(PAPER_MISSION),
        "--speed",
        "max",
        "--duration",
        "5",
        "--no-camera",
        "--gcs",
        "none",
        "--mavlink",
        "udpout:127.0.0.1:9",
        "--zenoh-listen",
        f"tcp/127.0.0.1:{port}",
    )
    assert r.returncode == 0, r.stderr
    lines = r.stdout.strip().splitlines()
    assert len(lines) == 1
    ready = json.loads(lines[0])
    assert ready["event"] == "ready" and ready["speed"] == "max" and ready["autopilot"] == "px4"
    assert ready["zenoh"] == f"tcp/127.0.0.1:{port}" and ready["gcs"] is None


@pytest.mark.slow
def test_sigterm_stops_cleanly():
    with start_sitl(PAPER_MISSION, speed=1.0, gcs=True) as h:
        assert h.ready["gcs"] == f"udpout:127.0.0.1:{h.gcs_port}"
        assert h.alive()
    assert h.process.returncode == 0, h.stderr_text()


def test_busy_zenoh_port_is_status_1():
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        port = s.getsockname()[1]
        r = _run(
            str(PAPER_MISSION),
            "--no-camera",
            "--gcs",
            "none",
            "--zenoh-listen",
            f"tcp/127.0.0.1:{port}",
        )
    assert r.returncode == 1 and r.stdout == ""
    assert len(r.stderr.strip().splitlines()) == 1 and "zenoh" in r.stderr
