"""The paper's Sec. V-C story on missions/paper.toml, in both modes."""

from __future__ import annotations

from pathlib import Path

import pytest
from planner_run import run_grid

from rhtl.mission import load_mission

PAPER = Path(__file__).resolve().parents[2] / "missions" / "paper.toml"

# c3,1 north to c3,6, blocked north, east to c5,6, then on to the upload at c9,7
FIRST_LEG = [
    (3, 1),
    (3, 2),
    (3, 3),
    (3, 4),
    (3, 5),
    (3, 6),
    (4, 6),
    (5, 6),
    (5, 7),
    (6, 7),
    (7, 7),
    (8, 7),
    (9, 7),
]
# leaving c9,7 the fire at c9,4 is seen first; at c8,4 the survivor at c9,2 comes into view
RETURN_LEG = [(8, 7), (8, 6), (8, 5), (8, 4), (8, 3), (8, 2), (9, 2), (9, 3), (9, 4)]


@pytest.fixture(scope="module")
def mission():
    return load_mission(PAPER)


@pytest.mark.parametrize("heuristic", ["manhattan", "adaptive"])
def test_story_path_and_service_order(mission, heuristic):
    run = run_grid(mission, heuristic, 40)
    assert all(d.status == "ok" for d in run.decisions)
    cells = run.cells
    assert cells[: len(FIRST_LEG)] == FIRST_LEG
    assert cells[len(FIRST_LEG) : len(FIRST_LEG) + len(RETURN_LEG)] == RETURN_LEG
    # the fire is sensed (not the survivor) on the way south; the survivor first at c8,4
    k84 = cells.index((8, 4))
    first_fire = min(k for k, s in enumerate(run.sensed) if "extinguish" in s.values())
    first_assist = min(k for k, s in enumerate(run.sensed) if "assist" in s.values())
    assert first_fire < first_assist == k84
    services = [r for _, r in run.serviced]
    assert services[:5] == ["photo", "upload", "assist", "extinguish", "photo"]
    # back to the photo at c3,1 after extinguishing
    k_ext = next(k for k, r in run.serviced if r == "extinguish")
    assert cells[k_ext:].index((3, 1)) > 0


def test_paper_mode_switches_target_at_c5_6(mission):
    run = run_grid(mission, "manhattan", 13)
    targets = {d.cell: d.target_cell for d in run.decisions}
    for c in [(3, 1), (3, 2), (3, 3), (3, 4), (3, 5), (3, 6), (4, 6)]:
        assert targets[c] == (5, 10), c  # heading for the closer upload
    for c in [(5, 6), (5, 7), (7, 7), (8, 7)]:
        assert targets[c] == (9, 7), c  # switched at c5,6


def test_adaptive_mode_remembers_the_wall_on_the_second_lap(mission):
    run = run_grid(mission, "adaptive", 60)
    second_photo = [k for k, r in run.serviced if r == "photo"][1]
    assert run.decisions[second_photo].target_cell == (9, 7)
    paper = run_grid(mission, "manhattan", 60)
    second_photo_p = [k for k, r in paper.serviced if r == "photo"][1]
    assert paper.decisions[second_photo_p].target_cell == (5, 10)  # the paper forgets
