"""Safety judged on the SITL's true position, not only on the motion-capture track.

An outside tester biased the motion capture during a flight (the SITL's ``mocap_jump``
fault from the control endpoint, grown slowly) and noted that violations were computed only
from the tracked positions, which the bias moves. The SITL knows where the vehicle is; its
floor now records every true entry into a cell that shows an avoidance request, and a run
is judged on those when the track shows none. The oracle is the cell arithmetic done by
hand on the paper mission's unsafe cells.
"""

from __future__ import annotations

import math
from pathlib import Path

from ground_station.run_outcome import judge_outcome, judged_violations
from rhtl.mission import load_mission
from sitl.floor import Floor

PAPER = load_mission(Path(__file__).resolve().parents[2] / "missions" / "paper.toml")
UNSAFE = {tuple(c) for d in PAPER.dynamic if d.request == "unsafe" for c in d.cells}


def _path(a: tuple[int, int], b: tuple[int, int], n: int = 200) -> list[tuple[float, float]]:
    g = PAPER.grid
    (xa, ya), (xb, yb) = g.center_enu_m(a), g.center_enu_m(b)
    return [(xa + (xb - xa) * k / n, ya + (yb - ya) * k / n) for k in range(n + 1)]


def _by_hand(points: list[tuple[float, float]]) -> list[tuple[int, int]]:
    out, prev = [], None
    for x, y in points:
        cell = (math.floor(x / PAPER.grid.cell_m), math.floor(y / PAPER.grid.cell_m))
        here = cell if cell in UNSAFE else None
        if here is not None and here != prev:
            out.append(here)
        prev = here
    return out


def test_the_floor_records_each_true_entry_into_an_unsafe_cell() -> None:
    floor = Floor(PAPER)
    points = _path((3, 6), (3, 9)) + _path((3, 9), (6, 9))  # north through (3,7),(3,8); east
    for k, (x, y) in enumerate(points):
        floor.update(0.02 * k, (x, y, 1.2))
    want = _by_hand(points)
    assert want == [(3, 7), (3, 8), (6, 9)]
    assert [tuple(e["cell"]) for e in floor.avoid_entries_of(0)] == want
    assert floor.avoid_entries_of(1) == []


def test_a_clean_path_has_no_true_entry() -> None:
    floor = Floor(PAPER)
    for k, (x, y) in enumerate(_path((3, 1), (3, 5))):
        floor.update(0.02 * k, (x, y, 1.2))
    assert floor.avoid_entries_of(0) == []


def test_a_run_whose_track_is_clean_but_truth_is_not_is_violated() -> None:
    truth = [{"cell": [3, 7], "t_s": 12.5}]
    judged = judged_violations([], truth)
    out = judge_outcome("ok", "", judged, [])
    assert out.status == "violated" and out.exit_code == 4
    assert "sitl truth" in out.reason and "[3, 7]" in out.reason
    # the track's own violations are what is reported when there are any
    track = [{"cell": [9, 6], "t_s": 30.0}]
    assert judged_violations(track, truth) == track
    assert judged_violations([], None) == [] and judge_outcome("ok", "", [], []).status == "ok"


def test_the_floor_keeps_the_smallest_true_margin_to_an_unsafe_cell() -> None:
    floor = Floor(PAPER)
    g = PAPER.grid
    x, y = g.center_enu_m((3, 6))  # (3, 7) is unsafe: 0.3 m north of the centre
    for k, dy in enumerate((0.0, 0.1, 0.25, 0.1)):
        floor.update(0.02 * k, (x, y + dy, 1.2))
    assert floor.min_avoid_distance_of(0) == 0.05  # by hand: 0.3 - 0.25
    assert floor.avoid_entries_of(0) == []
