"""``rhtl vision`` against the real SITL process: the SITL renders the floor from the
true pose and publishes frames and motion capture on zenoh; the vision process (a real
``rhtl vision`` process) classifies them; we fly north past the unsafe wall of the paper
mission with offboard velocity and check every observation against the floor truth."""

from __future__ import annotations

import itertools
import math
import queue
import signal
import subprocess
import sys
import threading
from pathlib import Path

import pytest

from rhtl import keys
from rhtl.messages import FloorTruth, Observation
from rhtl.mission import load_mission
from rhtl.zenoh_config import open_session

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "sitl"))
from sitl_mav_client import LOITER, OFFBOARD, OUTDOOR_PX4, MavClient, SetpointStreamer

MISSION = Path(__file__).resolve().parents[2] / "missions" / "paper.toml"


@pytest.mark.slow
@pytest.mark.timeout(180)
@pytest.mark.parametrize(
    "sitl",
    [{"speed": 1.5, "camera": True, "mission": MISSION, "extra_args": OUTDOOR_PX4}],
    indirect=True,
)
def test_vision_observations_match_sitl_floor_truth(sitl) -> None:
    mission = load_mission(MISSION)
    session = open_session(connect=[sitl.zenoh_endpoint])
    observations: list[Observation] = []
    truths: list[FloorTruth] = []
    cond = threading.Condition()

    def on_obs(sample) -> None:
        with cond:
            observations.append(Observation.from_bytes(sample.payload.to_bytes()))
            cond.notify_all()

    def on_truth(sample) -> None:
        with cond:
            truths.append(FloorTruth.from_bytes(sample.payload.to_bytes()))

    subs = [
        session.declare_subscriber(keys.vision_observation(), on_obs),
        session.declare_subscriber(keys.sim_floor(), on_truth),
    ]
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "rhtl.cli",
            "vision",
            str(MISSION),
            "--zenoh-connect",
            sitl.zenoh_endpoint,
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    client = MavClient(sitl.pymavlink_url)
    streamer = None
    try:
        ready: queue.Queue[str] = queue.Queue()
        threading.Thread(target=lambda: ready.put(proc.stdout.readline()), daemon=True).start()  # type: ignore[union-attr]
        assert "ready" in ready.get(timeout=30)
        with cond:  # observations flow even on the ground (frames with a pose, no cells)
            assert cond.wait_for(lambda: len(observations) >= 5, timeout=20)
        client.heartbeat(10.0)
        client.ready_outdoors()
        assert client.command(400, 1) == 0
        assert client.command(22, 0, 0, 0, math.nan, math.nan, math.nan, math.nan) == 0
        client.wait(lambda: client.px4_mode == LOITER and client.altitude_m() > 1.1, 30.0, "hover")
        streamer = SetpointStreamer(client, 20.0).start()
        client.wait_sim_time(client.sim_time_s + 0.5, 5.0)
        assert client.set_mode_px4(OFFBOARD) == 0
        streamer.set(0.4, 0.0, 0.0)  # NED: 0.4 m/s north, from c3,1 towards the wall at y=7
        client.wait(lambda: client.local_position().x > 2.6, 30.0, "north of y = 3.5 m")
        streamer.set(0.0, 0.0, 0.0)
        t_stop = client.sim_time_s
        client.wait_sim_time(t_stop + 1.5, 10.0)
        with cond:
            obs = list(observations)
            truth = dict(truths[-1].labels)
    finally:
        if streamer is not None:
            streamer.stop()
        client.close()
        proc.send_signal(signal.SIGTERM)
        try:
            rc = proc.wait(timeout=20)
        except subprocess.TimeoutExpired:
            proc.kill()
            rc = None
        for s in subs:
            s.undeclare()
        session.close()
    assert rc == 0
    # the floor does not change on this flight (no after_visit cell is reached)
    assert truth.get((3, 1)) == "photo" and truth.get((3, 7)) == "unsafe"
    assert all(b.t_s > a.t_s for a, b in itertools.pairwise(obs))
    flying = [o for o in obs if o.vehicle_cell is not None and o.cells]
    assert len(flying) > 100
    n = correct = 0
    seen_unsafe = seen_photo = False
    for o in flying:
        for c in o.cells:
            want = truth.get(c.cell, "free")
            assert not (want in mission.spec.avoid and c.label == "free"), (o.t_s, c)
            if c.label == "unknown":
                continue
            n += 1
            correct += c.label == want
            seen_unsafe |= c.label == "unsafe"
            seen_photo |= c.label == "photo" and c.cell == (3, 1)
    assert n > 1000 and correct / n >= 0.995, (n, correct)
    assert seen_unsafe and seen_photo
    # in hover at the end, the whole window is known
    last = flying[-1]
    assert all(c.label != "unknown" for c in last.cells)
    assert {c.cell: c.label for c in last.cells}.get((3, 7)) in (None, "unsafe")
