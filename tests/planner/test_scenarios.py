"""Generated scenarios (:mod:`scenarios`) flown in ``rhtl plan``'s grid world, both modes.

For each: no abort or stuck where a feasible plan exists (an abort must be confirmed by
the oracle), the served requests are exactly the floor's, every sensed service request is
served, deferred with a reason, or still in sight at the end, priorities are kept among
requests seen together (unless deferred), avoidance is never entered, and — once the
closed loop repeats itself — the static word satisfies φ_g (exact lasso semantics). The
decisions must not depend on how long the floor keeps showing a served request (cleared
on entry like the SITL, shown at the decision, a slow projector). A sample goes through
``rhtl plan`` itself, whose JSON Lines must say the same. The issue's own scenario — the
paper mission with ``extinguish`` on the return path and ``assist`` behind it — is kept
as a regression test.
"""

from __future__ import annotations

import json
import random
from dataclasses import dataclass, field
from pathlib import Path

import pytest
from alg3_oracle import Global
from alg3_oracle import decide as oracle_decide
from scenarios import FAMILIES, PRIORITY, Scenario, random_world, scenario

from ground_station import cli_plan
from ground_station.grid_world import GridWorld
from ground_station.planner.controller import Decision, RecedingHorizonController
from ground_station.planner.ltl.semantics import holds_on_lasso
from rhtl.grid import Cell
from rhtl.mission import Mission, load_mission, parse_mission

ROOT = Path(__file__).resolve().parents[2]
STEPS = 160
STATS: dict[str, int] = {}


@dataclass
class Trace:
    decisions: list[Decision] = field(default_factory=list)
    floors: list[dict[Cell, str]] = field(default_factory=list)
    served: list[tuple[int, Cell, str]] = field(default_factory=list)  # the floor's truth
    lasso: tuple[list, list] | None = None
    before: list[tuple] = field(default_factory=list)  # (g_cur, known avoid) per step


def fly(mission: Mission, heuristic: str, steps: int = STEPS, shown: int = 1) -> Trace:
    ctl = RecedingHorizonController(mission, heuristic)
    world = GridWorld(mission, shown_after_service=shown)
    qt = set(ctl.ts.states)
    tr = Trace()
    cell = mission.vehicle.start
    word: list = []
    seen: dict = {}
    for k in range(steps):
        if ctl.g_cur in ctl.pot.accepting and tr.lasso is None:
            key = (cell, ctl.memory(), world.schedule_state(k))
            if key in seen:
                i = seen[key]
                tr.lasso = (word[:i], word[i:])
            seen.setdefault(key, len(word))
        tr.served += [(k, cell, r) for r in world.visit(k, cell)]
        tr.floors.append(world.floor(k))
        avoid = ctl.metric.avoid_cells if heuristic == "adaptive" else frozenset()
        tr.before.append((ctl.g_cur, avoid))
        d = ctl.decide(cell, world.sense(k, cell))
        tr.decisions.append(d)
        if cell in qt:
            word.append(ctl.ts.labels[cell])
        if d.status != "ok":
            break
        cell = d.next_cell
    return tr


def _window(m: Mission, cell: Cell) -> set[Cell]:
    return set(m.grid.window(cell, m.vehicle.sensing))


def check(scn: Scenario, tr: Trace) -> None:
    m = scn.mission
    avoid = set(m.spec.avoid)
    where = f"{scn.family}/{scn.heuristic}\n{scn.text}"
    ds = tr.decisions
    # no abort or stuck where a feasible plan exists
    last = ds[-1]
    if last.status == "aborted":
        g_cur, known = tr.before[-1]
        qt = set(Global(m, scn.heuristic, known).qt)
        labels = {
            c: r for c, r in tr.floors[-1].items() if c in _window(m, last.cell) and c not in qt
        }
        if labels.get(last.cell) in PRIORITY:
            del labels[last.cell]
        verdict = oracle_decide(
            Global(m, scn.heuristic, known), g_cur, last.cell, labels, frozenset()
        )
        assert verdict.aborts, f"aborted where the oracle has a plan ({last.reason})\n{where}"
        # only the paper aborts here (the adaptive mode defers), and it names the request
        assert scn.heuristic == "manhattan", f"{last.reason}\n{where}"
        assert "the local specification cannot be met inside the sensing window: '" in (
            last.reason
        ), where
        STATS["paper aborts confirmed"] = STATS.get("paper aborts confirmed", 0) + 1
    else:
        assert last.status == "ok", f"{last.status}: {last.reason}\n{where}"
        assert len(ds) == STEPS, where
    for k, d in enumerate(ds):
        # avoidance never entered; moves are legal
        assert tr.floors[k].get(d.cell) not in avoid, f"step {k}: on avoidance {d.cell}\n{where}"
        assert abs(d.next_cell[0] - d.cell[0]) + abs(d.next_cell[1] - d.cell[1]) <= 1
        if scn.heuristic == "manhattan":
            assert d.deferred == (), where
        assert all(x.why for x in d.deferred), where
    # the served requests are the floor's, as the planner reports them
    reported = [(k, d.cell, r) for k, d in enumerate(ds) for r in d.serviced if r in PRIORITY]
    assert reported == tr.served, where
    # every sensed service request served, deferred with a reason, or still in sight
    served = {(c, r) for _, c, r in tr.served}
    deferred = {(x.cell, x.request) for d in ds for x in d.deferred}
    in_sight_at_end = _window(m, ds[-1].cell)
    for k, d in enumerate(ds):
        for c, r in tr.floors[k].items():
            if r in PRIORITY and c in _window(m, d.cell):
                ok = (c, r) in served or (c, r) in deferred or c in in_sight_at_end
                assert ok, f"{r} at {c} sensed at step {k}, never served or deferred\n{where}"
    # priorities among requests seen together
    for k, c, r in tr.served:
        if k == 0 or tr.floors[k - 1].get(c) != r:
            continue  # not in sight before the vehicle got there
        before = ds[k - 1]
        put_off = {x.request for x in before.deferred}
        done = {(x, h) for kk, x, h in tr.served if kk < k}  # the floor may still show them
        higher = [
            h
            for x, h in tr.floors[k - 1].items()
            if h in PRIORITY
            and PRIORITY[h] < PRIORITY[r]
            and x in _window(m, before.cell)
            and (x, h) not in done
        ]
        assert r in put_off or all(h in put_off for h in higher), (
            f"step {k}: served {r} with higher {higher} in sight\n{where}"
        )
    # the static word satisfies φ_g once the loop closes
    if tr.lasso is not None and tr.lasso[1]:
        assert holds_on_lasso(m.spec.global_formula, *tr.lasso), (tr.lasso, where)
        STATS["lassos"] = STATS.get("lassos", 0) + 1


def _comparable(d: Decision) -> tuple:
    return (d.cell, d.next_cell, d.target_cell, d.d_star, d.status, d.deferred, d.g_state)


def generated(n_worlds: int, seed: int, families=FAMILIES):
    rng = random.Random(seed)
    made = 0
    while made < n_worlds:
        heuristic = rng.choice(["adaptive", "manhattan"])
        world = random_world(rng, heuristic)
        if world is None:
            continue
        made += 1
        for family in families:
            scn = scenario(family, world, heuristic, rng)
            if scn is not None:
                yield scn


@pytest.mark.slow  # long: out of the fast lane
@pytest.mark.parametrize("seed", [1, 2, 3, 4])
def test_generated_scenarios(seed) -> None:
    counts: dict[str, int] = {}
    for scn in generated(12, seed):
        tr = fly(scn.mission, scn.heuristic)
        check(scn, tr)
        counts[scn.family] = counts.get(scn.family, 0) + 1
        STATS[scn.family] = STATS.get(scn.family, 0) + 1
        if scn.family in ("hidden", "static_neighbour", "leaving"):
            for shown in (0, 3):  # SITL-like, slow projector: the same decisions
                other = fly(scn.mission, scn.heuristic, shown=shown)
                assert [_comparable(d) for d in other.decisions] == [
                    _comparable(d) for d in tr.decisions
                ], f"shown_after_service={shown}\n{scn.text}"
    print(seed, counts, STATS)
    assert counts.get("hidden", 0) >= 8 and len(counts) == len(FAMILIES), counts


@pytest.mark.slow  # long: out of the fast lane
def test_hidden_request_is_served_second_and_both_are_served() -> None:
    """The issue's story on random worlds: the low-priority request on the path is served
    on arrival, the higher one then seen is served next; the run goes on in both modes."""
    stories = 0
    for scn in generated(20, 99, families=("hidden",)):
        tr = fly(scn.mission, scn.heuristic)
        check(scn, tr)
        assert tr.decisions[-1].status == "ok", tr.decisions[-1].reason
        names = [r for _, _, r in tr.served]
        assert set(names) == {"extinguish", "assist"}, (names, scn.text)
        stories += names[:2] == ["extinguish", "assist"]
    assert stories >= 10


@pytest.mark.slow  # long: out of the fast lane
def test_plan_cli_says_the_same(tmp_path, capsys) -> None:
    """A sample of scenarios through ``rhtl plan`` itself."""
    for n, scn in enumerate(generated(6, 7)):
        path = tmp_path / f"{n}.toml"
        path.write_text(scn.text)
        code = cli_plan.main([str(path), "--steps", str(STEPS), "--heuristic", scn.heuristic])
        lines = [json.loads(x) for x in capsys.readouterr().out.splitlines()]
        tr = fly(scn.mission, scn.heuristic)
        assert code == (0 if tr.decisions[-1].status == "ok" else 4)
        assert lines[-1]["status"] == tr.decisions[-1].status
        for line, d in zip(lines[:-1], tr.decisions, strict=True):
            assert line["cell"] == list(d.cell) and line["target"] == list(d.target_cell)
            assert line["serviced"] == list(d.serviced)
            assert line["deferred"] == [x.to_json() for x in d.deferred]


# ----------------------------------------------------------------------------- the issue
def issue_mission() -> Mission:
    """missions/paper.toml with extinguish on the return path a few cells south of c9,7
    (c8,4) and assist two cells further south (c8,2), out of sight until the vehicle
    stands on the fire."""
    text = (ROOT / "missions" / "paper.toml").read_text()
    text = text.replace("cells = [[9, 4]]", "cells = [[8, 4]]").replace(
        "cells = [[9, 2]]", "cells = [[8, 2]]"
    )
    return parse_mission(text, source="issue10.toml")


@pytest.mark.parametrize("heuristic", ["adaptive", "manhattan"])
@pytest.mark.parametrize("shown", [0, 1, 3])
def test_issue_scenario_runs_to_the_end(heuristic, shown) -> None:
    m = issue_mission()
    tr = fly(m, heuristic, steps=120, shown=shown)
    assert [d.status for d in tr.decisions] == ["ok"] * 120
    cells = [d.cell for d in tr.decisions]
    k = cells.index((8, 4))
    assert "assist" not in {r for c, r in tr.floors[k - 1].items() if c in _window(m, (8, 5))}
    assert tr.decisions[k].serviced == ("extinguish",)  # served on arrival, then gone
    assert cells[k + 1 : k + 3] == [(8, 3), (8, 2)] and tr.decisions[k + 2].serviced == ("assist",)
    assert [r for _, _, r in tr.served] == ["extinguish", "assist"]
    words = [r for d in tr.decisions for r in d.serviced if r in ("photo", "upload")]
    assert words[:5] == ["photo", "upload", "photo", "upload", "photo"]


def test_paper_mission_unchanged() -> None:
    """The issue's rule changes nothing on the paper's own story."""
    m = load_mission(ROOT / "missions" / "paper.toml")
    for heuristic in ("adaptive", "manhattan"):
        tr = fly(m, heuristic, steps=60)
        assert [r for _, _, r in tr.served] == ["assist", "extinguish"]
