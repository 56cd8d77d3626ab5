"""A fleet run's summary never says ``ok`` about a vehicle that was not (issue 13, review).

Until this test, ``fleet_summary`` judged only the fleet-wide rules (a request served twice,
two vehicles in one cell, a collision): a vehicle flown through an unsafe cell, or landed by
a motion-capture failsafe, left the fleet ``ok``. The oracle for "entered an unsafe cell" is
the paper's definition evaluated on the track by hand (the cell is ``floor((x - x0) /
cell_m)``), not the summary's own ``track_safety``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

from ground_station.cli_run_fleet import fleet_summary
from ground_station.mission_runner import RunResult
from ground_station.run_summary import Visit
from rhtl.fleet import load_fleet
from rhtl.messages import MocapPose

FLEET = load_fleet(Path(__file__).resolve().parents[2] / "missions" / "paper_fleet2.toml")
UNSAFE = {tuple(c) for d in FLEET.shared.dynamic if d.request == "unsafe" for c in d.cells}


@dataclass
class Track:  # what fleet_summary reads of a PoseStream
    track: list[MocapPose] = field(default_factory=list)


def straight_track(a: tuple[int, int], b: tuple[int, int], t0_s: float = 1.0) -> Track:
    """Cell centre to cell centre at 1 m/s, 20 Hz, 1.2 m up."""
    g = FLEET.shared.grid
    (xa, ya), (xb, yb) = g.center_enu_m(a), g.center_enu_m(b)
    n = max(1, round(math.dist((xa, ya), (xb, yb)) * 20))
    return Track(
        [
            MocapPose(
                t0_s + k / 20,
                (xa + (xb - xa) * k / n, ya + (yb - ya) * k / n, 1.2),
                (1.0, 0.0, 0.0, 0.0),
                seq=k,
            )
            for k in range(n + 1)
        ]
    )


def unsafe_entries_by_hand(track: Track) -> list[tuple[int, int]]:
    g = FLEET.shared.grid
    out: list[tuple[int, int]] = []
    prev = None
    for p in track.track:
        cell = (
            math.floor((p.pos_enu_m[0] - g.origin_enu_m[0]) / g.cell_m),
            math.floor((p.pos_enu_m[1] - g.origin_enu_m[1]) / g.cell_m),
        )
        here = cell if cell in UNSAFE else None
        if here is not None and here != prev:
            out.append(here)
        prev = here
    return out


def results(**status: str) -> dict[str, RunResult]:
    out = {}
    for v in FLEET.names:
        r = RunResult(status=status.get(v, "ok"), t_takeoff_s=0.5)
        r.visited.append(Visit(FLEET.vehicle(v).mission.vehicle.start, 1.0))
        out[v] = r
    return out


def summarise(poses: dict[str, Track], res: dict[str, RunResult], failsafes=None) -> dict:
    return fleet_summary(FLEET, res, poses, [], None, "", 60.0, failsafes=failsafes)  # type: ignore[arg-type]


def test_a_vehicle_flown_through_an_unsafe_cell_makes_the_fleet_violated() -> None:
    alpha = straight_track((3, 6), (3, 9))  # north through (3,7) and (3,8), both unsafe
    bravo = straight_track((7, 1), (7, 3))
    assert unsafe_entries_by_hand(alpha) == [(3, 7), (3, 8)]  # each unsafe cell entered
    assert unsafe_entries_by_hand(bravo) == []
    s = summarise({"alpha": alpha, "bravo": bravo}, results())
    assert s["status"] == "violated", s
    a, b = s["vehicles"]["alpha"], s["vehicles"]["bravo"]
    entered = [tuple(v["cell"]) for v in a["violations"]]
    assert a["status"] == "violated" and entered == unsafe_entries_by_hand(alpha)
    assert a["min_distance_to_avoid_m"] == 0.0
    assert b["status"] == "ok" and b["violations"] == [] and b["min_distance_to_avoid_m"] > 0
    assert any("alpha entered avoidance cell [3, 7]" in v for v in s["violations"])


def test_a_vehicle_landed_by_a_failsafe_is_not_ok_and_neither_is_the_fleet() -> None:
    poses = {"alpha": straight_track((3, 1), (3, 3)), "bravo": straight_track((7, 1), (7, 3))}
    lost = {"kind": "mocap_lost", "t_s": 12.5, "detail": "motion capture stale for 510 ms"}
    s = summarise(poses, results(), failsafes={"bravo": [lost]})
    assert s["vehicles"]["alpha"]["status"] == "ok"
    bravo = s["vehicles"]["bravo"]
    assert bravo["status"] == "failsafe" and bravo["end"] == "mocap_lost", bravo
    assert bravo["failsafes"] == [lost]
    assert s["status"] == "failsafe" and "bravo: failsafe" in s["reason"], s


def test_a_clean_fleet_flight_is_ok() -> None:
    poses = {"alpha": straight_track((3, 1), (3, 3)), "bravo": straight_track((7, 1), (7, 3))}
    stale = {"kind": "mocap_stale", "t_s": 3.0, "detail": "a moment"}  # not terminal
    s = summarise(poses, results(), failsafes={"alpha": [stale]})
    assert s["status"] == "ok" and s["violations"] == [], s
    assert all(v["status"] == "ok" for v in s["vehicles"].values())


def test_a_vehicle_without_a_track_does_not_break_the_summary() -> None:
    s = summarise({"alpha": straight_track((3, 1), (3, 3))}, results(bravo="failed"))
    assert s["status"] == "failed" and s["vehicles"]["bravo"]["status"] == "failed", s
