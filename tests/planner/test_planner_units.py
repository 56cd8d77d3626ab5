"""Unit tests of the planner pieces: known map, T, G, Alg. 1, Alg. 2, the local search,
and the controller's contract (determinism, unknown cells, statuses)."""

from __future__ import annotations

import random

import networkx as nx
import pytest
from planner_fakes import local_dfa_from_text
from planner_run import run_grid

from ground_station.planner.automata import Buchi, Cube, Edge, Guard
from ground_station.planner.controller import RecedingHorizonController, Unsatisfiable
from ground_station.planner.global_product import build_global_product, potential
from ground_station.planner.known_map import KnownMap, ManhattanDistance
from ground_station.planner.local_formula import local_formula
from ground_station.planner.local_product import DfaTables, search_local_product
from ground_station.planner.local_system import build_local_system, build_window
from ground_station.planner.transition_system import EPSILON, build_transition_system
from rhtl.grid import Grid
from rhtl.mission import parse_mission

BASE = """
[grid]
size = [{w}, {h}]
[static]
{static}
[vehicle]
start = {start}
sensing = [{sx}, {sy}]
[spec]
global = "{formula}"
avoid = ["unsafe"]
service = {{ assist = 0, extinguish = 1, rescue = 1 }}
[colors]
a = "#112233"
b = "#223344"
rescue = "#334455"
{extra}
"""


def mission(
    w=8,
    h=8,
    static="a = [[1, 1]]\nb = [[6, 6]]",
    start="[1, 1]",
    sx=5,
    sy=5,
    formula="[]<> a && []<> b",
    extra="",
):
    return parse_mission(
        BASE.format(
            w=w, h=h, static=static, start=start, sx=sx, sy=sy, formula=formula, extra=extra
        )
    )


# ------------------------------------------------------------------------ known map
def _reference(size, terminals, blocked, target):
    """Distances to ``target`` on paths whose inner cells avoid blocked cells and the
    other terminals (the source itself may be a terminal)."""
    w, h = size
    g = nx.grid_2d_graph(w, h)
    g.remove_nodes_from(blocked)
    inner = g.copy()
    inner.remove_nodes_from(t for t in terminals if t != target)
    d_inner = nx.single_source_shortest_path_length(inner, target)
    out = {}
    for c in g.nodes:
        if c == target:
            out[c] = 0
        elif c in d_inner:
            out[c] = d_inner[c]
        else:  # a terminal: one step into the inner graph
            ds = [d_inner[n] for n in g.neighbors(c) if n in d_inner]
            if ds:
                out[c] = 1 + min(ds)
    return out


def test_known_map_matches_reference_bfs_under_random_updates():
    rng = random.Random(7)
    size = (9, 7)
    terminals = [(0, 0), (8, 6), (4, 3), (2, 5)]
    km = KnownMap(size, terminals)
    blocked: set = set()
    cells = [(x, y) for x in range(9) for y in range(7) if (x, y) not in terminals]
    for _ in range(150):
        newly = rng.sample(cells, rng.randint(0, 3))
        freed = rng.sample(sorted(blocked), min(len(blocked), rng.randint(0, 1))) if blocked else []
        avoid = (blocked - set(freed)) | set(newly)
        km.observe(avoid, cells)  # everything seen: the map is exactly `avoid`
        blocked = set(avoid)
        for t in terminals:
            ref = _reference(size, set(terminals), blocked, t)
            for c in cells + terminals:
                expected = float(ref[c]) if c in ref else float("inf")
                assert km.distance(c, t) == expected, (c, t)
    assert km.avoid_cells == frozenset(blocked)


def test_known_map_unknown_keeps_memory_and_version_counts_changes():
    km = KnownMap((5, 1), [(0, 0), (4, 0)])
    assert km.distance((0, 0), (4, 0)) == 4
    assert km.observe([(2, 0)], [(1, 0), (2, 0), (3, 0)]) is True
    assert km.distance((0, 0), (4, 0)) == float("inf")
    v = km.version
    assert km.observe([], []) is False  # nothing seen (all unknown): memory kept
    assert km.version == v and km.distance((0, 0), (4, 0)) == float("inf")
    assert km.observe([], [(2, 0)]) is True  # seen free again
    assert km.distance((0, 0), (4, 0)) == 4


# ------------------------------------------------------------------------ T and G
def test_transition_system_weights():
    m = mission(
        static="a = [[1, 1]]\nb = [[6, 6]]\nc = [[3, 1]]",
        start="[0, 1]",
        formula="[]<> a",
        extra='c = "#445566"',
    )
    ts = build_transition_system(m, ManhattanDistance())
    assert ts.states == ((0, 1), (1, 1), (6, 6), (3, 1))
    assert ts.labels[(0, 1)] == frozenset() and ts.labels[(6, 6)] == {"b"}
    assert ts.weights[((1, 1), (1, 1))] == EPSILON
    assert ts.weights[((0, 1), (6, 6))] == 11
    km = KnownMap(m.grid.size, ts.states)
    ts2 = build_transition_system(m, km)
    # from the start (0,1) to (3,1): the straight path passes through a at (1,1)
    assert ts2.weights[((0, 1), (3, 1))] == 5
    assert ts.weights[((0, 1), (3, 1))] == 3


def _buchi(edges, initial, accepting, props=("a", "b")):
    states = tuple(sorted({e[0] for e in edges} | {e[2] for e in edges} | set(initial)))
    es = tuple(
        Edge(s, Guard((Cube(frozenset(pos), frozenset(neg)),)), d) for s, (pos, neg), d in edges
    )
    return Buchi(
        props=props, states=states, initial=tuple(initial), accepting=frozenset(accepting), edges=es
    )


def test_accepting_states_off_cycles_are_pruned_and_unsat_raised():
    m = mission(formula="a")
    # accepting "acc" is reached on reading b and has no way back to itself
    b = _buchi(
        [("i", ((), ()), "i"), ("i", (("b",), ()), "acc"), ("acc", (("a",), ()), "dead")],
        ["i"],
        ["acc"],
    )
    ts = build_transition_system(m, ManhattanDistance())
    g = build_global_product(ts, b)
    assert any(s[1] == "acc" for s in g.accepting)
    assert potential(g, ts).accepting == frozenset()
    with pytest.raises(Unsatisfiable, match="no accepting state of G"):
        RecedingHorizonController(m, "manhattan", to_buchi=lambda f: b, to_dfa=local_dfa_from_text)


def test_fd_is_distance_to_accepting_cycle():
    m = mission(formula="x")
    ts = build_transition_system(m, ManhattanDistance())
    g = build_global_product(ts, paper_buchi_like())
    pot = potential(g, ts)
    # accepting: at b; from the start (a at (1,1)) the nearest accepting state is 10 away
    assert min(pot.fd[s] for s in g.initial) == pytest.approx(10.0)
    assert all(pot.fd[s] == 0 for s in pot.accepting)


def paper_buchi_like():
    # []<> b: stay in "w" until b, "acc" after b
    return _buchi(
        [
            ("w", ((), ("b",)), "w"),
            ("w", (("b",), ()), "acc"),
            ("acc", ((), ("b",)), "w"),
            ("acc", (("b",), ()), "acc"),
        ],
        ["w"],
        ["acc"],
    )


def test_unsatisfiable_names_propositions_that_label_no_cell():
    m = mission(formula="[]<> a && []<> survey")
    with pytest.raises(Unsatisfiable, match="label no cell: survey"):
        RecedingHorizonController(m, "adaptive")


# ------------------------------------------------------------------------ Alg. 2
def test_local_formula_alg2():
    prio = {"assist": 0, "extinguish": 1, "rescue": 1}
    assert local_formula(frozenset(), prio, ["unsafe"]) == "(true U end)"
    assert local_formula(frozenset({"unsafe", "assist", "extinguish"}), prio, ["unsafe"]) == (
        "(true U end) && (<> assist) && (<> extinguish) && (!unsafe U end) && (!extinguish U assist)"
    )
    # equal priorities impose no order
    assert "U rescue" not in local_formula(frozenset({"extinguish", "rescue"}), prio, [])
    assert "U extinguish" not in local_formula(frozenset({"extinguish", "rescue"}), prio, [])


# ------------------------------------------------------------------------ Alg. 1
def test_window_is_clipped_and_ring_is_outer_ring_within_grid():
    w = build_window(
        (0, 0), (5, 5), Grid((8, 8)), frozenset({(1, 1), (6, 6)}), {}, frozenset({(2, 0)})
    )
    assert w.all_cells == {(x, y) for x in range(3) for y in range(3)}
    assert (1, 1) not in w.free_cells and (2, 0) not in w.free_cells
    assert set(w.ring) == {(2, 1), (2, 2), (0, 2), (1, 2)}  # x = 2 or y = 2, minus removed
    u = build_local_system(w, (1, 1), (6, 6))  # c_next outside: the ring leads to end
    assert set(u.end_cells) == set(w.ring) and (1, 1) not in u.cells
    u2 = build_local_system(w, (6, 6), (1, 1))  # c_next inside: only it leads to end
    assert u2.end_cells == ((1, 1),) and (1, 1) in u2.cells
    w3 = build_window((1, 1), (3, 3), Grid((8, 8)), frozenset({(1, 1), (2, 2)}), {}, frozenset())
    assert (1, 1) in build_local_system(w3, (1, 1), (6, 6)).cells  # line 4: not left c_cur yet
    assert (2, 2) not in build_local_system(w3, (1, 1), (6, 6)).cells


# ------------------------------------------------------------------------ local search
def _search(center, target, labels=None, present=(), unknown=()):
    w = build_window(
        center, (5, 5), Grid((10, 10)), frozenset({target}), labels or {}, frozenset(unknown)
    )
    u = build_local_system(w, (99, 99), target)
    text = local_formula(frozenset(present), {"assist": 0, "extinguish": 1}, ["unsafe"])
    return search_local_product(u, DfaTables(local_dfa_from_text(text)))


def test_search_tie_order_and_stay():
    plans = _search((5, 5), (6, 6))  # c_next inside the window: one plan
    assert list(plans) == [(6, 6)]
    assert plans[(6, 6)].length == 2 and plans[(6, 6)].next_cell == (5, 6)  # north before east
    plans = _search((5, 5), (5, 5))
    assert plans[(5, 5)].length == 0 and plans[(5, 5)].next_cell == (5, 5)  # end entered in place


def test_search_respects_avoid_and_priority():
    labels = {(5, 6): "unsafe", (4, 5): "extinguish", (7, 5): "assist"}
    plans = _search((5, 5), (5, 7), labels, present=("unsafe", "extinguish", "assist"))
    p = plans[(5, 7)]
    # assist (east) before extinguish (west), never through unsafe, then up to the target
    assert p.next_cell == (6, 5) and p.length == 2 + 3 + 2 + 1


# ------------------------------------------------------------------------ controller
def test_decide_is_deterministic_under_replay():
    m = mission(
        w=10,
        h=10,
        static="a = [[1, 1]]\nb = [[8, 8]]",
        extra='[[dynamic]]\nrequest = "unsafe"\ncells = [[3, 3], [4, 4], [5, 5], [2, 6]]\n'
        '[[dynamic]]\nrequest = "assist"\ncells = [[6, 2]]\nappear = { at_step = 3 }',
    )
    run = run_grid(m, "adaptive", 80)
    ctl = RecedingHorizonController(m, "adaptive")
    replay = [ctl.decide(d.cell, s) for d, s in zip(run.decisions, run.sensed, strict=True)]
    assert replay == run.decisions


def test_unknown_cells_are_avoided_and_missing_cells_are_unknown():
    m = mission(w=7, h=1, static="a = [[0, 0]]\nb = [[6, 0]]", start="[3, 0]", sy=3)
    free = {(x, 0): "free" for x in range(1, 6)}
    d = RecedingHorizonController(m, "manhattan").decide((3, 0), free)
    assert d.status == "ok" and d.next_cell == (2, 0)  # towards a (file order wins the tie)
    d = RecedingHorizonController(m, "manhattan").decide((3, 0), {**free, (2, 0): "unknown"})
    # the unknown cell is avoided; going to b first does not help this Büchi automaton
    # (fd 12 + 1 against 9), so the vehicle stays: a legal choice
    assert d.status == "ok" and d.next_cell == (3, 0)
    # away from the states of T (where staying is always possible): with (2,0) and (4,0)
    # missing from the sensed map, both ring cells are cut off -> aborted
    m2 = mission(w=9, h=1, static="a = [[0, 0]]\nb = [[8, 0]]", start="[0, 0]", sy=3)
    d = RecedingHorizonController(m2, "manhattan").decide((3, 0), {(1, 0): "free", (5, 0): "free"})
    assert d.status == "aborted" and "[3, 0]" in d.reason and d.next_cell == (3, 0)
    assert d.d_star == float("inf")
    d = RecedingHorizonController(m, "manhattan").decide((3, 0), {**free, (3, 0): "unknown"})
    assert d.status == "ok"  # the vehicle's own cell may be unknown


def test_unknown_sensed_value_is_refused():
    m = mission()
    ctl = RecedingHorizonController(m, "manhattan")
    with pytest.raises(ValueError, match="'lava'"):
        ctl.decide((1, 1), {(2, 2): "lava"})


def test_dynamic_service_reported_at_its_cell_and_static_at_start():
    m = mission(extra='[[dynamic]]\nrequest = "assist"\ncells = [[2, 1]]')
    run = run_grid(m, "adaptive", 6)
    assert run.decisions[0].serviced == ("a",)
    assert (1, "assist") in run.serviced and run.cells[1] == (2, 1)


FLICKER = """
[grid]
size = [8, 6]
[static]
pa = [[2, 4], [7, 1]]
pb = [[4, 4]]
pc = [[3, 5], [4, 5]]
pd = [[5, 2], [7, 2]]
[vehicle]
start = [6, 3]
sensing = [7, 3]
[spec]
global = "<> pc && []<> pa && []<> pb"
service = { assist = 0 }
[colors]
pa = "#145ac8"
pb = "#3c5bc7"
pc = "#645cc6"
pd = "#8c5dc5"
[[dynamic]]
request = "assist"
cells = [[6, 5]]
"""


def test_request_at_the_window_edge_paper_flips_adaptive_commits():
    # From c3,4 the survivor at c6,5 is in sight (3 rows tall window) but serving it starts
    # by stepping south, where it is out of sight: the paper's planner flips back north
    m = parse_mission(FLICKER)
    paper = run_grid(m, "manhattan", 100)
    assert paper.decisions[-1].status == "stuck" and not any(
        r == "assist" for _, r in paper.serviced
    )
    adaptive = run_grid(m, "adaptive", 100)
    assert all(d.status == "ok" for d in adaptive.decisions) and len(adaptive.decisions) == 100
    assert any(r == "assist" for _, r in adaptive.serviced)


# ------------------------------------------------------------------------ served requests
def test_served_request_is_gone_until_its_cell_is_seen_cleared():
    from ground_station.planner.served_requests import ServedRequests

    memo = ServedRequests({"assist", "extinguish"})
    window = [(x, 0) for x in range(5)]
    # seen two cells away, then reached: the camera (SITL) already shows the cell cleared
    assert memo.visit((0, 0), {(2, 0): "assist"}, window) == ((), {(2, 0): "assist"})
    assert memo.visit((1, 0), {(2, 0): "assist"}, window)[1] == {(2, 0): "assist"}
    assert memo.visit((2, 0), {}, window) == (("assist",), {})
    # a slow projector: still shown on arrival and after leaving; served once, then gone
    memo = ServedRequests({"assist"})
    assert memo.visit((2, 0), {(2, 0): "assist", (4, 0): "unsafe"}, window) == (
        ("assist",),
        {(4, 0): "unsafe"},
    )
    assert memo.visit((2, 0), {(2, 0): "assist"}, window) == ((), {})  # hovering
    assert memo.visit((3, 0), {(2, 0): "assist"}, window) == ((), {})
    assert memo.visit((3, 0), {(2, 0): "assist"}, [c for c in window if c != (2, 0)]) == ((), {})
    # seen cleared: a request shown there later is a new one
    assert memo.visit((3, 0), {}, window) == ((), {})
    assert memo.visit((3, 0), {(2, 0): "assist"}, window) == ((), {(2, 0): "assist"})
    assert memo.visit((2, 0), {}, window) == (("assist",), {})


def test_decision_is_the_same_whether_the_served_colour_shows_or_not():
    m = mission(
        w=9,
        h=3,
        static="a = [[0, 1]]\nb = [[8, 1]]",
        start="[0, 1]",
        formula="[]<> a && []<> b",
        extra='[[dynamic]]\nrequest = "extinguish"\ncells = [[3, 1]]\n'
        '[[dynamic]]\nrequest = "assist"\ncells = [[5, 1]]\n',
    )
    runs = [run_grid(m, h, 40, shown_after_service=n) for h in ("adaptive",) for n in (0, 1, 4)]
    first = [(d.cell, d.next_cell, d.target_cell, d.d_star, d.serviced) for d in runs[0].decisions]
    for run in runs[1:]:
        assert [
            (d.cell, d.next_cell, d.target_cell, d.d_star, d.serviced) for d in run.decisions
        ] == first
    assert [r for _, r in runs[0].serviced if r in ("assist", "extinguish")] == [
        "extinguish",
        "assist",
    ]


def test_deferred_request_is_taken_up_again_when_the_map_changes():
    m = mission(w=9, h=9, static="a = [[0, 0]]\nb = [[8, 8]]", start="[0, 0]")
    window = {(x, y): "free" for x in range(0, 5) for y in range(2, 7)}
    walled = {**window, (2, 4): "assist", (1, 4): "unsafe", (3, 4): "unsafe", (2, 3): "unsafe"}
    walled[(2, 5)] = "unsafe"
    ctl = RecedingHorizonController(m, "adaptive")
    d = ctl.decide((2, 2), {**walled, (2, 5): "unknown", (2, 6): "unknown"})
    assert d.status == "ok" and [(x.request, x.cell) for x in d.deferred] == [("assist", (2, 4))]
    assert "unsafe at [1, 4], [2, 3], [3, 4]" in d.deferred[0].why
    # the same cell again: the wall at (2, 3) is seen free now, the survivor is taken up
    d = ctl.decide((2, 2), {**walled, (2, 3): "free"})
    assert d.deferred == () and d.next_cell == (2, 3)
    # closed off only by unknown cells: deferred, and served once they are seen free
    ctl = RecedingHorizonController(m, "adaptive")
    fogged = {**window, (2, 4): "assist", (1, 4): "unknown", (3, 4): "unknown"}
    fogged.update({(2, 3): "unknown", (2, 5): "unknown"})
    d = ctl.decide((2, 2), fogged)
    assert [x.cell for x in d.deferred] == [(2, 4)] and "unknown [1, 4]" in d.deferred[0].why
    d = ctl.decide((2, 2), {**window, (2, 4): "assist"})
    assert d.deferred == () and d.next_cell == (2, 3)
    # the paper mode aborts on the first and says which request and why
    d = RecedingHorizonController(m, "manhattan").decide((2, 2), walled)
    assert d.status == "aborted" and "'assist' at [2, 4] is walled in" in d.reason


def test_request_in_the_way_of_a_higher_one_is_deferred():
    # a corridor: the survivor at the far end can only be reached through the fire
    m = mission(w=9, h=9, static="a = [[0, 0]]\nb = [[8, 8]]", start="[0, 0]", sx=5, sy=3)
    sensed = {(x, y): "unsafe" for x in range(0, 5) for y in (1, 3)}
    sensed.update({(x, 2): "free" for x in range(0, 5)})
    sensed[(3, 2)], sensed[(4, 2)] = "extinguish", "assist"
    d = RecedingHorizonController(m, "adaptive").decide((2, 2), sensed)
    assert d.status == "ok" and [(x.request, x.cell) for x in d.deferred] == [
        ("extinguish", (3, 2))
    ]
    assert d.deferred[0].why.startswith("in the way: every path inside the sensing window to ")
    assert d.next_cell == (3, 2)  # through the fire (served on the way) to the survivor
