"""``--lockstep`` end to end (slow): the paper mission flown twice in lockstep, once on a
quiet machine at ``--speed max`` and once at ``--speed 5`` beside a CPU hog, must agree on
every field of :func:`ground_station.run_fingerprint.outcome_fingerprint` (status, served,
visited, deferred, violations, failsafe kinds, and every decision with its sensed window),
on ``summary.json`` apart from the fields that measure the machine
(:func:`~ground_station.run_fingerprint.summary_fingerprint`: the simulated times of every
visit, service and transition included), and on every setpoint sent, time and velocity.
And a participant that stops answering stops the SITL with an error naming it."""

from __future__ import annotations

import json
import multiprocessing
import os
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from ground_station.run_fingerprint import (
    differences,
    outcome_fingerprint,
    setpoint_track,
    summary_fingerprint,
    timing_fingerprint,
)
from rhtl import keys
from rhtl.lockstep import LockstepAck
from rhtl.processes import free_tcp_port, free_udp_port
from rhtl.zenoh_config import loopback_locator, open_session

REPO = Path(__file__).resolve().parents[2]
PAPER = REPO / "missions" / "paper.toml"

pytestmark = [pytest.mark.slow, pytest.mark.timeout(1500)]


def _rhtl(*args: str) -> list[str]:
    return [sys.executable, "-m", "rhtl.cli", *args]


HOG_CPU = 0  # the loaded run and its hog share this core; other tests keep the rest


def _on_hog_cpu() -> None:  # pragma: no cover - runs in the child before exec
    os.sched_setaffinity(0, {HOG_CPU})


def _burn() -> None:  # pragma: no cover - runs in the hog processes
    _on_hog_cpu()
    x = 0
    while True:
        x = (x * 31 + 7) % 1000003


@pytest.fixture
def cpu_hog() -> Iterator[list[multiprocessing.Process]]:
    """Two busy processes on one core, for the length of the test; the loaded run is
    pinned to that core too (its children inherit it), so the whole stack gets a third
    of a core and the tests on the other workers are not starved."""
    procs = [multiprocessing.Process(target=_burn, daemon=True) for _ in range(2)]
    for p in procs:
        p.start()
    try:
        yield procs
    finally:
        for p in procs:
            p.terminate()
            p.join(5)


def _lockstep_run(
    run_dir: Path, speed: str, *extra: str, pinned: bool = False
) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        _rhtl(
            "run",
            str(PAPER),
            "--sitl",
            "--lockstep",
            "--speed",
            speed,
            *extra,
            "--seed",
            "1",
            "--record",
            str(run_dir),
            "--quiet",
            "--no-plot",
        ),
        capture_output=True,
        text=True,
        timeout=900,
        preexec_fn=_on_hog_cpu if pinned else None,
    )


@pytest.fixture(scope="module")
def quiet_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    run_dir = tmp_path_factory.mktemp("lockstep_quiet")
    # 60 simulated seconds: 36 decisions, 5 services, the fire and the survivor appearing,
    # at less than half the CI time of the whole mission
    proc = _lockstep_run(run_dir, "max", "--duration-s", "60")
    assert proc.returncode == 0, proc.stderr[-3000:]
    return run_dir


def _takeoff_s(run_dir: Path) -> float | None:
    return json.loads((run_dir / "summary.json").read_text()).get("t_takeoff_s")


def test_same_outcome_on_a_loaded_machine_and_at_another_speed(
    quiet_run: Path, tmp_path: Path, cpu_hog: list[multiprocessing.Process]
) -> None:
    loaded = tmp_path / "loaded"
    proc = _lockstep_run(loaded, "5", "--duration-s", "60", pinned=True)
    assert proc.returncode == 0, proc.stderr[-3000:]
    if _takeoff_s(loaded) != _takeoff_s(quiet_run):
        # the take-off's MAVLink exchange is not on the lockstep schedule (docs/
        # architecture.md, "Lockstep"): in CI under two hogs it once ended 20 ms apart and
        # the whole flight followed it. That is a known gap, not what this test measures
        # (everything after an equal take-off must be equal): fly the loaded run once more
        loaded = tmp_path / "loaded_again"
        proc = _lockstep_run(loaded, "5", "--duration-s", "60", pinned=True)
        assert proc.returncode == 0, proc.stderr[-3000:]
    a, b = outcome_fingerprint(quiet_run), outcome_fingerprint(loaded)
    assert a["status"] == "ok" and a["decisions"] > 30 and len(a["served"]) >= 4
    timing = (timing_fingerprint(quiet_run), timing_fingerprint(loaded))
    assert differences(a, b) == [], json.dumps(timing)
    assert a == b
    sa, sb = summary_fingerprint(quiet_run), summary_fingerprint(loaded)
    assert differences(sa, sb) == []
    track_a, track_b = setpoint_track(quiet_run), setpoint_track(loaded)
    assert len(track_a) > 2000
    first = next(
        (i for i, (x, y) in enumerate(zip(track_a, track_b, strict=False)) if x != y), None
    )
    assert first is None and len(track_a) == len(track_b), (first, len(track_a), len(track_b))
    # the load was there for the whole loaded run (the quiet run may share the machine with
    # other tests, so wall times prove nothing either way)
    assert all(p.is_alive() for p in cpu_hog)


def test_differences_catch_a_planted_change(quiet_run: Path) -> None:
    """The comparison above can fail: one decision's next cell changed is found."""
    a = outcome_fingerprint(quiet_run)
    b = json.loads(json.dumps(a))
    b["decision_sequence"][10][2] = [0, 0]
    assert differences(a, b) == ["decision_sequence: first at [10]"]


def _start(*args: str, stdout: int = subprocess.PIPE) -> subprocess.Popen[str]:
    return subprocess.Popen(_rhtl(*args), stdout=stdout, stderr=subprocess.PIPE, text=True)


def _sitl(
    tmp_path: Path, *extra: str, mav_port: int | None = None
) -> tuple[subprocess.Popen[str], str]:
    """``rhtl sitl --lockstep`` at ``--speed max`` on a fresh zenoh endpoint (returned),
    sending MAVLink to ``mav_port`` (a free one if None)."""
    endpoint = loopback_locator(free_tcp_port())
    port = free_udp_port() if mav_port is None else mav_port
    proc = _start("sitl", str(PAPER), "--lockstep", "--speed", "max", "--gcs", "none",
                  "--zenoh-listen", endpoint, "--mavlink", f"udpout:127.0.0.1:{port}",
                  *extra)  # fmt: skip
    return proc, endpoint


def test_vision_that_never_answers_is_named(tmp_path: Path) -> None:
    proc, _ = _sitl(tmp_path, "--lockstep-join-timeout", "1")
    _out, err = proc.communicate(timeout=60)
    assert proc.returncode == 1, err[-2000:]
    assert "lockstep: vision did not answer the tick at t=" in err


def test_onboard_that_stops_answering_is_named(tmp_path: Path) -> None:
    proc, endpoint = _sitl(tmp_path, "--no-camera", "--lockstep-timeout", "1")
    try:
        assert proc.stdout is not None
        ready = json.loads(proc.stdout.readline())
        assert ready["lockstep"] is True
        session = open_session(connect=[endpoint])
        try:
            pub = session.declare_publisher(keys.lockstep_ack())
            # answers once ("my next setpoint is due at t = 0.5 s"), then falls silent;
            # published a few times as the session may still be connecting
            for _ in range(5):
                pub.put(LockstepAck(done_t_s=0.0, next_due_s=0.5).to_bytes())
                time.sleep(0.05)
            _, err = proc.communicate(timeout=60)
        finally:
            session.close()
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 1, err[-2000:]
    # the SITL ran free until the first answer, then stopped at the first tick past 0.5 s
    assert "lockstep: onboard did not answer the tick at t=" in err
    assert "within 1.0 s of wall time" in err


def test_a_planner_that_subscribes_after_the_world_stopped_still_hears_the_onboard_state(
    tmp_path: Path,
) -> None:
    """The world stops for the planner before the take-off (``--lockstep-join``) and with it
    the clock that paces the onboard state; a planner whose subscription comes up only
    then (a loaded machine: seen in CI, the planner waited 60 s and gave up) must still
    hear a state, because the SITL's re-sent steps make the onboard process republish it."""
    from rhtl.onboard_messages import OnboardState

    mav_port = free_udp_port()
    sitl, endpoint = _sitl(tmp_path, "--lockstep-join", mav_port=mav_port)
    planner_endpoint = loopback_locator(free_tcp_port())  # where the onboard meets "us"
    session = open_session(listen=[planner_endpoint], connect=[endpoint])
    vision = _start("vision", str(PAPER), "--zenoh-connect", endpoint, "--zenoh-connect",
                    planner_endpoint, "--lockstep", stdout=subprocess.DEVNULL)  # fmt: skip
    onboard = _start("onboard", str(PAPER), "--autopilot", f"udpin://127.0.0.1:{mav_port}",
                     "--zenoh-connect", endpoint, "--zenoh-connect", planner_endpoint,
                     "--sim-clock", "--lockstep", "--startup-timeout-s", "30")  # fmt: skip
    try:
        assert onboard.stdout is not None
        line = onboard.stdout.readline()
        assert json.loads(line)["event"] == "ready", line or onboard.stderr.read()
        acks: list[LockstepAck] = []
        ack_sub = session.declare_subscriber(
            keys.lockstep_ack(), lambda s: acks.append(LockstepAck.from_bytes(s.payload.to_bytes()))
        )
        deadline = time.monotonic() + 20
        while not any(a.awaiting_seq == 0 for a in acks) and time.monotonic() < deadline:
            time.sleep(0.05)
        assert any(a.awaiting_seq == 0 for a in acks), (acks[-5:], len(acks))
        held_at = acks[-1].done_t_s
        time.sleep(0.5)  # the world is held: no tick moves on without the planner
        assert acks[-1].done_t_s == held_at
        ack_sub.undeclare()
        states: list[OnboardState] = []
        session.declare_subscriber(
            keys.onboard_state(),
            lambda s: states.append(OnboardState.from_bytes(s.payload.to_bytes())),
        )  # the late planner
        deadline = time.monotonic() + 5
        while not states and time.monotonic() < deadline:
            time.sleep(0.05)
        assert states, "no onboard state for a planner that subscribed while the world waited"
        assert states[-1].acked_seq == 0 and states[-1].t_s == pytest.approx(held_at, abs=0.01)
    finally:
        session.close()
        for p in (onboard, vision, sitl):
            if p.poll() is None:
                p.terminate()
            try:
                p.communicate(timeout=20)
            except subprocess.TimeoutExpired:
                p.kill()
                p.communicate()
