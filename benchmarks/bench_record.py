"""Benchmark of the run recorder (issue 13 item 4, issue 15 item 2). Prints one JSON object.

* ``overhead``: CPU time of recording one simulated second of a paper-mission flight's
  traffic (120 poses, 50 setpoints, 30 observations, 3 camera frames, one decision), the
  writer thread included (process CPU over the whole write and close), and the file size.
* ``kill9``: a child process records that traffic in real time; it is killed with SIGKILL
  at a random moment and the file read back: seconds of flight lost (kill time minus the
  last recovered message's time) and messages recovered, over ``--kills`` runs.

``python benchmarks/bench_record.py [--seconds 30] [--kills 5]``
"""

from __future__ import annotations

import argparse
import json
import os
import random
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from ground_station.recording import RECORDING_NAME, SETPOINT_TOPIC, RunRecorder  # noqa: E402
from rhtl.clock import ManualClock, WallClock  # noqa: E402
from rhtl.messages import (  # noqa: E402
    CameraFrame,
    CameraIntrinsics,
    CellObservation,
    MocapPose,
    Observation,
)
from rhtl.mission import load_mission  # noqa: E402

MISSION = load_mission(REPO / "missions" / "paper.toml")


def _traffic(recorder: RunRecorder, clock, i: int, frame: CameraFrame) -> None:
    """One 1/120 s tick of a flight's traffic."""
    t = clock.now_s()
    recorder.write_pose(MocapPose(t, (2.1 + 1e-4 * i, 0.9, 1.2), (1.0, 0.0, 0.0, 0.0), i))
    if i % 12 < 5:  # 50 Hz
        recorder.write_json(
            SETPOINT_TOPIC,
            {"t_s": t, "vel_ned_mps": [0.1, 0.0, 0.0], "cell": [3, 1], "mode": "move"},
        )
    if i % 4 == 0:  # 30 Hz
        cells = tuple(CellObservation((x, y), "free", 0.9) for x in range(1, 6) for y in range(5))
        recorder.write_observation(Observation(t, i, (3, 1), cells))
    if i % 40 == 0:  # 3 Hz camera frames (the run records every 10th of 30 Hz)
        recorder._enqueue(  # what subscribe()'s frame callback queues
            "/camera/image", lambda f=frame: recorder._frame_messages(f)
        )
    if i % 120 == 0:
        recorder.write_decision(
            {"step": i // 120, "t_s": t, "input_cell": [3, 1], "next_cell": [3, 2],
             "status": "ok", "serviced": [], "sensed": [[3, 2, "free"]],
             "local_plan": [[3, 2], [3, 3]], "plan_ms": 1.0}
        )  # fmt: skip


def _frame() -> CameraFrame:
    rng = np.random.default_rng(0)
    img = rng.integers(0, 255, (480, 640, 3), dtype=np.uint8)
    return CameraFrame(0.0, 0, CameraIntrinsics(640, 480, 500.0, 500.0, 319.5, 239.5), img)


def overhead(seconds: float) -> dict:
    frame = _frame()
    with tempfile.TemporaryDirectory() as d:
        clock = ManualClock()
        path = Path(d) / RECORDING_NAME
        cpu0, wall0 = time.process_time(), time.monotonic()
        recorder = RunRecorder(path, clock, mission=MISSION)
        for i in range(int(seconds * 120)):
            clock.advance(1 / 120)
            _traffic(recorder, clock, i, frame)
        recorder.close()
        cpu, wall = time.process_time() - cpu0, time.monotonic() - wall0
        return {
            "flight_s": seconds,
            "cpu_ms_per_flight_s": round(1000 * cpu / seconds, 2),
            "wall_s": round(wall, 2),
            "bytes_per_flight_s": round(path.stat().st_size / seconds),
            "flushes": recorder.flushes,
        }


def _child(path: str) -> None:
    """Record real-time traffic until killed."""
    clock = WallClock()
    recorder = RunRecorder(Path(path), clock, mission=MISSION)
    frame = _frame()
    print("ready", flush=True)
    i = 0
    t0 = time.monotonic()
    while True:
        _traffic(recorder, clock, i, frame)
        i += 1
        time.sleep(max(0.0, t0 + i / 120 - time.monotonic()))


def kill9(kills: int) -> dict:
    from ground_station.recording_reader import raw_messages, read_recording

    rng = random.Random(13)
    lost: list[float] = []
    recovered: list[int] = []
    for _ in range(kills):
        with tempfile.TemporaryDirectory() as d:
            path = Path(d) / RECORDING_NAME
            child = subprocess.Popen(
                [sys.executable, __file__, "--child", str(path)], stdout=subprocess.PIPE, text=True
            )
            assert child.stdout is not None and child.stdout.readline().strip() == "ready"
            time.sleep(2.0 + 3.0 * rng.random())
            kill_ns = time.time_ns()
            os.kill(child.pid, signal.SIGKILL)
            child.wait()
            rec = read_recording(path)
            last = max(m.log_time for m in raw_messages(path))
            lost.append((kill_ns - last) / 1e9)
            recovered.append(rec.messages)
    lost.sort()
    return {
        "runs": kills,
        "lost_s_p50": round(lost[len(lost) // 2], 3),
        "lost_s_max": round(lost[-1], 3),
        "recovered_messages": recovered,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=30.0)
    ap.add_argument("--kills", type=int, default=5)
    ap.add_argument("--child", help=argparse.SUPPRESS)
    a = ap.parse_args()
    if a.child:
        _child(a.child)
        return
    print(json.dumps({"overhead": overhead(a.seconds), "kill9": kill9(a.kills)}))


if __name__ == "__main__":
    main()
