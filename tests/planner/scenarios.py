"""Scenario generators: missions built from the vehicle's own undisturbed path.

A random world (grid, static cells, φ_g, unsafe walls, window size) is flown first with
no service request at all; the cells the vehicle then visits, step by step, are where
the scenarios put their requests, so every request lies where the vehicle really goes
(or really sees), whatever the planner's choices:

* ``hidden``: a low-priority request on the path at step i, a high-priority one on a
  cell that comes into view only from that cell (in its window, not in the window of
  step i - 1): the issue's story of the paper mission, on random worlds.
* ``leaving``: a request appearing at step i on a cell of the window at step i that the
  window of step i + 1 no longer holds — it appears just as the vehicle leaves it.
* ``equal``: two requests of equal priority on the path, both in view together.
* ``static_neighbour``: a request on a neighbour of a static cell the path reaches,
  appearing a few steps before the vehicle gets there.
* ``walled``: a request near the path closed off by unsafe cells on every side (what
  the adaptive mode defers and the paper mode aborts on).

Pure functions of a seed; missions are TOML text so they can go through ``rhtl plan``
and ``rhtl run`` unchanged. ``flight=True`` uses only triggers a flight accepts (no
``at_step``): requests present from the start or ``after_visit``.
"""

from __future__ import annotations

import random
from dataclasses import dataclass

from ground_station.grid_world import GridWorld
from ground_station.planner.controller import RecedingHorizonController, Unsatisfiable
from rhtl.grid import Cell
from rhtl.mission import Mission, parse_mission

PRIORITY = {"assist": 0, "extinguish": 1, "rescue": 1}
FORMULAS = (
    "[]<> a && []<> b",
    "[]<> a && [](a -> (a U (!a U b)))",
    "[]<> (a && <> (b && <> c))",
    "[]<> a && []<> b && []<> c",
)
COLORS = {"a": "#00c800", "b": "#0000e6", "c": "#e600e6"}  # the projector's, well apart
FAMILIES = ("hidden", "leaving", "equal", "static_neighbour", "walled")


@dataclass(frozen=True)
class World:
    text: str  # the mission without service requests
    mission: Mission
    path: tuple[Cell, ...]  # the undisturbed cells, one per step


@dataclass(frozen=True)
class Scenario:
    family: str
    heuristic: str
    world: World
    text: str  # the mission with its requests
    requests: tuple[tuple[str, Cell], ...]

    @property
    def mission(self) -> Mission:
        return parse_mission(self.text, source=f"{self.family}.toml")


def wall_segments(
    rng: random.Random, size: tuple[int, int], taken: set[Cell], segments: int, length: int
) -> set[Cell]:
    """Up to ``segments`` straight wall segments of 2..``length`` cells, off ``taken``."""
    w, h = size
    walls: set[Cell] = set()
    for _ in range(rng.randint(0, segments)):
        x, y = rng.randrange(w), rng.randrange(h)
        dx, dy = rng.choice([(1, 0), (0, 1)])
        for i in range(rng.randint(2, length)):
            c = (x + i * dx, y + i * dy)
            if 0 <= c[0] < w and 0 <= c[1] < h and c not in taken:
                walls.add(c)
    return walls


def random_world(rng: random.Random, heuristic: str, steps: int = 120) -> World | None:
    """A random world and its undisturbed path; None when that run does not go well."""
    w, h = rng.randint(8, 14), rng.randint(8, 14)
    sensing = rng.choice([(5, 5), (5, 5), (3, 3), (5, 3), (7, 7)])
    cells = [(x, y) for x in range(w) for y in range(h)]
    rng.shuffle(cells)
    formula = rng.choice(FORMULAS)
    names = ["a", "b", "c"] if "c" in formula else ["a", "b"]
    static = {n: [cells.pop() for _ in range(rng.randint(1, 2))] for n in names}
    start = static["a"][0] if rng.random() < 0.5 else cells.pop()
    taken = {c for cs in static.values() for c in cs} | {start}
    walls = wall_segments(rng, (w, h), taken, segments=3, length=5)
    lines = [
        f"[grid]\nsize = [{w}, {h}]\ncell_m = 0.6",
        "[static]",
        *(f"{n} = {[list(c) for c in cs]}" for n, cs in static.items()),
        f"[vehicle]\nstart = {list(start)}\nsensing = [{sensing[0]}, {sensing[1]}]\naltitude_m = 1.0",
        f'[spec]\nglobal = "{formula}"\navoid = ["unsafe"]',
        "service = { " + ", ".join(f"{r} = {p}" for r, p in PRIORITY.items()) + " }",
        '[colors]\nrescue = "#ff8000"',
        *(f'{n} = "{COLORS[n]}"' for n in names),
    ]
    if walls:
        lines.append(f'[[dynamic]]\nrequest = "unsafe"\ncells = {[list(c) for c in sorted(walls)]}')
    text = "\n".join(lines) + "\n"
    mission = parse_mission(text, source="world.toml")
    try:
        ctl = RecedingHorizonController(mission, heuristic)
    except Unsatisfiable:
        return None
    world = GridWorld(mission)
    cell, path = mission.vehicle.start, []
    for k in range(steps):
        path.append(cell)
        world.visit(k, cell)
        d = ctl.decide(cell, world.sense(k, cell))
        if d.status != "ok":
            return None
        cell = d.next_cell
    if len(set(path)) < 6:
        return None
    return World(text, mission, tuple(path))


def _in_window(m: Mission, center: Cell, c: Cell) -> bool:
    hx, hy = m.vehicle.sensing[0] // 2, m.vehicle.sensing[1] // 2
    return abs(c[0] - center[0]) <= hx and abs(c[1] - center[1]) <= hy


def _free_cells(world: World) -> set[Cell]:
    m = world.mission
    blocked = set(m.static_label) | {m.vehicle.start}
    for d in m.dynamic:
        blocked |= set(d.cells)
    return {c for c in m.grid.cells() if c not in blocked}


def _entry(request: str, cells: list[Cell], appear: str = "") -> str:
    out = f'[[dynamic]]\nrequest = "{request}"\ncells = {[list(c) for c in cells]}\n'
    return out + (f"appear = {appear}\n" if appear else "")


def _appear(step: int, path: tuple[Cell, ...], flight: bool) -> str:
    """Present from ``step`` on: ``at_step``, or in flight ``after_visit`` of the cell
    the vehicle first reaches at that step (sensed by the decision taken there)."""
    if step <= 0:
        return ""
    if not flight:
        return f"{{ at_step = {step} }}"
    c = path[step]
    if path.index(c) != step:
        return ""  # not a first visit: present from the start instead
    return f"{{ after_visit = {list(c)} }}"


def scenario(
    family: str, world: World, heuristic: str, rng: random.Random, flight: bool = False
) -> Scenario | None:
    """One scenario of ``family`` on ``world`` (None when the world has no place for it)."""
    m, path = world.mission, world.path
    free = _free_cells(world)
    lead = min(len(path) - 3, 40)
    steps = list(range(3, lead))
    rng.shuffle(steps)
    entries: list[tuple[str, list[Cell], str]] = []
    for i in steps:
        c = path[i]
        if family == "hidden":
            if c not in free or path.index(c) != i or path[i - 1] == c:
                continue
            hidden = [
                x
                for x in sorted(free - {c})
                if _in_window(m, c, x)
                and not _in_window(m, path[i - 1], x)
                and all(not _in_window(m, path[j], x) for j in range(i))
            ]
            if not hidden:
                continue
            h = min(hidden, key=lambda x: (x not in path[i + 1 :], rng.random()))
            low = _appear(i - rng.randint(1, 3), path, flight)
            entries = [("extinguish", [c], low), ("assist", [h], "")]
            break
        if family == "leaving":
            nxt = path[i + 1]
            edge = [x for x in sorted(free) if _in_window(m, c, x) and not _in_window(m, nxt, x)]
            if not edge or nxt == c:
                continue
            if flight and path.index(c) != i:
                continue
            entries = [(rng.choice(list(PRIORITY)), [rng.choice(edge)], _appear(i, path, flight))]
            break
        if family == "equal":
            j = i + rng.randint(1, 3)
            if j >= len(path):
                continue
            a, b = c, path[j]
            if a == b or a not in free or b not in free or not _in_window(m, c, b):
                continue
            entries = [
                ("extinguish", [a], _appear(i - 1, path, flight)),
                ("rescue", [b], _appear(i - 1, path, flight)),
            ]
            break
        if family == "static_neighbour":
            if c not in m.static_label or path.index(c) != i:
                continue
            nbrs = [
                (c[0] + dx, c[1] + dy)
                for dx, dy in ((1, 0), (-1, 0), (0, 1), (0, -1))
                if (c[0] + dx, c[1] + dy) in free
            ]
            if not nbrs:
                continue
            k = max(1, i - rng.randint(1, 4))
            entries = [(rng.choice(list(PRIORITY)), [rng.choice(nbrs)], _appear(k, path, flight))]
            break
        if family == "walled":
            around = [x for x in sorted(free) if _in_window(m, c, x) and x != c]
            rng.shuffle(around)
            for x in around:
                ring = [(x[0] + dx, x[1] + dy) for dx, dy in ((1, 0), (-1, 0), (0, 1), (0, -1))]
                ring = [r for r in ring if m.grid.contains(r)]
                if all(r in free and r not in path[: i + 1] for r in ring):
                    entries = [
                        ("unsafe", ring, ""),
                        (rng.choice(list(PRIORITY)), [x], _appear(i, path, flight)),
                    ]
                    break
            if entries:
                break
    if not entries:
        return None
    text = world.text + "".join(_entry(r, cs, a) for r, cs, a in entries)
    requests = tuple((r, cs[0]) for r, cs, _ in entries if r in PRIORITY)
    return Scenario(family, heuristic, world, text, requests)
