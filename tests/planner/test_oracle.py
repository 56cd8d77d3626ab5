"""Every decision of the controller against an oracle that is not the planner.

Thousands of generated situations — grid, static cells, start, φ_g, window size, the
vehicle's cell and G state, what the window shows (free, avoidance, service requests of
drawn priorities — equal ones included —, unknown cells, a request on the vehicle's own
cell or not) — are decided by a fresh controller in both modes and by
:mod:`alg3_oracle`, which enumerates the paths of U from Alg. 1 and evaluates φ_l with the
finite-word semantics. The controller must (a) abort exactly when the oracle finds no
feasible plan, (b) reach the oracle's minimum ``d_plan``, (c) return a next cell (and
target) that starts a shortest satisfying plan with that ``d_plan``, (d) defer exactly
the oracle's requests (adaptive mode; none in paper mode) and (e) report the own cell's
request served. The oracle's path reduction is checked on its own below.
"""

from __future__ import annotations

import itertools
import random
import time

import pytest
from alg3_oracle import (
    INF,
    Global,
    decide,
    local_formula,
    local_system,
    shortest_satisfying,
    t_states,
    window_cells,
)
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from ground_station.planner.controller import RecedingHorizonController, Unsatisfiable
from ground_station.planner.ltl import parse
from ground_station.planner.ltl.semantics import holds_on_finite_cosafe
from rhtl.mission import parse_mission

SERVICES = ("assist", "extinguish", "rescue")
FORMULAS = (
    "[]<> a && []<> b",
    "[]<> a && [](a -> (a U (!a U b)))",
    "[]<> (a && <> b)",
    "<> c && []<> a && []<> b",
    "[]<> a && []<> b && [] !c",
)
SENSED = ("free",) * 6 + ("unsafe",) * 3 + SERVICES + ("unknown",) * 2
STATS = {"situations": 0, "aborts": 0, "deferrals": 0, "own_cell_served": 0, "t0": None}


@st.composite
def situations(draw):
    w, h = draw(st.integers(3, 7)), draw(st.integers(3, 7))
    cells = [(x, y) for x in range(w) for y in range(h)]
    names = ["a", "b", "c"][: draw(st.integers(2, 3))]
    static = draw(
        st.lists(st.sampled_from(cells), min_size=len(names), max_size=len(names), unique=True)
    )
    start = draw(st.sampled_from(cells))
    formulas = [f for f in FORMULAS if "c" not in f or "c" in names]
    sensing = (draw(st.sampled_from((3, 5))), draw(st.sampled_from((3, 5))))
    prio = {r: draw(st.integers(0, 2)) for r in SERVICES}
    text = "\n".join(
        [
            f"[grid]\nsize = [{w}, {h}]",
            "[static]",
            *(f"{n} = [{list(c)}]" for n, c in zip(names, static, strict=True)),
            f"[vehicle]\nstart = {list(start)}\nsensing = [{sensing[0]}, {sensing[1]}]",
            f'[spec]\nglobal = "{draw(st.sampled_from(formulas))}"\navoid = ["unsafe"]',
            "service = { " + ", ".join(f"{r} = {p}" for r, p in prio.items()) + " }",
            '[colors]\nrescue = "#404040"',
            *(f'{n} = "#{i + 1}0{i + 1}0{i + 1}0"' for i, n in enumerate(names)),
        ]
    )
    mission = parse_mission(text + "\n", source="situation")
    cell = draw(st.sampled_from(cells))
    qt = set(t_states(mission))
    sensed = {}
    for c in window_cells(mission, cell):
        sensed[c] = "free" if c in qt else draw(st.sampled_from(SENSED))
    if cell not in qt and draw(st.booleans()):  # a request on the vehicle's own cell
        sensed[cell] = draw(st.sampled_from(SERVICES))
    return mission, cell, sensed, draw(st.randoms(use_true_random=False))


def _check(mission, heuristic, cell, sensed, rng) -> None:
    try:
        ctl = RecedingHorizonController(mission, heuristic)
    except Unsatisfiable:
        return
    qt = set(t_states(mission))
    avoid_seen = frozenset(c for c, r in sensed.items() if r == "unsafe" and c not in qt)
    before = Global(mission, heuristic, frozenset())  # the weights G was built with
    assert before.reachable() == set(ctl.g.states)  # G = T ⊗ B, reachable part
    g_cur = rng.choice(sorted(before.reachable()))
    ctl.g_cur = g_cur
    now = Global(mission, heuristic, avoid_seen) if heuristic == "adaptive" else before
    if now.fd[g_cur] == INF:
        return  # line 22 for the global part: covered by the unit tests
    own = sensed.get(cell)
    labels = {c: r for c, r in sensed.items() if r not in ("free", "unknown") and c not in qt}
    if own in SERVICES:
        del labels[cell]  # served by being there: gone before φ_l
    unknown = frozenset(c for c, r in sensed.items() if r == "unknown" and c != cell)
    want = decide(now, g_cur, cell, labels, unknown)
    got = ctl.decide(cell, sensed)
    where = f"{heuristic} at {cell} from {g_cur}: {got}\noracle {want}"
    # (a) abort exactly when no feasible plan exists
    assert (got.status == "aborted") == want.aborts, where
    if want.aborts:
        assert got.next_cell == cell and got.d_star == INF, where
        assert got.reason.startswith(f"no feasible local plan at cell [{cell[0]}, {cell[1]}]: ")
        STATS["aborts"] += 1
    else:
        # (b) the minimum d_plan, (c) a next cell starting a shortest optimal plan
        assert got.d_star == pytest.approx(want.d_star, abs=1e-9), where
        assert (got.target_cell, got.next_cell) in want.choices, where
    # (d) deferral: exactly the oracle's requests, each cell in sight named, with a reason
    assert tuple(sorted({d.request for d in got.deferred})) == tuple(sorted(want.deferred)), where
    for d in got.deferred:
        assert labels.get(d.cell) == d.request and d.why, where
    assert {(c, r) for c, r in labels.items() if r in want.deferred} == {
        (d.cell, d.request) for d in got.deferred
    }, where
    STATS["deferrals"] += bool(want.deferred)
    # (e) the own cell's request is served
    static = mission.static_label.get(cell)
    assert got.serviced == ((static,) if static else ()) + ((own,) if own in SERVICES else ())
    STATS["own_cell_served"] += own in SERVICES
    STATS["situations"] += 1


@settings(
    max_examples=1500,
    deadline=None,
    derandomize=True,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)
@pytest.mark.slow  # long: out of the fast lane
@given(situations())
def test_controller_agrees_with_the_oracle(situation) -> None:
    if STATS["t0"] is None:
        STATS["t0"] = time.perf_counter()
    mission, cell, sensed, rng = situation
    for heuristic in ("manhattan", "adaptive"):
        _check(mission, heuristic, cell, sensed, rng)


def test_oracle_report() -> None:
    """How much the oracle checked (runs after the property test in this module)."""
    if STATS["t0"] is None:
        pytest.skip("the property test did not run")
    elapsed = time.perf_counter() - STATS["t0"]
    print(
        f"\noracle: {STATS['situations']} situations decided in {elapsed:.1f} s "
        f"({STATS['aborts']} aborts, {STATS['deferrals']} with deferrals, "
        f"{STATS['own_cell_served']} with a request served on the own cell)"
    )
    assert STATS["situations"] >= 2000
    assert STATS["aborts"] >= 50 and STATS["deferrals"] >= 50 and STATS["own_cell_served"] >= 200


# ----------------------------------------------------------------------------- the lemma
LETTERS = ("assist", "extinguish", "rescue", "unsafe")


@settings(max_examples=400, deadline=None, derandomize=True)
@given(
    present=st.sets(st.sampled_from(LETTERS), min_size=1),
    prio=st.tuples(*(st.integers(0, 2) for _ in range(3))),
    word=st.lists(st.sampled_from((None, *LETTERS)), max_size=10),
    inserts=st.lists(st.tuples(st.integers(0, 10), st.integers(0, 10)), max_size=6),
)
@pytest.mark.slow  # long: out of the fast lane
def test_alg2_formulas_depend_only_on_the_order_of_first_occurrences(
    present, prio, word, inserts
) -> None:
    """The oracle's reduction: inserting, anywhere, letters that already occurred before
    that point (or empty letters) never changes whether a word satisfies an Alg. 2
    formula."""
    m = parse_mission(
        "[grid]\nsize = [3, 3]\n[static]\na = [[0, 0]]\n[vehicle]\nstart = [0, 0]\n"
        'sensing = [3, 3]\n[spec]\nglobal = "[]<> a"\navoid = ["unsafe"]\nservice = { '
        + ", ".join(f"{r} = {p}" for r, p in zip(LETTERS[:3], prio, strict=True))
        + ' }\n[colors]\na = "#101010"\nrescue = "#202020"\n'
    )
    phi = parse(local_formula(set(present), m))
    letters = [set() if x is None else {x} for x in word]
    longer = list(letters)
    for pos, pick in inserts:
        pos = min(pos, len(longer))
        before = [x for x in longer[:pos] if x]
        longer.insert(pos, before[pick % len(before)] if before and pick % 3 else set())
    verdict = holds_on_finite_cosafe(phi, [*letters, {"end"}])
    assert holds_on_finite_cosafe(phi, [*longer, {"end"}]) == verdict


@pytest.mark.slow  # long: out of the fast lane
def test_reduced_search_matches_every_walk_on_small_windows() -> None:
    """On 3×3 windows, the shortest satisfying walk per (end cell, first move) found by the
    oracle's reduced search equals the one found by enumerating every walk of U up to
    length 6 (where that is shorter than 7)."""
    rng = random.Random(10)
    checked = 0
    for _ in range(60):
        w, h = rng.randint(3, 5), rng.randint(3, 5)
        m = parse_mission(
            f"[grid]\nsize = [{w}, {h}]\n[static]\na = [[0, 0]]\nb = [[{w - 1}, {h - 1}]]\n"
            '[vehicle]\nstart = [0, 0]\nsensing = [3, 3]\n[spec]\nglobal = "[]<> a && []<> b"\n'
            'avoid = ["unsafe"]\nservice = { assist = 0, extinguish = 1, rescue = 1 }\n'
            '[colors]\na = "#101010"\nb = "#202020"\nrescue = "#303030"\n'
        )
        cell = (rng.randrange(w), rng.randrange(h))
        qt = set(t_states(m))
        labels = {
            c: rng.choice(("assist", "extinguish", "rescue", "unsafe"))
            for c in window_cells(m, cell)
            if c not in qt and c != cell and rng.random() < 0.4
        }
        unknown = frozenset(
            c for c in window_cells(m, cell) if c not in labels and rng.random() < 0.1
        )
        present = set(labels.values())
        phi_text = local_formula(present, m)
        phi = parse(phi_text)
        for c_next in (m.static[1][1][0], cell if cell in qt else (0, 0)):
            q_u, ends = local_system(m, cell, (0, 0), c_next, unknown)
            reduced = shortest_satisfying(phi_text, cell, q_u, ends, labels)
            brute: dict = {}
            for n in range(7):
                for moves in itertools.product(((1, 0), (-1, 0), (0, 1), (0, -1)), repeat=n):
                    walk = [cell]
                    for dx, dy in moves:
                        walk.append((walk[-1][0] + dx, walk[-1][1] + dy))
                    if any(c not in q_u for c in walk) or walk[-1] not in ends:
                        continue
                    key = (walk[-1], walk[1] if n else cell)
                    if key in brute:
                        continue
                    word = [{labels[c]} if c in labels else set() for c in walk]
                    if holds_on_finite_cosafe(phi, [*word, {"end"}]):
                        brute[key] = n
            assert {k: v for k, v in reduced.items() if v < 7} == brute, (cell, labels, c_next)
            checked += 1
    assert checked == 120
