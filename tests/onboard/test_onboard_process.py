"""The planner ↔ flight-interface protocol over real zenoh sessions (two peers on loopback):
:class:`onboard.server.OnboardServer` around a :class:`FlightInterface` on the
:class:`onboard.null_backend.NullBackend`, driven by :class:`rhtl.onboard_client.OnboardClient`.

The clock runs 5× the wall clock so a flight of a few cells takes a second or two; the oracle for
each test is what the brief of issue 12 demands (acknowledged resends, duplicates and other
planners ignored, a silent planner → hold then land, a lost onboard process → the planner
stops), observed on the wire or on the vehicle, not on the code's own bookkeeping."""

from __future__ import annotations

import contextlib
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest

from onboard.flight_interface import FlightInterface
from onboard.null_backend import NullBackend
from onboard.server import OnboardServer
from rhtl import keys
from rhtl.clock import ClockClosed
from rhtl.flight import FlightAborted, OnboardLost
from rhtl.mission import load_mission
from rhtl.onboard_client import OnboardClient
from rhtl.onboard_messages import Arrival, FlightCommand, OnboardState
from rhtl.processes import free_tcp_port
from rhtl.zenoh_config import open_session

ROOT = Path(__file__).resolve().parents[2]
MISSION = load_mission(ROOT / "missions" / "paper.toml")
SPEED = 5.0  # a loaded 2-core box must still step the 50 Hz loop


class FastClock:
    """Mission time at ``SPEED`` × wall time (what a SITL at that --speed would give)."""

    def __init__(self) -> None:
        self._t0 = time.monotonic()
        self._closed = threading.Event()

    def now_s(self) -> float:
        return (time.monotonic() - self._t0) * SPEED

    def sleep_until(self, t_s: float) -> None:
        while True:
            if self._closed.is_set():
                raise ClockClosed("closed")
            dt = t_s - self.now_s()
            if dt <= 0:
                return
            self._closed.wait(dt / SPEED)

    def sleep(self, dt_s: float) -> None:
        self.sleep_until(self.now_s() + dt_s)

    def close(self) -> None:
        self._closed.set()


@dataclass
class Rig:
    clock: FastClock
    backend: NullBackend
    fi: FlightInterface
    server: OnboardServer
    onboard: Any  # zenoh session of the onboard side
    ground: Any  # zenoh session of the planner side
    states: list[OnboardState]
    arrivals: list[Arrival]


def wait_until(pred: Any, what: str, timeout_wall_s: float = 10.0) -> None:
    deadline = time.monotonic() + timeout_wall_s
    while not pred():
        assert time.monotonic() < deadline, f"timed out waiting for {what}"
        time.sleep(0.01)


@contextlib.contextmanager
def rig(planner_timeout_s: float = 8.0) -> Iterator[Rig]:
    here = f"tcp/127.0.0.1:{free_tcp_port()}"
    onboard = open_session(listen=[here])
    ground = open_session(connect=[here])
    clock = FastClock()
    start = MISSION.grid.center_enu_m(MISSION.vehicle.start)
    backend = NullBackend(clock, (start[0], start[1], 0.0))
    fi = FlightInterface(
        backend, MISSION.grid, MISSION.vehicle.altitude_m, clock, backend.poses(),
        session=onboard, forward_mocap=False,
    )  # fmt: skip
    server = OnboardServer(fi, onboard, clock, planner_timeout_s=planner_timeout_s).start()
    states: list[OnboardState] = []
    arrivals: list[Arrival] = []
    subs = [
        ground.declare_subscriber(
            keys.onboard_state(), lambda s: states.append(OnboardState.from_bytes(s.payload.to_bytes()))
        ),
        ground.declare_subscriber(
            keys.onboard_arrival(), lambda s: arrivals.append(Arrival.from_bytes(s.payload.to_bytes()))
        ),
    ]  # fmt: skip
    try:
        yield Rig(clock, backend, fi, server, onboard, ground, states, arrivals)
    finally:
        for s in subs:
            s.undeclare()
        server.close(land_timeout_wall_s=5.0)
        clock.close()
        ground.close()
        onboard.close()


def client_of(r: Rig, **kw: Any) -> OnboardClient:
    c = OnboardClient(r.ground, r.clock, **kw)
    c.wait_ready(10.0)
    return c


def test_take_off_fly_and_land_across_the_boundary() -> None:
    with rig() as r:
        c = client_of(r)
        start = MISSION.vehicle.start
        assert c.take_off().cell == start
        nxt = (start[0], start[1] + 1)
        reached = c.fly_to(nxt, target=(3, 1))
        assert reached.cell == nxt
        # the vehicle is there, by its own pose, and hovering at the mission altitude
        p = r.backend.pose().pos_enu_m
        assert MISSION.grid.cell_at_enu_m(p[0], p[1]) == nxt
        assert abs(p[2] - MISSION.vehicle.altitude_m) < 0.1
        c.land()
        assert r.backend.pose().pos_enu_m[2] == 0.0 and not r.backend.armed
        assert c.stats["setpoints_sent"] > 0 and c.stats["decision_to_setpoint_ms_p99"] is not None
        assert [a.seq for a in r.arrivals] == [1, 2]
        c.close()


def test_resends_duplicates_and_other_planners_are_ignored() -> None:
    with rig() as r:
        c = client_of(r, planner_id="alice")
        c.take_off()
        start = MISSION.vehicle.start
        nxt = (start[0], start[1] + 1)
        c.fly_to(nxt)
        pub = r.ground.declare_publisher(keys.planner_decision())
        # a resend of the move (same seq) and a stale one: the vehicle must not move back
        for seq, cell in ((2, nxt), (1, start)):
            pub.put(FlightCommand("alice", seq, "move", cell, None, time.monotonic()).to_bytes())
        # another planner, with a fresh number: refused
        pub.put(FlightCommand("mallory", 99, "move", start, None, time.monotonic()).to_bytes())
        pub.put(b"\xff not json")
        wait_until(lambda: r.server.refused >= 1, "the other planner refused")
        r.clock.sleep(3.0)  # mission time for a move, had one been taken
        p = r.backend.pose().pos_enu_m
        assert MISSION.grid.cell_at_enu_m(p[0], p[1]) == nxt
        assert r.server.acked_seq == 2 and r.server.planner_id == "alice"
        assert len(r.arrivals) == 2
        c.land()
        c.close()


def test_a_silent_planner_makes_the_vehicle_hold_then_land() -> None:
    with rig(planner_timeout_s=8.0) as r:
        c = client_of(r)
        c.take_off()
        start = MISSION.vehicle.start
        # a move the planner abandons at once: its process dies (no heartbeat, no resends)
        c._send("move", (start[0], start[1] + 1))
        wait_until(lambda: r.server.acked_seq == 2, "the move acknowledged")
        c.close()
        t_silent = r.clock.now_s()
        wait_until(
            lambda: any(f["kind"] == "planner_silent" for f in r.fi.safety.failsafes), "hold"
        )
        held = next(f for f in r.fi.safety.failsafes if f["kind"] == "planner_silent")
        assert 1.5 <= held["t_s"] - t_silent <= 3.5  # ~2 s of silence
        wait_until(lambda: not r.backend.armed, "the landing", timeout_wall_s=15.0)
        landed_t = r.clock.now_s()
        assert 7.5 <= landed_t - t_silent <= 12.0
        wait_until(lambda: r.states and r.states[-1].aborted is not None, "an aborted state")
        assert "planner silent" in (r.states[-1].aborted or "")


def test_a_lost_onboard_process_stops_the_planner() -> None:
    with rig() as r:
        c = client_of(r, lost_after_s=3.0)
        c.take_off()
        r.server.close(land_timeout_wall_s=5.0)  # the process goes away (it lands first)
        r.onboard.close()
        start = MISSION.vehicle.start
        t0 = time.monotonic()
        with pytest.raises(OnboardLost, match="onboard process lost"):
            c.fly_to((start[0], start[1] + 1))
        assert time.monotonic() - t0 < 3.0  # 3 s of mission time at 5x, plus slack
        c.close()


def test_a_failsafe_onboard_aborts_the_planner_move() -> None:
    with rig() as r:
        c = client_of(r)
        c.take_off()
        r.backend.link_up = False  # the autopilot link fails: reported, not flown on
        start = MISSION.vehicle.start
        with pytest.raises(FlightAborted):
            c.fly_to((start[0], start[1] + 1))
        r.backend.link_up = True
        c.close()
