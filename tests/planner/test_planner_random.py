"""Random missions (grids, walls, requests, formulas of several shapes) run for hundreds
of steps in both modes, checking: moves are legal, avoidance is never violated, a lower
priority request is never entered while a higher one is in sight, and — whenever the
deterministic closed loop cycles through an accepting state of G — the static word
u·v^ω satisfies the global formula by the exact LTL semantics (the oracle of the core)."""

from __future__ import annotations

import random

import pytest
from scenarios import wall_segments

from ground_station.grid_world import GridWorld
from ground_station.planner.controller import RecedingHorizonController, Unsatisfiable
from ground_station.planner.ltl.semantics import holds_on_lasso
from rhtl.mission import parse_mission

SHAPES = [
    "[]<> {a} && []<> {b}",
    "[]<> {a} && [](({a}) -> ({a} U (!{a} U {b})))",
    "[]<> ({a} && <> ({b} && <> {c}))",
    "[]<> {a} && []<> {b} && [] !{c}",
    "<> {c} && []<> {a} && []<> {b}",
    "[]<> {a} && []<> {b} && []<> {c}",
]
KINDS = ["pa", "pb", "pc", "pd"]
PRIO = {"assist": 0, "extinguish": 1}


def random_mission(rng: random.Random) -> str:
    w, h = rng.randint(6, 13), rng.randint(6, 13)
    sx, sy = rng.choice([3, 5, 5, 7]), rng.choice([3, 5, 5, 7])
    free = [(x, y) for x in range(w) for y in range(h)]
    rng.shuffle(free)
    kinds = KINDS[: rng.randint(3, 4)]
    static = {k: [free.pop() for _ in range(rng.randint(1, 2))] for k in kinds}
    start = free.pop()
    taken = {c for cs in static.values() for c in cs} | {start}
    walls = wall_segments(rng, (w, h), taken, segments=4, length=6)
    rest = [c for c in free if c not in walls]
    shape = rng.choice(SHAPES)
    formula = shape.format(a=kinds[0], b=kinds[1], c=kinds[2])
    lines = [
        f"[grid]\nsize = [{w}, {h}]",
        "[static]",
        *(f"{k} = {[list(c) for c in cs]}" for k, cs in static.items()),
        f"[vehicle]\nstart = {list(start)}\nsensing = [{sx}, {sy}]",
        f'[spec]\nglobal = "{formula}"\navoid = ["unsafe"]\nservice = {{ assist = 0, extinguish = 1 }}',
        "[colors]",
        *(f'{k} = "#{20 + 40 * i:02x}{90 + i:02x}{200 - i:02x}"' for i, k in enumerate(kinds)),
    ]
    if walls:
        lines.append(f'[[dynamic]]\nrequest = "unsafe"\ncells = {[list(c) for c in sorted(walls)]}')
    for _ in range(rng.randint(0, 4)):
        if not rest:
            break
        req = rng.choice(["assist", "extinguish"])
        cells = [list(rest.pop()) for _ in range(min(len(rest), rng.randint(1, 2)))]
        trig = rng.choice(
            [
                "",
                f"appear = {{ at_step = {rng.randint(0, 60)} }}",
                f"appear = {{ after_visit = {list(static[kinds[1]][0])} }}",
            ]
        )
        lines.append(f'[[dynamic]]\nrequest = "{req}"\ncells = {cells}\n{trig}')
    return "\n".join(lines) + "\n"


def _in_window(cell, c, sensing):
    return abs(c[0] - cell[0]) <= sensing[0] // 2 and abs(c[1] - cell[1]) <= sensing[1] // 2


def check_run(mission, heuristic, steps):
    try:
        ctl = RecedingHorizonController(mission, heuristic)
    except Unsatisfiable:
        return "unsat", False
    world = GridWorld(mission)
    qt = set(ctl.ts.states)
    labels = ctl.ts.labels
    avoid = set(mission.spec.avoid)
    cell = mission.vehicle.start
    seen: dict = {}
    word: list = []  # the T-word: labels of the states of T visited, in order
    word_steps: set[int] = set()
    accepting_steps: list[int] = []
    prev_sensed = None
    checked = False
    for k in range(steps):
        floor = world.floor(k)
        assert floor.get(cell) not in avoid, f"step {k}: on an avoidance cell {cell}"
        key = (cell, ctl.g_cur, ctl.metric.version, world.schedule_state(k))
        if key in seen and not checked:
            i = seen[key]
            loop_start = sum(1 for kk in range(i) if kk in word_steps)
            if any(i <= s < k for s in accepting_steps) and loop_start < len(word):
                prefix, loop = word[:loop_start], word[loop_start:]
                assert holds_on_lasso(mission.spec.global_formula, prefix, loop), (prefix, loop)
                checked = True
        seen.setdefault(key, k)
        world.visit(k, cell)
        sensed = world.sense(k, cell)
        d = ctl.decide(cell, sensed)
        # a lower-priority request is entered only if no higher one was in sight before
        here = floor.get(cell)
        if here in PRIO and prev_sensed is not None:
            higher = [r for r in prev_sensed.values() if r in PRIO and PRIO[r] < PRIO[here]]
            assert not higher, f"step {k}: entered {here} with {higher} in sight"
        if cell in qt:
            word.append(labels[cell])
            word_steps.add(k)
        if ctl.g_cur in ctl.pot.accepting:
            accepting_steps.append(k)
        if d.status != "ok":
            return d.status, checked
        nxt = d.next_cell
        assert abs(nxt[0] - cell[0]) + abs(nxt[1] - cell[1]) <= 1 and mission.grid.contains(nxt)
        prev_sensed = {
            c: r for c, r in sensed.items() if _in_window(cell, c, mission.vehicle.sensing)
        }
        cell = nxt
    return "ok", checked


@pytest.mark.slow  # long: out of the fast lane
@pytest.mark.parametrize("heuristic", ["adaptive", "manhattan"])
def test_random_missions(heuristic):
    rng = random.Random(20130624)
    outcomes: dict[str, int] = {}
    lassos = 0
    for _ in range(40):
        m = parse_mission(random_mission(rng))
        status, checked = check_run(m, heuristic, 250)
        outcomes[status] = outcomes.get(status, 0) + 1
        lassos += checked
    print(heuristic, outcomes, "lassos checked:", lassos)
    assert outcomes.get("ok", 0) >= 10, outcomes
    assert lassos >= 5, (lassos, outcomes)
