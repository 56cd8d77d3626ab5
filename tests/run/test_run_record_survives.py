"""End to end against the bundled SITL: the record of a run survives ``kill -9`` of the
runner (at most a second lost, a summary that does not say ok, a replay of everything
recovered), and a Foxglove WebSocket client receives the live scene while it flies."""

from __future__ import annotations

import contextlib
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from foxglove_ws_client import FoxgloveWsClient, protobuf_decoder

from ground_station import recording as rec
from ground_station.recording_reader import raw_messages, read_recording
from rhtl.processes import free_tcp_port

REPO = Path(__file__).resolve().parents[2]
PAPER = REPO / "missions" / "paper.toml"

pytestmark = [pytest.mark.slow, pytest.mark.timeout(400)]


def _rhtl(*args: str) -> list[str]:
    return [sys.executable, "-m", "rhtl.cli", *args]


def _kill_children(run_dir: Path) -> None:
    """The runner died without stopping its children: stop what is left (their own death
    watch is the reliability issue's)."""
    manifest = run_dir / "processes.json"
    if not manifest.is_file():
        return
    for c in json.loads(manifest.read_text()):
        with contextlib.suppress(ProcessLookupError, PermissionError):
            os.kill(c["pid"], signal.SIGKILL)


def _wait_line(proc: subprocess.Popen, needle: str, timeout_s: float) -> list[str]:
    assert proc.stderr is not None
    seen: list[str] = []
    deadline = time.monotonic() + timeout_s
    for line in proc.stderr:
        seen.append(line)
        if needle in line:
            return seen
        if time.monotonic() > deadline:
            break
    pytest.fail(f"no {needle!r} on stderr (exit {proc.poll()}): {''.join(seen)[-2000:]}")


def _sitl_locator(run_dir: Path) -> str:
    argv = next(
        c["argv"]
        for c in json.loads((run_dir / "processes.json").read_text())
        if c["name"] == "sitl"
    )
    return argv[argv.index("--zenoh-listen") + 1]


def test_kill_9_of_the_runner_loses_at_most_a_second(tmp_path: Path) -> None:
    """Lost = the SITL's mission time when the runner is killed (heard by this test on the
    SITL's own zenoh endpoint) minus the mission time of the last message recovered."""
    from rhtl import keys
    from rhtl.messages import ClockTick
    from rhtl.zenoh_config import open_session

    run_dir = tmp_path / "killed"
    proc = subprocess.Popen(
        _rhtl("run", str(PAPER), "--speed", "1", "--duration-s", "150", "--record", str(run_dir)),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    session = None
    try:
        _wait_line(proc, "step 4 ", 240)
        session = open_session(connect=[_sitl_locator(run_dir)])
        ticks: list[float] = []
        sub = session.declare_subscriber(
            keys.sim_clock(), lambda s: ticks.append(ClockTick.from_bytes(s.payload.to_bytes()).t_s)
        )
        deadline = time.monotonic() + 10
        while len(ticks) < 10:
            assert time.monotonic() < deadline, "no clock ticks from the SITL"
            time.sleep(0.05)
        time.sleep(1.7)  # somewhere between two flushes, not right after a decision
        kill_utc_ns = time.time_ns()
        proc.send_signal(signal.SIGKILL)
        kill_t_s = ticks[-1]
        sub.undeclare()
        proc.wait(30)
    finally:
        if session is not None:
            session.close()
        if proc.poll() is None:
            proc.kill()
        _kill_children(run_dir)
    # the summary written while flying: not ok
    summary = json.loads((run_dir / "summary.json").read_text())
    assert summary["status"] == "running", summary["status"]
    assert summary["decisions"] >= 3
    # the recording: cut short, everything up to its last complete chunk
    back = read_recording(run_dir)
    assert not back.complete
    assert back.mission_text is not None and back.decisions
    last_ns = max(m.log_time for m in raw_messages(back.path))
    assert back.timebase is not None
    lost_s = kill_t_s - back.timebase.t_s(last_ns)
    behind_wall_s = (kill_utc_ns - last_ns) / 1e9  # includes the SITL lagging the wall clock
    print(f"kill -9: {lost_s:.3f} s of flight lost ({behind_wall_s:.3f} s behind the wall clock), "
          f"{back.messages} messages recovered")  # fmt: skip
    assert -0.1 <= lost_s < 1.0, (lost_s, behind_wall_s)
    # replay takes what was recovered, says so, and reproduces every decision in it
    out = subprocess.run(
        _rhtl("replay", str(run_dir), "--plot"), capture_output=True, text=True, timeout=120
    )
    assert out.returncode == 0, out.stderr
    report = json.loads(out.stdout)
    assert report["recovered"]["complete"] is False
    assert report["recovered"]["messages"] == back.messages
    assert report["reproduced"] == report["decisions"] == len(back.decisions)
    assert "cut short" in out.stderr and f"recovered {back.messages} messages" in out.stderr
    assert (run_dir / "replay.png").is_file() and not (run_dir / "trajectory.png").exists()


def test_a_foxglove_client_receives_the_live_scene_while_flying(tmp_path: Path) -> None:
    run_dir = tmp_path / "live"
    port = free_tcp_port()
    proc = subprocess.Popen(
        _rhtl(
            "run", str(PAPER), "--speed", "2", "--duration-s", "25", "--record", str(run_dir),
            "--live", str(port), "--json",
        ),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )  # fmt: skip
    topics = {rec.TF_TOPIC, rec.PLAN_TOPIC, rec.PATH_TOPIC, rec.CAMERA_TOPIC, rec.DECISION_TOPIC}
    client = FoxgloveWsClient(
        "127.0.0.1", port, subprotocol="foxglove.sdk.v1, foxglove.websocket.v1"
    )
    try:
        _wait_line(proc, "flying", 240)
        client.connect()
        client.pump(lambda _: topics <= {c.topic for c in client.channels.values()}, 30)
        by_topic = {c.topic: c for c in client.channels.values()}
        client.subscribe([by_topic[t].id for t in topics])
        got = client.pump(lambda g: {client.channels[c].topic for c, _, _ in g} >= topics, 60)
        now_ns = time.time_ns()
    finally:
        client.close()
        try:
            proc.wait(240)
        finally:
            if proc.poll() is None:
                proc.kill()
                _kill_children(run_dir)
    assert proc.returncode == 0, proc.stderr.read() if proc.stderr else ""
    decoded = {}
    for cid, log_ns, payload in got:
        ch = client.channels[cid]
        assert abs(now_ns - log_ns) < 120 * 10**9  # UTC, not seconds since 1970
        decoded[ch.topic] = (
            json.loads(payload) if ch.encoding == "json" else protobuf_decoder(ch)(payload)
        )
    assert decoded[rec.TF_TOPIC].child_frame_id == "base_link"
    assert decoded[rec.TF_TOPIC].translation.z > 0.5  # in the air
    assert decoded[rec.PLAN_TOPIC].entities[0].id == "plan"
    assert decoded[rec.PATH_TOPIC].entities[0].lines[0].points
    assert decoded[rec.CAMERA_TOPIC].format == "jpeg" and decoded[rec.CAMERA_TOPIC].data
    assert "next_cell" in decoded[rec.DECISION_TOPIC]
    # --json: the summary on stdout is summary.json
    assert proc.stdout is not None
    assert json.loads(proc.stdout.read().strip().splitlines()[-1]) == json.loads(
        (run_dir / "summary.json").read_text()
    )
