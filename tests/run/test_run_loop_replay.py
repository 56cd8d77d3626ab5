"""The online loop with fake parts (flight, vision, a simple deterministic controller),
recorded to MCAP, then replayed: every decision reproduced; a tampered recording or a
different controller yields the first difference."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from ground_station import cli_replay
from ground_station.mission_runner import (
    MissionRunner,
    ObservationBuffer,
    select_observation,
    sensed_window,
)
from ground_station.planner.controller import Decision
from ground_station.recording import MISSION_ATTACHMENT, RECORDING_NAME, RunRecorder
from ground_station.recording_reader import read_recording
from rhtl.clock import ManualClock
from rhtl.flight import CellReached
from rhtl.messages import CellObservation, MocapPose, Observation
from rhtl.mission import parse_mission
from rhtl.pose_stream import PoseStream

MISSION = """
name = "corridor"
[grid]
size = [7, 5]
cell_m = 1.0
[static]
photo = [[0, 2]]
upload = [[6, 2]]
[vehicle]
start = [0, 2]
sensing = [3, 3]
[spec]
global = "[]<> photo && []<> upload"
avoid = ["unsafe"]
service = { assist = 0 }
[[dynamic]]
request = "unsafe"
cells = [[3, 3]]
[[dynamic]]
request = "assist"
cells = [[2, 1]]
"""


def FakeDecision(cell, next_cell, target_cell, d_star, status, reason, serviced) -> Decision:
    return Decision(cell, next_cell, target_cell, d_star, status, reason, serviced, g_state="")


class ShuttleController:
    """Shuttles between photo and upload, steps around sensed unsafe cells, serves sensed
    assist first. Has memory (the current goal, the window it saw last), like the real one."""

    def __init__(self, mission, bias: int = 0) -> None:
        self.goals = [cells[0] for _, cells in mission.static]
        self.names = [name for name, _ in mission.static]
        self.goal = 0
        self.bias = bias
        self.previous: dict = {}

    def decide(self, cell, sensed):
        serviced: list[str] = []
        if cell == self.goals[self.goal]:
            serviced.append(self.names[self.goal])
            self.goal = (self.goal + 1) % len(self.goals)
        # like the real planner: served by being there, seen now or on the way in
        if "assist" in (sensed.get(cell), self.previous.get(cell)):
            serviced.append("assist")
        self.previous = {c: lab for c, lab in sensed.items() if c != cell}
        assists = sorted(c for c, lab in self.previous.items() if lab == "assist")
        target = assists[0] if assists else self.goals[self.goal]
        options = [(cell[0] + dx, cell[1] + dy) for dx, dy in ((1, 0), (-1, 0), (0, 1), (0, -1))]
        options = [c for c in options if c in sensed and sensed[c] not in ("unsafe", "unknown")]
        best = min(
            options, key=lambda c: (abs(c[0] - target[0]) + abs(c[1] - target[1]) + self.bias, c)
        )
        d = abs(best[0] - target[0]) + abs(best[1] - target[1])
        return FakeDecision(cell, best, target, float(d), "ok", "", tuple(serviced))


class FakeWorld:
    """Flight + camera: flying moves the mocap pose to the target's centre over 1 s of clock
    time, and the 'camera' then reports the window from the floor truth. Like the SITL, a
    service request is cleared from the floor as soon as the vehicle enters its cell, so
    the controller must count it from what it saw before arriving."""

    def __init__(self, mission, clock, poses, observations, recorder) -> None:
        self.mission, self.clock, self.poses, self.obs, self.recorder = (
            mission,
            clock,
            poses,
            observations,
            recorder,
        )
        self.truth = {c: d.request for d in mission.dynamic for c in d.cells}
        self.cell = mission.vehicle.start
        self.seq = 0
        self.flown: list[tuple[int, int]] = []
        self.landed = False

    def _sense(self) -> None:
        self.clock.advance(0.05)
        t = self.clock.now_s()
        g = self.mission.grid
        x, y = g.center_enu_m(self.cell)
        pose = MocapPose(
            t_s=t, pos_enu_m=(x + 0.01 * self.seq % 3, y, 1.0), quat_enu_flu_wxyz=(1, 0, 0, 0)
        )
        self.poses.on_pose(pose)
        self.recorder.write_pose(pose)
        cells = tuple(
            CellObservation(c, self.truth.get(c, "free"), 0.95)
            for c in g.window(self.cell, self.mission.vehicle.sensing)
        )
        obs = Observation(t_s=t, frame_seq=self.seq, vehicle_cell=self.cell, cells=cells)
        self.seq += 1
        self.obs.on_observation(obs)
        self.recorder.write_observation(obs)

    def take_off(self):
        self._sense()
        return CellReached(self.cell, self.clock.now_s())

    def hold(self, duration_s):
        pass

    def fly_to(self, cell, target=None):
        assert abs(cell[0] - self.cell[0]) + abs(cell[1] - self.cell[1]) == 1
        self.clock.advance(1.0)
        self.cell = cell
        self.flown.append(cell)
        if self.truth.get(cell) == "assist":
            self.truth.pop(cell)
        self._sense()
        return type("Reached", (), {"cell": cell, "t_s": self.clock.now_s()})()

    def land(self):
        self.landed = True


@pytest.fixture
def mission():
    return parse_mission(MISSION, source="corridor.toml")


def _fly(tmp_path: Path, mission, duration_s: float = 25.0, scene: bool = False, batch: int = 0):
    clock = ManualClock()
    recorder = RunRecorder(
        tmp_path / RECORDING_NAME,
        clock,
        mission=mission if scene else None,
        flush_wall_s=0.0 if batch else 0.25,
    )
    if batch:  # small batches, each flushed: many small chunks
        recorder.batch = batch
    recorder.attach(MISSION_ATTACHMENT, MISSION.encode())
    recorder.add_metadata("run", {"heuristic": "adaptive"})
    poses, obs = PoseStream(keep=200_000), ObservationBuffer()
    world = FakeWorld(mission, clock, poses, obs, recorder)
    runner = MissionRunner(
        mission,
        ShuttleController(mission),
        world,
        poses,
        obs,
        clock,
        duration_s=duration_s,
        on_decision=recorder.write_decision,
    )
    result = runner.run()
    recorder.close()
    return result, world


def test_window_and_sensing_rules(mission) -> None:
    assert mission.grid.window((0, 0), (3, 3)) == ((0, 0), (0, 1), (1, 0), (1, 1))
    assert mission.grid.window((5, 3), (3, 3)) == tuple(
        (x, y) for x in (4, 5, 6) for y in (2, 3, 4)
    )
    assert mission.grid.window((6, 4), (5, 5)) == tuple(
        (x, y) for x in (4, 5, 6) for y in (2, 3, 4)
    )
    obs = Observation(
        1.0,
        0,
        (0, 2),
        (
            CellObservation((0, 2), "photo", 1.0),
            CellObservation((1, 2), "fire", 1.0),
            CellObservation((1, 1), "assist", 1.0),
        ),
    )
    sensed = sensed_window(mission, (0, 2), obs)
    assert sensed[(0, 2)] == "free"  # static colour is not a dynamic request
    assert sensed[(1, 2)] == "unknown"  # not a request of this mission
    assert sensed[(1, 1)] == "assist"
    assert sensed[(0, 1)] == "unknown"  # not observed
    early = Observation(0.5, 1, (0, 2), ())
    elsewhere = Observation(2.0, 2, (1, 2), ())
    assert select_observation([early, obs, elsewhere], after_t_s=0.8, cell=(0, 2)) is obs
    blind = Observation(3.0, 3, None, ())  # vision could not place this frame
    assert select_observation([obs, blind], after_t_s=0.8, cell=(0, 2)) is obs


def test_loop_flies_serves_and_avoids(tmp_path: Path, mission) -> None:
    result, world = _fly(tmp_path, mission)
    assert result.status == "ok" and world.landed
    assert (3, 3) not in world.flown  # never into the unsafe cell
    names = [s.request for s in result.served]
    assert names[0] == "photo" and "assist" in names and "upload" in names
    assert names.index("assist") < names.index("upload")
    assert [v.cell for v in result.visited][1:] == world.flown
    assert len(result.planner_ms) == len(result.decisions)


def test_replay_reproduces_every_decision(tmp_path: Path, mission) -> None:
    result, _ = _fly(tmp_path, mission)
    rec = read_recording(tmp_path)
    report = cli_replay.replay_decisions(mission, rec, ShuttleController(mission))
    assert report.ok and report.reproduced == len(result.decisions) > 10


def test_replay_reports_a_different_controller(tmp_path: Path, mission) -> None:
    _fly(tmp_path, mission)
    rec = read_recording(tmp_path)

    class Detour(ShuttleController):
        def decide(self, cell, sensed):
            d = super().decide(cell, sensed)
            if cell == (4, 2):  # a different choice at one cell
                return FakeDecision(
                    d.cell, (4, 3), d.target_cell, d.d_star, d.status, d.reason, d.serviced
                )
            return d

    report = cli_replay.replay_decisions(mission, rec, Detour(mission))
    assert not report.ok
    assert report.first_difference["field"] == "next_cell"
    assert report.first_difference["replayed"] == [4, 3]
    assert report.reproduced == report.first_difference["step"]


def test_replay_cli_with_tampered_observation(tmp_path: Path, mission, capsys) -> None:
    _fly(tmp_path, mission)

    def factory(m, heuristic):
        assert heuristic == "adaptive"
        return ShuttleController(m)

    assert cli_replay.run_replay(tmp_path, controller_factory=factory) == 0
    assert json.loads(capsys.readouterr().out)["ok"] is True
    # rewrite the recording with one observation changed: the replay must notice
    rec = read_recording(tmp_path)
    clock = ManualClock()
    other = tmp_path / "tampered"
    other.mkdir()
    w = RunRecorder(other / RECORDING_NAME, clock)
    w.attach(MISSION_ATTACHMENT, MISSION.encode())
    for p in rec.poses:
        w.write_pose(p)
    for o in rec.observations:
        if o.frame_seq == 3:
            o = Observation(
                o.t_s,
                o.frame_seq,
                o.vehicle_cell,
                tuple(CellObservation(c.cell, "unsafe", 1.0) for c in o.cells),
            )
        w.write_observation(o)
    for d in rec.decisions:
        w.write_decision(d)
    w.close()
    assert cli_replay.run_replay(other, controller_factory=factory) == 1
    doc = json.loads(capsys.readouterr().out)
    assert doc["first_difference"]["step"] == 3
    assert doc["first_difference"]["field"] == "input sensed window"


def test_replay_bad_input(tmp_path: Path, capsys) -> None:
    assert cli_replay.main([str(tmp_path / "nowhere")]) == 2
    assert "no such recording" in capsys.readouterr().err


def test_a_recording_from_before_foxglove_sdk_still_replays(
    tmp_path: Path, mission, capsys
) -> None:
    """The format the mcap JSON writer wrote (no time metadata, mission seconds as log time,
    JSON poses with their exact t_s, topics without a leading '/'), written here with
    ``mcap``'s own writer from a new recording's content."""
    from mcap.writer import Writer

    new = tmp_path / "new"
    new.mkdir()
    _fly(new, mission)
    rec = read_recording(new)
    old = tmp_path / "old"
    old.mkdir()
    with open(old / RECORDING_NAME, "wb") as f:
        w = Writer(f)
        w.start(profile="", library="rhtl")
        sid = w.register_schema(name="rhtl.Json", encoding="jsonschema", data=b'{"type":"object"}')
        ch = {
            t: w.register_channel(topic=t, message_encoding="json", schema_id=sid)
            for t in (
                "rhtl/quad/mocap/pose",
                "rhtl/quad/vision/observation",
                "rhtl/quad/planner/decision",
            )
        }

        def put(topic: str, t_s: float, data: bytes) -> None:
            w.add_message(
                ch[topic], log_time=round(t_s * 1e9), data=data, publish_time=round(t_s * 1e9)
            )

        for p in rec.poses:
            x, y, z = p.pos_enu_m
            qw, qx, qy, qz = p.quat_enu_flu_wxyz
            doc = {"pose": {"position": {"x": x, "y": y, "z": z},
                            "orientation": {"x": qx, "y": qy, "z": qz, "w": qw}},
                   "seq": p.seq, "t_s": p.t_s}  # fmt: skip
            put("rhtl/quad/mocap/pose", p.t_s, json.dumps(doc).encode())
        for o in rec.observations:
            put("rhtl/quad/vision/observation", o.t_s, o.to_bytes())
        for d in rec.decisions:
            put("rhtl/quad/planner/decision", d["t_s"], json.dumps(d).encode())
        w.add_attachment(
            create_time=0,
            log_time=0,
            name=MISSION_ATTACHMENT,
            media_type="text/plain",
            data=MISSION.encode(),
        )
        w.finish()
    back = read_recording(old)
    assert len(back.decisions) == len(rec.decisions) > 5 and len(back.poses) == len(rec.poses)
    assert cli_replay.run_replay(old, controller_factory=lambda m, h: ShuttleController(m)) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["ok"] and report["reproduced"] == len(rec.decisions)


def test_replay_plot_path_ends_where_the_vehicle_ended() -> None:
    """The last decision sent the vehicle on; motion capture saw it arrive: the cell path
    (and its end marker) ends there, not one cell short."""
    decisions = [
        {"input_cell": [0, 0], "next_cell": [1, 0]},
        {"input_cell": [1, 0], "next_cell": [2, 0]},
    ]
    assert cli_replay.visited_cells(decisions, last_cell=(2, 0)) == [(0, 0), (1, 0), (2, 0)]
    # it landed before getting there: the path ends where it was
    assert cli_replay.visited_cells(decisions, last_cell=(1, 0)) == [(0, 0), (1, 0)]
