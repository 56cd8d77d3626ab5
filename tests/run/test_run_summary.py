"""summary.json: violations and distance to avoidance cells from a track, the static word,
percentiles, and the avoidance timeline from ground truth or from the mission file."""

from __future__ import annotations

import math

import pytest

from ground_station.run_summary import (
    AvoidTimeline,
    Deferral,
    Served,
    Visit,
    avoid_timeline_from_floor,
    avoid_timeline_from_mission,
    build_summary,
    deferred_summary,
    percentiles_ms,
    track_safety,
)
from rhtl.messages import FloorTruth, MocapPose
from rhtl.mission import parse_mission

MISSION = """
[grid]
size = [6, 6]
cell_m = 1.0
[static]
photo = [[0, 0]]
upload = [[5, 5]]
[vehicle]
start = [0, 0]
sensing = [3, 3]
[spec]
global = "[]<> photo && []<> upload"
avoid = ["unsafe"]
service = { assist = 0 }
[[dynamic]]
request = "unsafe"
cells = [[2, 2]]
[[dynamic]]
request = "unsafe"
cells = [[4, 4]]
appear = { at_s = 10.0 }
[[dynamic]]
request = "unsafe"
cells = [[1, 4]]
appear = { after_visit = [0, 3] }
[[dynamic]]
request = "assist"
cells = [[3, 0]]
"""


def _p(t: float, x: float, y: float) -> MocapPose:
    return MocapPose(t_s=t, pos_enu_m=(x, y, 1.0), quat_enu_flu_wxyz=(1.0, 0.0, 0.0, 0.0))


@pytest.fixture
def mission():
    return parse_mission(MISSION, source="test.toml")


def test_distance_to_cell(mission) -> None:
    g = mission.grid
    assert g.distance_to_cell_m((2, 2), 2.5, 2.5) == 0.0
    assert g.distance_to_cell_m((2, 2), 1.5, 2.5) == pytest.approx(0.5)
    assert g.distance_to_cell_m((2, 2), 1.0, 1.0) == pytest.approx(math.sqrt(2))


def test_track_entering_an_avoid_cell_is_a_violation(mission) -> None:
    timeline = AvoidTimeline(times_s=(0.0,), cells=(frozenset({(2, 2)}),))
    track = [
        _p(0.0, 0.5, 2.5),
        _p(1.0, 1.8, 2.5),
        _p(2.0, 2.2, 2.5),
        _p(2.1, 2.3, 2.5),
        _p(3.0, 1.5, 2.5),
        _p(4.0, 2.1, 2.4),
    ]
    violations, min_d = track_safety(mission.grid, track, timeline)
    assert violations == [{"cell": [2, 2], "t_s": 2.0}, {"cell": [2, 2], "t_s": 4.0}]
    assert min_d == 0.0


def test_safe_track_reports_its_closest_approach(mission) -> None:
    timeline = AvoidTimeline(times_s=(0.0,), cells=(frozenset({(2, 2)}),))
    track = [_p(0.0, 0.5, 0.5), _p(1.0, 1.5, 2.5), _p(2.0, 1.9, 2.9)]
    violations, min_d = track_safety(mission.grid, track, timeline)
    assert violations == []
    assert min_d == pytest.approx(0.1)


def test_cells_are_only_unsafe_while_they_show_it(mission) -> None:
    floor = [FloorTruth(0.0, ()), FloorTruth(5.0, (((2, 2), "unsafe"), ((3, 0), "assist")))]
    timeline = avoid_timeline_from_floor(floor, mission.spec.avoid)
    assert timeline.at(1.0) == frozenset()
    assert timeline.at(6.0) == frozenset({(2, 2)})
    violations, _ = track_safety(mission.grid, [_p(1.0, 2.5, 2.5), _p(6.0, 3.5, 0.5)], timeline)
    assert violations == []  # in (2,2) before it was unsafe; (3,0) is assist, not avoided


def test_timeline_from_mission_triggers(mission) -> None:
    visited = [Visit((0, 0), 0.0), Visit((0, 3), 20.0)]
    tl = avoid_timeline_from_mission(mission, visited, t0_s=2.0)
    assert tl.at(0.0) == {(2, 2)}
    assert tl.at(12.5) == {(2, 2), (4, 4)}
    assert tl.at(20.0) == {(2, 2), (4, 4), (1, 4)}
    assert avoid_timeline_from_mission(mission, visited[:1]).ever == {(2, 2), (4, 4)}


def test_percentiles() -> None:
    assert percentiles_ms([]) == {"p50": None, "p99": None, "max": None}
    vals = [float(i) for i in range(1, 101)]
    assert percentiles_ms(vals) == {"p50": 50.0, "p99": 99.0, "max": 100.0}


def test_summary_fields(mission) -> None:
    served = [
        Served("photo", (0, 0), 1.0),
        Served("assist", (3, 0), 4.0),
        Served("upload", (5, 5), 9.0),
    ]
    doc = build_summary(
        mission=mission,
        served=served,
        visited=[Visit((0, 0), 1.0), Visit((1, 0), 2.0)],
        track=[_p(1.0, 0.5, 0.5)],
        timeline=AvoidTimeline((0.0,), (frozenset({(2, 2)}),)),
        planner_ms=[0.5, 0.7],
        setpoint_hz=50.0,
        failsafes=[],
        wall_s=3.0,
        sim_s=9.0,
        status="ok",
    )
    for key in (
        "served",
        "static_word",
        "visited",
        "violations",
        "min_distance_to_avoid_m",
        "planner_ms",
        "setpoint_hz",
        "failsafes",
        "wall_s",
        "sim_s",
    ):
        assert key in doc
    assert doc["static_word"] == ["photo", "upload"]
    assert doc["served"][1] == {"request": "assist", "cell": [3, 0], "t_s": 4.0}
    assert doc["visited"] == [{"cell": [0, 0], "t_s": 1.0}, {"cell": [1, 0], "t_s": 2.0}]
    assert doc["min_distance_to_avoid_m"] == pytest.approx(math.hypot(1.5, 1.5), abs=1e-3)
    assert doc["deferred"] == []


def test_deferred_summary_one_entry_per_request_and_cell() -> None:
    deferred = [
        Deferral("assist", (2, 4), "walled in: first", 3.0),
        Deferral("extinguish", (5, 5), "in the way", 3.0),
        Deferral("assist", (2, 4), "walled in: later", 5.0),
    ]
    served = [Served("extinguish", (5, 5), 7.0), Served("assist", (2, 4), 2.0)]
    assert deferred_summary(deferred, served) == [
        {
            "request": "assist",
            "cell": [2, 4],
            "first_t_s": 3.0,
            "why": "walled in: later",
            "last_t_s": 5.0,
            "decisions": 2,
            "served_after": False,  # served before it was deferred, not after
        },
        {
            "request": "extinguish",
            "cell": [5, 5],
            "first_t_s": 3.0,
            "why": "in the way",
            "last_t_s": 3.0,
            "decisions": 1,
            "served_after": True,
        },
    ]
