"""The SITL's projected floor (sitl.floor): appearances, services, refusals."""

from __future__ import annotations

import pytest

from rhtl.mission import Mission
from sitl.floor import Floor, FloorError
from vision.testing import paper_like_mission


@pytest.fixture
def mission() -> Mission:
    return paper_like_mission()


def centre(mission: Mission, cell: tuple[int, int], z: float = 1.0) -> tuple[float, float, float]:
    x, y = mission.grid.center_enu_m(cell)
    return (x, y, z)


def test_static_and_initial_dynamic_requests_are_shown(mission: Mission) -> None:
    floor = Floor(mission)
    assert floor.labels() == {
        (3, 1): "photo",
        (5, 10): "upload",
        (9, 7): "upload",
        (2, 7): "unsafe",
        (3, 7): "unsafe",
        (4, 7): "unsafe",
    }


def test_at_s_request_appears_at_its_time(mission: Mission) -> None:
    floor = Floor(mission)
    assert not floor.update(29.9, centre(mission, (3, 1)))
    assert (9, 2) not in floor.labels()
    assert floor.update(30.0, centre(mission, (3, 1)))
    assert floor.labels()[(9, 2)] == "assist"


def test_after_visit_needs_flight_altitude_and_appears_on_the_next_update(mission: Mission) -> None:
    floor = Floor(mission)
    floor.update(1.0, centre(mission, (9, 7), z=0.3))  # below half the altitude: no visit
    floor.update(1.1, centre(mission, (9, 7), z=0.3))
    assert (9, 4) not in floor.labels()
    assert not floor.update(2.0, centre(mission, (9, 7), z=0.8))  # the visit itself
    assert (9, 4) not in floor.labels()
    assert floor.update(2.1, centre(mission, (9, 6), z=1.0))
    assert floor.labels()[(9, 4)] == "extinguish"


def test_service_request_disappears_when_visited_and_avoidance_stays(mission: Mission) -> None:
    floor = Floor(mission)
    floor.update(31.0, centre(mission, (8, 2)))
    assert floor.labels()[(9, 2)] == "assist"
    floor.update(31.5, centre(mission, (9, 2), z=0.2))  # too low: not serviced
    assert floor.labels()[(9, 2)] == "assist"
    assert floor.update(32.0, centre(mission, (9, 2)))
    assert (9, 2) not in floor.labels()
    floor.update(33.0, centre(mission, (3, 7)))  # flying over an unsafe cell does not clear it
    assert floor.labels()[(3, 7)] == "unsafe"
    floor.update(40.0, centre(mission, (9, 2)))
    assert (9, 2) not in floor.labels()  # an entry appears once


def test_truth_message_lists_non_free_cells(mission: Mission) -> None:
    truth = Floor(mission).truth(1.5)
    assert truth.t_s == 1.5
    assert dict(truth.labels) == Floor(mission).labels()
    assert list(truth.labels) == sorted(truth.labels)


def test_at_step_trigger_is_refused_naming_the_entry() -> None:
    m = paper_like_mission(
        '[[dynamic]]\nrequest = "assist"\ncells = [[0, 0]]\nappear = { at_step = 4 }\n'
    )
    with pytest.raises(
        FloorError, match=r"\[\[dynamic\]\] #4 .*at_step = 4.*means nothing in flight"
    ):
        Floor(m)


def test_avoidance_wins_on_a_shared_cell() -> None:
    m = paper_like_mission('[[dynamic]]\nrequest = "assist"\ncells = [[3, 7]]\n')
    assert Floor(m).labels()[(3, 7)] == "unsafe"
