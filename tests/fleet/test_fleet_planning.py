"""A fleet on the grid: shared observations, served once, separation, deadlock handled.
The run checks come from tests/fleet/fleet_oracle.py (positions, floor truth and the
operators' definitions), not from the planner."""

from __future__ import annotations

import random
from pathlib import Path

import pytest
from fleet_oracle import check_formula, run_and_check

from ground_station.planner.claims import ClaimBook
from ground_station.planner.fleet_planner import FleetPlanner
from ground_station.planner.separation import WaitGraph, step_aside
from rhtl.fleet import load_fleet, parse_fleet

MISSIONS = Path(__file__).resolve().parents[2] / "missions"


# ----------------------------------------------------------------------------- claims
def test_earliest_claim_wins_then_nearest_then_name():
    book = ClaimBook(ttl=3)
    key = ("assist", (4, 4))
    assert book.claim(key, "bravo", 5, 3)
    assert not book.claim(key, "alpha", 6, 1)  # later, however near
    assert book.claim(key, "alpha", 5, 1)  # same stamp, nearer
    assert not book.claim(key, "charlie", 5, 1)  # same stamp, same distance, later name
    assert book.claim(key, "aaron", 5, 1)
    assert book.holder(key, 5) == "aaron"


def test_a_claim_not_renewed_expires_and_a_released_one_is_free():
    book = ClaimBook(ttl=2)
    key = ("assist", (1, 1))
    book.claim(key, "alpha", 0, 2)
    assert book.masked("bravo", [key], 2) == {key}
    assert book.holder(key, 3) is None  # alpha stopped renewing
    assert book.claim(key, "bravo", 3, 1)
    book.release(key, "alpha")  # not alpha's any more: nothing happens
    assert book.holder(key, 3) == "bravo"
    book.release(key, "bravo")
    assert book.holder(key, 3) is None


def test_served_is_gone_for_all_until_seen_cleared():
    book = ClaimBook(ttl=2)
    key = ("assist", (1, 1))
    book.claim(key, "alpha", 0, 0)
    assert book.serve(key, "alpha", 0)
    assert not book.serve(key, "bravo", 1)  # twice: refused, reported
    assert book.masked("alpha", [key], 1) == {key} and book.masked("bravo", [key], 1) == {key}
    assert not book.claim(key, "bravo", 1, 1)
    book.seen({(1, 1): "unknown"})
    assert book.is_served(key)
    book.seen({(1, 1): "free"})
    assert not book.is_served(key)  # a request seen there now is a new one
    assert book.served_log == [("assist", (1, 1), "alpha", 0)]


# ----------------------------------------------------------------------------- separation
def test_deadlock_needs_a_closed_set_of_waiting_vehicles():
    w = WaitGraph(patience=2, priority={"a": 0, "b": 1, "c": 2})
    for _ in range(2):
        w.record("a", frozenset({"b"}))
        w.record("b", frozenset({"a", "c"}))
    assert w.deadlock_of("a") == ()  # c is not waiting: it may move away
    w.record("c", frozenset({"b"}))
    w.record("c", frozenset({"b"}))
    assert w.deadlock_of("a") == ("a", "b", "c")
    assert w.give_way_order(("a", "b", "c")) == ("c", "b", "a")
    w.record("b", frozenset())
    assert w.deadlock_of("a") == ()


def test_step_aside_goes_farthest_from_the_others_and_only_where_allowed():
    assert step_aside((2, 2), [(3, 2)], lambda c: True) == (1, 2)
    assert step_aside((2, 2), [(3, 2)], lambda c: c[1] == 3) == (2, 3)
    assert step_aside((2, 2), [(3, 2)], lambda c: False) is None


# ----------------------------------------------------------------------------- whole runs
PAPER_FORMULA = "[]<> photo && [](photo -> (photo U (!photo U upload)))"


@pytest.mark.parametrize("n", [2, 4])
def test_paper_fleet_long_run(n):
    fleet = load_fleet(MISSIONS / f"paper_fleet{n}.toml")
    run = run_and_check(fleet, 400)
    assert run.status == "ok", run.reason
    for v, word in run.words.items():
        assert check_formula(PAPER_FORMULA, word, min_visits=8) is None, (v, word)
    # the fire and the survivor, each served exactly once, by one vehicle
    assert sorted((r, c) for r, c, _, _ in run.served) == [
        ("assist", (9, 2)),
        ("extinguish", (9, 4)),
    ]
    assert run.min_separation is not None and run.min_separation >= 1


def test_shared_observations_reach_every_known_map():
    fleet = load_fleet(MISSIONS / "paper_fleet2.toml")
    planner = FleetPlanner(fleet)
    wall = {(3, 7): "unsafe", (4, 7): "unsafe"}
    window = {c: "free" for c in fleet.shared.grid.window((4, 6), (5, 5))} | wall
    planner.decide("alpha", (4, 6), window, 0.0)
    bravo = planner.controllers["bravo"].metric
    assert set(wall) <= bravo.avoid_cells  # bravo never saw them
    paper = FleetPlanner(fleet, "manhattan")
    paper.decide("alpha", (4, 6), window, 0.0)
    assert not hasattr(paper.controllers["bravo"].metric, "avoid_cells")


def _two_see_one_request() -> str:
    return """
[grid]
size = [9, 5]
[static]
pa = [[0, 2]]
pb = [[8, 2]]
[spec]
global = "[]<> pa && []<> pb"
service = { assist = 0 }
[[dynamic]]
request = "assist"
cells = [[7, 4]]
[[vehicles]]
name = "alpha"
start = [5, 4]
sensing = [5, 5]
[[vehicles]]
name = "bravo"
start = [6, 2]
sensing = [5, 5]
"""


def test_two_same_stamp_claims_the_name_breaks_the_tie():
    fleet = parse_fleet(
        _two_see_one_request()
        .replace("[7, 4]", "[4, 0]")
        .replace("start = [5, 4]", "start = [2, 2]")
    )
    planner = FleetPlanner(fleet)
    floor = {c: "free" for c in fleet.shared.grid.cells()} | {(4, 0): "assist"}
    grid = fleet.shared.grid
    b = planner.decide("bravo", (6, 2), {c: floor[c] for c in grid.window((6, 2), (5, 5))}, 0.0)
    a = planner.decide("alpha", (2, 2), {c: floor[c] for c in grid.window((2, 2), (5, 5))}, 0.0)
    # bravo saw it first within the same stamp, but alpha is as near (4) and first by name
    assert b.claims == (("assist", (4, 0)),) and a.claims == (("assist", (4, 0)),)
    assert planner.book.holder(("assist", (4, 0)), 0.0) == "alpha"


def test_a_request_both_see_is_claimed_by_one_and_left_out_by_the_other():
    fleet = parse_fleet(_two_see_one_request())
    planner = FleetPlanner(fleet)
    floor = {c: "free" for c in fleet.shared.grid.cells()} | {(7, 4): "assist"}

    def window(cell):
        return {c: floor[c] for c in fleet.shared.grid.window(cell, (5, 5))}

    a = planner.decide("alpha", (5, 4), window((5, 4)), 0.0)
    b = planner.decide("bravo", (6, 2), window((6, 2)), 0.0)
    # same stamp: the nearer one (alpha, 2 cells; bravo 3) holds it
    assert a.claims == (("assist", (7, 4)),) and b.claims == ()
    assert b.masked == (("assist", (7, 4)),)
    # bravo decides as a lone vehicle that cannot see the cell, not as one that must serve it
    from ground_station.planner.controller import RecedingHorizonController

    bravo = fleet.vehicle("bravo").mission
    blind = RecedingHorizonController(bravo, no_reentry=True).decide(
        (6, 2), window((6, 2)) | {(7, 4): "unknown"}, blocked=a.decision_cells
    )
    serving = RecedingHorizonController(bravo, no_reentry=True).decide(
        (6, 2), window((6, 2)), blocked=a.decision_cells
    )
    assert blind.next_cell != serving.next_cell  # the test can tell the two apart
    assert b.next_cell == blind.next_cell
    run = run_and_check(fleet, 200)
    assert run.status == "ok", run.reason
    assert [(r, c, v) for r, c, v, _ in run.served] == [("assist", (7, 4), "alpha")]


def corridor(pocket: bool) -> str:
    walls = [[x, 0] for x in range(9)] + [[x, 2] for x in range(9) if not (pocket and x == 4)]
    return f"""
[grid]
size = [9, 3]
[static]
pa = [[0, 1]]
pb = [[8, 1]]
[spec]
global = "[]<> pa && []<> pb"
avoid = ["unsafe"]
[[dynamic]]
request = "unsafe"
cells = {walls}
[[vehicles]]
name = "alpha"
start = [2, 1]
sensing = [3, 3]
[[vehicles]]
name = "bravo"
start = [6, 1]
sensing = [3, 3]
"""


def test_a_corridor_without_room_to_pass_is_reported_never_collided_in():
    run = run_and_check(parse_fleet(corridor(pocket=False)), 300)
    assert run.status == "deadlock", (run.status, run.reason)
    assert run.steps < 300


def test_a_pocket_lets_one_vehicle_step_aside_for_the_other():
    run = run_and_check(parse_fleet(corridor(pocket=True)), 300)
    assert run.gave_way >= 1
    # they passed each other: each reached the far end at least once
    assert "pb" in run.words["alpha"] and "pa" in run.words["bravo"]


# ----------------------------------------------------------------------------- random worlds
SHAPES = [
    "[]<> {a} && []<> {b}",
    "[]<> {a} && []({a} -> ({a} U (!{a} U {b})))",
    "[]<> {a} && []<> {b} && [] !{c}",
]


def random_fleet(rng: random.Random, n: int) -> str:
    w, h = rng.randint(9, 13), rng.randint(9, 13)
    cells = [(x, y) for x in range(w) for y in range(h)]
    rng.shuffle(cells)
    static = {k: [cells.pop()] for k in ("pa", "pb", "pc")}
    starts = [cells.pop() for _ in range(n)]
    taken = {c for cs in static.values() for c in cs} | set(starts)
    walls: set = set()
    for _ in range(3):  # short straight wall segments, never closing a cell in
        x, y = rng.randrange(w), rng.randrange(h)
        dx, dy = rng.choice([(1, 0), (0, 1)])
        for i in range(rng.randint(2, 4)):
            c = (x + i * dx, y + i * dy)
            if 0 <= c[0] < w and 0 <= c[1] < h and c not in taken:
                walls.add(c)
    rest = [c for c in cells if c not in walls]
    shape = rng.choice(SHAPES)
    formulas = [shape.format(a="pa", b="pb", c="pc"), shape.format(a="pb", b="pa", c="pc")]
    lines = [
        f"[grid]\nsize = [{w}, {h}]",
        "[static]",
        *(f"{k} = {[list(c) for c in cs]}" for k, cs in static.items()),
        '[spec]\nglobal = "'
        + formulas[0]
        + '"\navoid = ["unsafe"]\nservice = { assist = 0, extinguish = 1 }',
    ]
    if walls:
        lines.append(f'[[dynamic]]\nrequest = "unsafe"\ncells = {[list(c) for c in sorted(walls)]}')
    for _ in range(rng.randint(1, 4)):
        req = rng.choice(["assist", "extinguish"])
        trig = rng.choice(["", f"appear = {{ at_step = {rng.randint(0, 80)} }}"])
        lines.append(f'[[dynamic]]\nrequest = "{req}"\ncells = [{list(rest.pop())}]\n{trig}')
    for i, s in enumerate(starts):
        own = f'\nglobal = "{formulas[1]}"' if i % 2 else ""
        lines.append(f'[[vehicles]]\nname = "v{i}"\nstart = {list(s)}\nsensing = [5, 5]{own}')
    return "\n".join(lines) + "\n"


# Random worlds have 1-wide corridors between wall segments; two vehicles meeting head-on
# in one are not always untangled by stepping aside (docs/architecture.md, "A fleet"):
# such a run must be *reported* (deadlock) and safe to the end, never collide or hide.
# The share of runs that go the whole way is the planner's current quality, measured:
# 2 vehicles 11/12, 4 vehicles 5/12 on these seeds.
MIN_OK = {2: 10, 4: 5}


@pytest.mark.parametrize("n", [2, 4])
def test_random_worlds_long_runs(n):
    rng = random.Random(1600 + n)
    outcomes: dict[str, int] = {}
    checked = 0
    for _ in range(12):
        fleet = parse_fleet(random_fleet(rng, n))
        run = run_and_check(fleet, 300)  # every safety property, whatever the outcome
        outcomes[run.status] = outcomes.get(run.status, 0) + 1
        ok = run.status == "ok"
        if not ok:
            assert run.status in ("deadlock", "stuck", "aborted") and run.reason
        checked += ok
        for v in fleet.vehicles:  # the safety parts hold on every prefix, liveness on ok runs
            word = run.words[v.name]
            problem = check_formula(v.mission.spec.global_formula, word, min_visits=4 if ok else 0)
            assert problem is None, (v.name, problem)
    assert checked >= MIN_OK[n], outcomes
