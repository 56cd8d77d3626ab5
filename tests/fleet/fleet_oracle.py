"""Checks of a fleet's grid run from the positions and the floor alone, not the planner:
legal moves, one vehicle per cell, no swaps, never on an avoidance cell, each request
served once, and each vehicle's static word against its formula by the paper's
definitions of the operators (Sec. II), for the formula shapes the tests use."""

from __future__ import annotations

import re
from collections import defaultdict
from dataclasses import dataclass, field

from ground_station.fleet_grid import run_fleet_grid
from ground_station.planner.fleet_planner import FleetPlanner
from rhtl.fleet import Fleet

Cell = tuple[int, int]


@dataclass
class FleetRun:
    status: str = "ok"
    reason: str = ""
    steps: int = 0
    words: dict[str, list[str | None]] = field(default_factory=dict)  # per step: static label
    served: list[tuple[str, Cell, str, int]] = field(default_factory=list)  # world truth
    reported: list[tuple[str, Cell, str, int]] = field(default_factory=list)  # planners
    min_separation: int | None = None
    gave_way: int = 0
    waits: int = 0


def rising(word: list[str | None], prop: str) -> int:
    """How many times the word enters ``prop`` (visits, stutter collapsed)."""
    return sum(1 for i, w in enumerate(word) if w == prop and (i == 0 or word[i - 1] != prop))


def violates_photo_upload(word: list[str | None], a: str, b: str) -> int | None:
    """[](a -> (a U (!a U b))) on the finite word, from the definition of U: at every a
    position, a holds until some k where (!a U b) holds, i.e. after the a's end, !a holds
    until b. Returns the first position where it is violated on this prefix, or None
    (an obligation still open at the end is not a violation of the prefix)."""
    n = len(word)
    for i in range(n):
        if word[i] != a:
            continue
        j = i
        while j < n and word[j] == a:
            j += 1
        while j < n and word[j] != b:
            if word[j] == a:
                return i  # a again before b
            j += 1
    return None


def check_formula(formula: str, word: list[str | None], min_visits: int) -> str | None:
    """The shapes ``[]<> a``, ``[](a -> (a U (!a U b)))``, ``[] !c`` joined by &&."""
    for part in (p.strip() for p in formula.split("&&")):
        if m := re.fullmatch(r"\[\]<> (\w+)", part):
            if rising(word, m[1]) < min_visits:
                return f"{part}: {m[1]} visited {rising(word, m[1])} times (< {min_visits})"
        elif m := re.fullmatch(r"\[\]\((\w+) -> \(\1 U \(!\1 U (\w+)\)\)\)", part):
            bad = violates_photo_upload(word, m[1], m[2])
            if bad is not None:
                return f"{part}: violated at step {bad}"
        elif m := re.fullmatch(r"\[\] !(\w+)", part):
            if m[1] in word:
                return f"{part}: {m[1]} visited at step {word.index(m[1])}"
        else:
            raise AssertionError(f"the oracle does not know the shape {part!r}")
    return None


def run_and_check(fleet: Fleet, steps: int, heuristic: str = "adaptive") -> FleetRun:
    """Run and assert every safety property; returns the run for liveness checks."""
    planner = FleetPlanner(fleet, heuristic)
    shared = fleet.shared
    static = shared.static_label
    avoid_now = {
        c
        for d in shared.dynamic
        if d.request in shared.spec.avoid and d.appear is None
        for c in d.cells
    }
    out = FleetRun(words={v: [] for v in fleet.names})
    pos: dict[int, dict[str, Cell]] = defaultdict(dict)
    nxt: dict[str, Cell] = {}
    for s in run_fleet_grid(fleet, steps, planner):
        k, v, cell = s.step, s.vehicle, s.cell
        fd = s.decision
        assert shared.grid.contains(cell)
        assert cell not in avoid_now, f"step {k}: {v} on avoidance cell {cell}"
        if v in nxt:
            assert nxt[v] == cell
        n = fd.next_cell
        assert abs(n[0] - cell[0]) + abs(n[1] - cell[1]) <= 1, f"step {k}: {v} jumps {cell}->{n}"
        nxt[v] = n
        pos[k][v] = cell
        out.words[v].append(static.get(cell))
        out.served += [(r, cell, v, k) for r in s.world_served]
        out.reported += [(r, c, v, k) for r, c in fd.served]
        out.gave_way += fd.gave_way
        out.waits += bool(fd.waiting_on)
        assert not fd.served_again, fd
        out.steps = k + 1
        if fd.deadlock:
            out.status, out.reason = "deadlock", fd.deadlock_reason
        elif fd.decision.status != "ok" and out.status == "ok":
            out.status, out.reason = fd.decision.status, f"{v}: {fd.decision.reason}"
    for k, where in pos.items():
        cells = list(where.values())
        assert len(set(cells)) == len(cells), f"step {k}: two vehicles on one cell: {where}"
        before = pos.get(k - 1, {})
        for a in where:
            for b in where:
                if a != b and before.get(a) == where[b] and before.get(b) == where[a]:
                    raise AssertionError(f"step {k}: {a} and {b} swapped cells")
        for i, ca in enumerate(cells):
            for cb in cells[i + 1 :]:
                d = abs(ca[0] - cb[0]) + abs(ca[1] - cb[1])
                out.min_separation = d if out.min_separation is None else min(out.min_separation, d)
    keys = [(r, c) for r, c, _, _ in out.served]
    assert len(keys) == len(set(keys)), f"served twice: {out.served}"
    rkeys = [(r, c) for r, c, _, _ in out.reported]
    assert len(rkeys) == len(set(rkeys)), f"reported served twice: {out.reported}"
    # what the planners report served is what the floor says, vehicle by vehicle
    assert sorted((r, c, v) for r, c, v, _ in out.reported) == sorted(
        (r, c, v) for r, c, v, _ in out.served
    ), (out.reported, out.served)
    return out
