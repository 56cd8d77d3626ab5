"""Two and four ``MissionRunner``s flying at once (one thread each, as a fleet flight runs them),
deciding through one ``FleetPlanner`` (:class:`FleetVehicleController`), over a fake shared
floor that checks, at every move, that no vehicle enters a cell another is on."""

from __future__ import annotations

import json
import threading
from pathlib import Path

import pytest
from fleet_oracle import violates_photo_upload

from ground_station.fleet_controller import FleetVehicleController
from ground_station.fleet_replay import planner_for, replay_journal
from ground_station.mission_runner import MissionRunner, ObservationBuffer
from ground_station.planner.fleet_planner import FleetPlanner
from rhtl.clock import ManualClock
from rhtl.fleet import load_fleet
from rhtl.flight import CellReached
from rhtl.messages import CellObservation, MocapPose, Observation
from rhtl.mission import AfterVisit
from rhtl.pose_stream import PoseStream

MISSIONS = Path(__file__).resolve().parents[2] / "missions"


class SharedFloor:
    """The SITL's floor rules without physics: a move takes 1 s of clock time, a service
    request is cleared when a vehicle enters its cell, ``after_visit`` fires on any visit."""

    def __init__(self, fleet, clock: ManualClock) -> None:
        self.fleet, self.clock = fleet, clock
        self.lock = threading.Lock()
        self.mission = fleet.shared
        self.cells = {v.name: v.vehicle.start for v in fleet.vehicles}
        self.visited: set = set()
        self.floor: dict = {}
        self.pending = []
        for d in self.mission.dynamic:
            if isinstance(d.appear, AfterVisit):
                self.pending.append(d)
            else:
                self.floor.update({c: d.request for c in d.cells})
        self.service = {r for r, _ in self.mission.spec.service}
        self.served: list = []
        self.violations: list[str] = []
        self.track: list = []

    def enter(self, name: str, cell) -> None:
        for other, oc in self.cells.items():
            if other != name and oc == cell:
                self.violations.append(f"{name} entered {cell}, where {other} is")
        self.cells[name] = cell
        self.track.append(dict(self.cells))
        if self.floor.get(cell) in self.service:
            self.served.append((self.floor.pop(cell), cell, name))
        self.visited.add(cell)
        for d in list(self.pending):
            if d.appear.cell in self.visited:
                self.floor.update({c: d.request for c in d.cells})
                self.pending.remove(d)


class FakeVehicle:
    def __init__(self, world: SharedFloor, name: str, poses, obs) -> None:
        self.w, self.name, self.poses, self.obs = world, name, poses, obs
        self.m = world.fleet.vehicle(name).mission
        self.seq = 0

    def _sense(self) -> None:
        t = self.w.clock.now_s()
        cell = self.w.cells[self.name]
        x, y = self.m.grid.center_enu_m(cell)
        self.poses.on_pose(MocapPose(t_s=t, pos_enu_m=(x, y, 1.2), quat_enu_flu_wxyz=(1, 0, 0, 0)))
        cells = tuple(
            CellObservation(c, self.w.floor.get(c, "free"), 0.95)
            for c in self.m.grid.window(cell, self.m.vehicle.sensing)
        )
        self.obs.on_observation(
            Observation(t_s=t, frame_seq=self.seq, vehicle_cell=cell, cells=cells)
        )
        self.seq += 1

    def take_off(self):
        with self.w.lock:
            self.w.enter(self.name, self.w.cells[self.name])
            self._sense()
            return CellReached(self.w.cells[self.name], self.w.clock.now_s())

    def hold(self, s: float) -> None:
        with self.w.lock:
            self.w.clock.advance(0.1)
            self._sense()

    def fly_to(self, cell, target=None):
        with self.w.lock:
            here = self.w.cells[self.name]
            assert abs(cell[0] - here[0]) + abs(cell[1] - here[1]) == 1
            self.w.clock.advance(0.5)
            self.w.enter(self.name, cell)
            self._sense()
            return type("Reached", (), {"cell": cell, "t_s": self.w.clock.now_s()})()

    def land(self) -> None:
        pass


@pytest.mark.parametrize("n", [2, 4])
def test_runners_at_once_never_share_a_cell_and_serve_each_request_once(n):
    fleet = load_fleet(MISSIONS / f"paper_fleet{n}.toml")
    clock = ManualClock()
    world = SharedFloor(fleet, clock)
    # in flight the stamps are seconds: a hovering vehicle decides ~10 times a second
    planner = FleetPlanner(fleet, claim_ttl=5.0, livelock=120.0, aside_for=5.0)
    lock = threading.Lock()
    journal: list[dict] = []
    runners, threads, errors = [], [], []
    for v in fleet.vehicles:
        poses, obs = PoseStream(keep=200_000), ObservationBuffer()
        ctl = FleetVehicleController(planner, v.name, clock, lock, journal=journal.append)
        poses.add_listener(ctl.on_pose)
        runner = MissionRunner(
            v.mission, ctl, FakeVehicle(world, v.name, poses, obs), poses, obs, clock,
            duration_s=75.0 * n,
        )  # fmt: skip
        runners.append(runner)

        def go(r=runner) -> None:
            try:
                r.run()
            except Exception as exc:  # surfaced below
                errors.append(exc)

        threads.append(threading.Thread(target=go, daemon=True))
    for t in threads:
        t.start()
    for t in threads:
        t.join(120)
    assert not errors and not any(t.is_alive() for t in threads)
    assert world.violations == []
    statuses = [r.result.status for r in runners]
    if n == 2:
        assert statuses == ["ok", "ok"], [r.result.reason for r in runners]
    else:
        # four vehicles crowding one static cell: threads interleave differently each run,
        # and a crowd the step-aside rule cannot untangle is *reported* (docs/architecture.md,
        # "A fleet"); whatever happens, nobody shares a cell and nothing is served twice
        for r in runners:
            assert r.result.status == "ok" or r.result.reason.startswith("deadlock:"), (
                r.result.reason
            )
    # the fire and the survivor: each served at most once (both, on an ok run), by one
    # vehicle, as the floor says
    served_keys = [(r, c) for r, c, _ in world.served]
    assert len(served_keys) == len(set(served_keys))
    if all(x == "ok" for x in statuses):
        assert sorted(served_keys) == [("assist", (9, 2)), ("extinguish", (9, 4))]
    reported = sorted((s.request, s.cell, n) for n, r in zip(fleet.names, runners, strict=True)
                      for s in r.result.served if s.request in ("assist", "extinguish"))  # fmt: skip
    assert reported == sorted((r, c, n) for r, c, n in world.served)
    # both kept their global mission going: photo visited again and again by each
    # (liveness over 75 s a vehicle: 3 photos each for two; four share one photo cell, so
    # only "at least one"), and the static order kept on every vehicle's visits, whatever
    # its status, by the formula's definition (fleet_oracle)
    static = fleet.shared.static_label
    for r in runners:
        word = [static.get(v.cell) for v in r.result.visited]
        assert violates_photo_upload(word, "photo", "upload") is None, word
        if r.result.status == "ok":
            assert word.count("photo") >= (3 if n == 2 else 1)

    # the journal replays on a fresh planner, decision for decision (what rhtl replay does)
    meta = {"heuristic": "adaptive", "claim_ttl": "5.0", "livelock": "120.0", "aside_for": "5.0"}
    decided = [e for e in journal if e["kind"] == "decide"]
    assert len(decided) == sum(len(r.result.decisions) for r in runners)
    report = replay_journal(planner_for(fleet, meta), journal)
    assert report["ok"] and report["decisions"] == len(decided), report["first_difference"]
    # and it can tell: a window that showed something else gives another decision
    i = next(
        k
        for k, e in enumerate(journal)
        if e["kind"] == "decide" and e["decision"]["next_cell"] != e["cell"]
    )
    tampered = [dict(e) for e in journal]
    e = tampered[i]
    nxt = e["decision"]["next_cell"]
    e["sensed"] = [[x, y, "unsafe" if [x, y] == nxt else lab] for x, y, lab in e["sensed"]]
    bad = replay_journal(planner_for(fleet, meta), tampered)
    assert not bad["ok"] and bad["first_difference"]["entry"] <= i


def test_claim_message_carries_the_reservation_and_the_claims():
    from ground_station.cli_run_fleet import claim_message

    fleet = load_fleet(MISSIONS / "paper_fleet2.toml")
    planner = FleetPlanner(fleet)
    grid = fleet.shared.grid
    window = {c: "free" for c in grid.window((9, 4), (5, 5))} | {(9, 2): "assist"}
    fd = planner.decide("bravo", (9, 4), window, 12.0)
    msg = json.loads(json.dumps(claim_message(fd, 12.5)))
    assert msg["vehicle"] == "bravo" and msg["cell"] == [9, 4] and msg["t_s"] == 12.5
    assert msg["claims"] == [["assist", [9, 2]]]
    assert msg["next_cell"] == list(fd.next_cell)
