"""Fleet mission files: a single-vehicle file is a fleet of one, a fleet file gives each
vehicle its own start, sensing, altitude, formula, link and rigid body, and every error
names the file, the vehicle and the key."""

from __future__ import annotations

from pathlib import Path

import pytest

from rhtl.fleet import load_fleet, parse_fleet
from rhtl.mission import MissionError, load_mission

MISSIONS = Path(__file__).resolve().parents[2] / "missions"

BASE = """
[grid]
size = [8, 6]
[static]
photo = [[1, 1]]
upload = [[6, 4]]
[spec]
global = "[]<> photo && []<> upload"
avoid = ["unsafe"]
service = { assist = 0 }
[[dynamic]]
request = "unsafe"
cells = [[4, 4]]
"""


def vehicles(*entries: str) -> str:
    return BASE + "".join(f"[[vehicles]]\n{e}\n" for e in entries)


A = 'name = "alpha"\nstart = [0, 0]\nsensing = [3, 3]'
B = 'name = "bravo"\nstart = [7, 0]\nsensing = [5, 3]\naltitude_m = 1.5'


def test_single_vehicle_file_is_a_fleet_of_one_unchanged():
    fleet = load_fleet(MISSIONS / "paper.toml")
    assert not fleet.is_fleet and fleet.names == ("quad",)
    assert fleet.shared == load_mission(MISSIONS / "paper.toml")


def test_fleet_vehicles_share_the_world_and_keep_their_own_fields():
    text = vehicles(A, B + '\nglobal = "[]<> upload"\nlink = "udpin://0.0.0.0:14541"')
    fleet = parse_fleet(text, source="f.toml")
    assert fleet.is_fleet and fleet.names == ("alpha", "bravo")
    a, b = fleet.vehicles
    assert a.vehicle.start == (0, 0) and a.vehicle.sensing == (3, 3)
    assert b.vehicle.start == (7, 0) and b.vehicle.sensing == (5, 3)
    assert b.vehicle.altitude_m == 1.5 and a.vehicle.altitude_m == 1.0
    assert a.mission.spec.global_formula == "[]<> photo && []<> upload"
    assert b.mission.spec.global_formula == "[]<> upload"
    assert b.link == "udpin://0.0.0.0:14541" and a.link is None
    assert a.mission.grid == b.mission.grid and a.mission.dynamic == b.mission.dynamic
    assert a.mission.spec.avoid == b.mission.spec.avoid == ("unsafe",)


@pytest.mark.parametrize(
    ("text", "key", "what"),
    [
        (
            vehicles(A, 'name = "bravo"\nsensing = [3, 3]'),
            "[[vehicles]] #2 'bravo'.start",
            "missing",
        ),
        (
            vehicles(A, 'name = "bravo"\nstart = [9, 0]\nsensing = [3, 3]'),
            "[[vehicles]] #2 'bravo'.start",
            "",
        ),
        (
            vehicles(A, 'name = "bravo"\nstart = [5, 0]\nsensing = [4, 3]'),
            "[[vehicles]] #2 'bravo'.sensing",
            "odd",
        ),
        (
            vehicles(A, 'name = "alpha"\nstart = [5, 0]\nsensing = [3, 3]'),
            "[[vehicles]] #2 'alpha'.name",
            "twice",
        ),
        (
            vehicles(A, 'name = "bravo"\nstart = [0, 0]\nsensing = [3, 3]'),
            "[[vehicles]] #2 'bravo'.start",
            "also the start of [[vehicles]] #1 'alpha'",
        ),
        (
            vehicles(A, 'name = "br avo"\nstart = [5, 0]\nsensing = [3, 3]'),
            "[[vehicles]] #2.name",
            "letters",
        ),
        (vehicles(A, B + "\nspeed = 3"), "[[vehicles]] #2 'bravo'.speed", "unknown key"),
        (
            vehicles(A, B + '\nlink = "udp:1.2.3.4"'),
            "[[vehicles]] #2 'bravo'.link",
            "autopilot URL",
        ),
        (
            vehicles(A, B + '\nmocap = "vicon://10.0.0.5"'),
            "[[vehicles]] #2 'bravo'.mocap",
            "rigid body",
        ),
        (
            vehicles(
                A + '\nlink = "udpin://0.0.0.0:14541"', B + '\nlink = "udpin://0.0.0.0:14541"'
            ),
            "[[vehicles]] #2 'bravo'.link",
            "also the link of [[vehicles]] #1 'alpha'",
        ),
        (
            vehicles(A, 'name = "bravo"\nstart = [4, 4]\nsensing = [3, 3]'),
            "[[dynamic]] #1.cells",
            "from the start of [[vehicles]] #2 'bravo'",
        ),
        (vehicles(A, B + "\nglobal = 3"), "[[vehicles]] #2 'bravo'.global", "LTL formula"),
        (
            BASE.replace('global = "[]<> photo && []<> upload"\n', "") + f"[[vehicles]]\n{A}\n",
            "[[vehicles]] #1 'alpha'.global",
            "no global formula",
        ),
        (
            BASE + "[vehicle]\nstart = [0, 0]\nsensing = [3, 3]\n" + f"[[vehicles]]\n{A}\n",
            "[vehicle]",
            "remove",
        ),
        ("vehicles = []\n" + BASE, "[[vehicles]]", "non-empty"),
    ],
)
def test_every_error_names_the_vehicle_and_the_key(text, key, what):
    with pytest.raises(MissionError) as err:
        parse_fleet(text, source="fleet.toml")
    msg = str(err.value)
    assert msg.startswith(f"fleet.toml: {key}: "), msg
    assert what in msg


def test_shared_sections_are_still_checked():
    with pytest.raises(MissionError, match=r"fleet.toml: \[grid\].size"):
        parse_fleet(vehicles(A).replace("size = [8, 6]", "size = [0, 6]"), source="fleet.toml")


@pytest.mark.parametrize("name", ["paper_fleet2.toml", "paper_fleet4.toml"])
def test_shipped_fleet_missions_load(name):
    fleet = load_fleet(MISSIONS / name)
    paper = load_mission(MISSIONS / "paper.toml")
    assert fleet.is_fleet and len(fleet.vehicles) == int(name[-6])
    for v in fleet.vehicles:
        assert v.mission.grid == paper.grid and v.mission.dynamic == paper.dynamic
        assert v.mission.spec == paper.spec
