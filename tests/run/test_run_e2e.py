"""End to end: `rhtl run` flies the paper mission on the SITL with vision in the loop at an
accelerated speed, then `rhtl replay` reproduces every decision; Ctrl-C lands and leaves no
orphans. These start real processes (SITL, vision) on free loopback ports."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from ground_station.recording_reader import read_recording

REPO = Path(__file__).resolve().parents[2]
PAPER = REPO / "missions" / "paper.toml"
# 3x keeps every failsafe margin on a loaded 2-core CI machine; RHTL_E2E_SPEED=5 (what the
# benchmark measures) works when the machine is not shared with other heavy jobs
SPEED = os.environ.get("RHTL_E2E_SPEED", "3")

pytestmark = [pytest.mark.slow, pytest.mark.timeout(400)]


def _rhtl(*args: str) -> list[str]:
    return [sys.executable, "-m", "rhtl.cli", *args]


def _alive(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().split()[2] != "Z"
    except FileNotFoundError:
        return False


def _children_gone(
    run_dir: Path, timeout_s: float = 10.0, names: tuple[str, ...] = ("sitl", "vision")
) -> list[str]:
    manifest = json.loads((run_dir / "processes.json").read_text())
    assert {c["name"] for c in manifest} >= set(names)
    deadline = time.monotonic() + timeout_s
    alive = [c["name"] for c in manifest if _alive(c["pid"])]
    while alive and time.monotonic() < deadline:
        time.sleep(0.1)
        alive = [c["name"] for c in manifest if _alive(c["pid"])]
    return alive


def _photo_upload_cycles(word: list[str]) -> int:
    cycles, want = 0, "photo"
    for r in word:
        if r == want == "photo":
            want = "upload"
        elif r == want == "upload":
            cycles += 1
            want = "photo"
    return cycles


@pytest.fixture(scope="module")
def paper_run(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, subprocess.CompletedProcess]:
    run_dir = tmp_path_factory.mktemp("paper_run")
    proc = subprocess.run(
        _rhtl(
            "run",
            str(PAPER),
            "--speed",
            SPEED,
            "--duration-s",
            "150",
            "--record",
            str(run_dir),
            "--seed",
            "1",
            "--json",
        ),
        capture_output=True,
        text=True,
        timeout=360,
    )
    return run_dir, proc


def test_paper_mission_end_to_end(paper_run) -> None:
    run_dir, proc = paper_run
    assert proc.returncode == 0, proc.stderr[-3000:]
    summary = json.loads((run_dir / "summary.json").read_text())
    assert json.loads(proc.stdout.strip().splitlines()[-1]) == summary
    assert summary["status"] == "ok", summary["reason"]
    # the global mission: at least two photo -> upload cycles
    assert _photo_upload_cycles(summary["static_word"]) >= 2, summary["static_word"]
    # the local mission: never in an avoidance cell, assist before extinguish
    assert summary["violations"] == []
    assert summary["violations_truth"] == []  # the SITL's true position agrees
    assert summary["min_distance_to_avoid_truth_m"] > 0
    assert summary["min_distance_to_avoid_m"] is not None and summary["min_distance_to_avoid_m"] > 0
    served = [s["request"] for s in summary["served"]]
    assert "assist" in served and "extinguish" in served, served
    assert served.index("assist") < served.index("extinguish")
    assert summary["sim_s"] >= 150
    # the paper's online worst case (180 ms), on the planner thread's CPU time: its wall time
    # also counts whatever else the machine runs (637 ms seen beside a CPU hog in CI); wall
    # figures belong to benchmarks/bench_planner.py
    assert summary["planner_cpu_ms"]["max"] < 180, summary["planner_cpu_ms"]
    assert summary["planner_ms"]["max"] is not None
    assert summary["setpoint_hz"] is None or summary["setpoint_hz"] >= 10
    # progress lines were printed while flying
    assert proc.stderr.count(" step ") >= 20
    # the record: MCAP with every channel, a tlog, the figure
    rec = read_recording(run_dir)
    for channel in (
        "/tf",
        "/rhtl/quad/vision/observation",
        "/rhtl/quad/planner/decision",
        "/camera/image",
        "/rhtl/quad/flight/setpoint",
        "/rhtl/sim/floor",
        "/scene/grid",
        "/scene/local_plan",
        "/scene/flown_path",
    ):
        assert rec.topics.get(channel, 0) > 0, (channel, rec.topics)
    assert len(rec.decisions) == summary["decisions"]
    assert (run_dir / "flight.tlog").stat().st_size > 10_000
    assert (run_dir / "trajectory.png").stat().st_size > 10_000
    assert _children_gone(run_dir) == []
    # the SITL is a configured vehicle and reaches no ground station unless asked (--gcs)
    sitl_argv = next(
        c["argv"]
        for c in json.loads((run_dir / "processes.json").read_text())
        if c["name"] == "sitl"
    )
    assert sitl_argv[sitl_argv.index("--gcs") + 1] == "none"
    assert sitl_argv[sitl_argv.index("--params") + 1].endswith("px4_mocap.params")


def test_assist_served_first_whenever_both_sensed(paper_run) -> None:
    run_dir, _ = paper_run
    rec = read_recording(run_dir)
    both_seen = False
    for d in rec.decisions:
        labels = {lab for _, _, lab in d["sensed"]}
        if {"assist", "extinguish"} <= labels:
            both_seen = True
        if both_seen and d["serviced"]:
            dynamic = [r for r in d["serviced"] if r in ("assist", "extinguish")]
            if dynamic:
                assert dynamic[0] == "assist", d
                break
    assert both_seen, "the vehicle never sensed assist and extinguish together"


def test_replay_reproduces_the_flight(paper_run) -> None:
    run_dir, _ = paper_run
    proc = subprocess.run(
        _rhtl("replay", str(run_dir), "--plot"), capture_output=True, text=True, timeout=120
    )
    assert proc.returncode == 0, proc.stderr
    report = json.loads(proc.stdout)
    assert report["ok"] and report["reproduced"] == report["decisions"] > 50
    assert Path(report["plot"]).is_file() and Path(report["plot"]).name == "replay.png"
    assert (run_dir / "trajectory.png").is_file()  # the flight's own figure is kept


def _run_in_flight(run_dir: Path) -> subprocess.Popen[str]:
    """``rhtl run`` of the paper mission, returned once its third decision is in flight."""
    proc = subprocess.Popen(
        _rhtl("run", str(PAPER), "--speed", SPEED, "--duration-s", "150", "--record", str(run_dir)),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    assert proc.stderr is not None
    for line in proc.stderr:
        if " step 2 " in line:
            return proc
    pytest.fail(f"rhtl run ended before flying: {proc.wait()}")


def test_ctrl_c_lands_and_leaves_no_orphans(tmp_path: Path) -> None:
    run_dir = tmp_path / "interrupted"
    proc = _run_in_flight(run_dir)
    try:
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 130, err[-2000:]
    summary = json.loads((run_dir / "summary.json").read_text())
    assert summary["status"] == "interrupted"
    assert summary["violations"] == []
    assert _children_gone(run_dir) == []
    assert read_recording(run_dir).decisions  # the recording was closed properly


def test_a_lost_onboard_process_stops_the_planner(tmp_path: Path) -> None:
    """`kill -9` of the `rhtl onboard` child in flight: the planner says so and stops —
    status failed, exit 1, the reason in summary.json — and nothing is left running (the
    autopilot's own offboard-loss failsafe, from the lab parameter set, lands the SITL)."""
    run_dir = tmp_path / "lost"
    proc = _run_in_flight(run_dir)  # the onboard child is in processes.json by now
    try:
        manifest = json.loads((run_dir / "processes.json").read_text())
        onboard = next(c for c in manifest if c["name"] == "onboard")
        os.kill(onboard["pid"], signal.SIGKILL)
        _, err = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 1, err[-2000:]
    summary = json.loads((run_dir / "summary.json").read_text())
    assert summary["status"] == "failed" and summary["end"] == "child_exited", summary
    # named by the child watch, whichever side noticed first (the client's "flight interface
    # lost", or a flight aborted because the onboard state stopped: both seen, under load)
    assert "onboard exited unexpectedly with status -9" in summary["reason"], summary["reason"]
    assert _children_gone(run_dir) == []


LAB = {ap: str(REPO / "onboard" / "params" / f) for ap, f in
       (("px4", "px4_mocap.params"), ("ardupilot", "ardupilot_mocap.parm"))}  # fmt: skip


@pytest.mark.parametrize(
    "sitl",
    [
        {"speed": 1.0, "camera": True, "autopilot": ap, "extra_args": ["--params", LAB[ap]]}
        for ap in ("px4", "ardupilot")
    ],
    indirect=True,
    ids=["px4", "ardupilot"],
)
def test_real_autopilot_wiring_against_the_sitl(sitl, tmp_path: Path) -> None:
    """`--autopilot URL --mocap zenoh` (no SITL child): the strict SITL, indoors and set up
    with the lab parameter set, stands in for a real PX4 or ArduPilot and an Optitrack bridge;
    the run uses the wall clock and re-stamps the poses on arrival."""
    from rhtl.processes import free_tcp_port

    run_dir = tmp_path / "real"
    proc = subprocess.run(
        _rhtl(
            "run",
            str(PAPER),
            "--autopilot",
            sitl.mavlink_client_url,
            "--mocap",
            "zenoh",
            "--zenoh-listen",
            f"tcp/127.0.0.1:{free_tcp_port()}",
            "--zenoh-connect",
            sitl.zenoh_endpoint,
            "--duration-s",
            "10",
            "--record",
            str(run_dir),
            "--no-plot",
        ),
        capture_output=True,
        text=True,
        timeout=180,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    summary = json.loads((run_dir / "summary.json").read_text())
    assert summary["status"] == "ok" and summary["violations"] == []
    assert summary["served"][0]["request"] == "photo"
    assert len(summary["visited"]) >= 3
    # no SITL child: the vision process and the flight interface (issue 12: its own process)
    names = [c["name"] for c in json.loads((run_dir / "processes.json").read_text())]
    assert names == ["vision", "onboard"]
    assert _children_gone(run_dir, names=("vision", "onboard")) == []
    rec = read_recording(run_dir)
    assert rec.metadata["run"]["mode"] == "autopilot"
    # poses re-stamped on the wall-clock mission time, close to when they were recorded
    assert abs(rec.poses[-1].t_s - summary["sim_s"]) < 5.0


@pytest.mark.parametrize(
    "sitl",
    [{"speed": 1.0, "camera": True, "autopilot": "px4", "extra_args": ["--params", LAB["px4"]]}],
    indirect=True,
)
def test_onboard_remote_drives_a_flight_interface_running_elsewhere(sitl, tmp_path: Path) -> None:
    """`rhtl onboard` started on its own (as on a companion computer, wall clock, next to
    the autopilot), `rhtl run --onboard remote` plans for it over zenoh only: no onboard
    child, the arrivals and the setpoints come from the other process, and that
    process exits by itself once its one flight is over."""
    from rhtl.processes import ProcessSupervisor, free_tcp_port, rhtl_argv

    onboard_at = f"tcp/127.0.0.1:{free_tcp_port()}"
    run_dir = tmp_path / "remote"
    with ProcessSupervisor(tmp_path / "logs") as sup:
        onboard = sup.start("onboard", rhtl_argv(
            "onboard", str(PAPER), "--autopilot", sitl.mavlink_client_url,
            "--zenoh-connect", sitl.zenoh_endpoint, "--zenoh-listen", onboard_at,
        ))  # fmt: skip
        onboard.wait_for_json_event("ready", timeout_s=60)
        proc = subprocess.run(
            _rhtl("run", str(PAPER), "--autopilot", sitl.mavlink_client_url, "--mocap", "zenoh",
                  "--onboard", "remote", "--zenoh-listen", f"tcp/127.0.0.1:{free_tcp_port()}",
                  "--zenoh-connect", sitl.zenoh_endpoint, "--zenoh-connect", onboard_at,
                  "--duration-s", "10", "--record", str(run_dir), "--no-plot"),
            capture_output=True, text=True, timeout=180,
        )  # fmt: skip
        # it served its one flight and exits by itself once the vehicle is down
        assert onboard.proc.wait(30) == 0, onboard.stderr_tail()
    assert proc.returncode == 0, proc.stderr[-3000:]
    summary = json.loads((run_dir / "summary.json").read_text())
    assert summary["status"] == "ok" and len(summary["visited"]) >= 3
    assert summary["flight"]["setpoints_sent"] > 0
    assert [c["name"] for c in json.loads((run_dir / "processes.json").read_text())] == ["vision"]
