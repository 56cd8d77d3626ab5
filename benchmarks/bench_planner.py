"""Planner benchmark: offline time (parse, translate, G, fd) and online step time
(p50/p99/max) on the paper mission and on 64x64 grids, both heuristics, plus a small
table of step cost against window and grid size. Prints one JSON document.

    python benchmarks/bench_planner.py [--quick]

"online_cold" runs start with the translator caches cleared, so first-sight DFA
translations are inside the step times, as in a fresh flight; "online_warm" repeats the
same run with the caches full (the planner's own cost). Offline = parse + translate
(caches cleared) + T + G + pruning + fd.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import random
import statistics
import sys
import time
from pathlib import Path

import ground_station.planner.ltl as ltl
from ground_station.grid_world import GridWorld
from ground_station.planner.controller import RecedingHorizonController
from rhtl.mission import load_mission, parse_mission

ROOT = Path(__file__).resolve().parents[1]
PAPER = ROOT / "missions" / "paper.toml"
STATIC_KINDS = ["photo", "upload", "charge", "survey"]
SERVICE = {"assist": 0, "extinguish": 1, "repair": 2, "inspect": 3}
AVOID = ["unsafe", "hazard"]
COLORS = {
    "charge": "#ff8800",
    "survey": "#8800ff",
    "repair": "#884400",
    "inspect": "#ff00ff",
    "hazard": "#444444",
}


def clear_translator_caches() -> None:
    for name in ("_buchi_from_text", "_buchi_cached", "_dfa_from_text", "_dfa_cached"):
        fn = getattr(ltl, name, None)
        if fn is not None and hasattr(fn, "cache_clear"):
            fn.cache_clear()


def big_mission_text(size: int, window: int, seed: int = 1) -> str:
    """size x size grid, 12 static cells of 4 kinds, 6 dynamic request kinds (2 avoided,
    4 serviced with distinct priorities), wall segments, requests on a schedule."""
    rng = random.Random(seed)
    cells = [(x, y) for x in range(size) for y in range(size)]
    rng.shuffle(cells)
    static = {k: [cells.pop() for _ in range(3)] for k in STATIC_KINDS}
    start = cells.pop()
    taken = {c for cs in static.values() for c in cs} | {start}
    walls: dict[str, set] = {a: set() for a in AVOID}
    for i in range(size * size // 60):
        x, y = rng.randrange(size), rng.randrange(size)
        dx, dy = rng.choice([(1, 0), (0, 1)])
        for j in range(rng.randint(3, 8)):
            c = (x + j * dx, y + j * dy)
            if c[0] < size and c[1] < size and c not in taken:
                walls[AVOID[i % 2]].add(c)
    blocked = taken | walls["unsafe"] | walls["hazard"]
    free = [c for c in cells if c not in blocked]
    lines = [
        f'name = "bench {size}x{size}, window {window}"',
        f"[grid]\nsize = [{size}, {size}]",
        "[static]",
        *(f"{k} = {[list(c) for c in cs]}" for k, cs in static.items()),
        f"[vehicle]\nstart = {list(start)}\nsensing = [{window}, {window}]",
        "[spec]",
        'global = "' + " && ".join(f"[]<> {k}" for k in STATIC_KINDS) + '"',
        f"avoid = {json.dumps(AVOID)}",
        "service = { " + ", ".join(f"{k} = {v}" for k, v in SERVICE.items()) + " }",
        "[colors]",
        *(f'{k} = "{v}"' for k, v in COLORS.items()),
    ]
    for a in AVOID:
        if walls[a]:
            lines.append(
                f'[[dynamic]]\nrequest = "{a}"\ncells = {[list(c) for c in sorted(walls[a])]}'
            )
    for i in range(size * size // 40):
        req = list(SERVICE)[i % 4]
        lines.append(
            f'[[dynamic]]\nrequest = "{req}"\ncells = [{list(free.pop())}]\n'
            f"appear = {{ at_step = {rng.randint(0, 300)} }}"
        )
    return "\n".join(lines) + "\n"


def offline_ms(text: str, heuristic: str, repeats: int) -> dict:
    times, cpu = [], []
    for _ in range(repeats):
        clear_translator_caches()
        t0, c0 = time.perf_counter(), time.thread_time()
        RecedingHorizonController(parse_mission(text, source="bench"), heuristic)
        times.append((time.perf_counter() - t0) * 1000)
        cpu.append((time.thread_time() - c0) * 1000)
    return {
        "median": round(statistics.median(times), 3),
        "max": round(max(times), 3),
        "cpu_median": round(statistics.median(cpu), 3),
    }


def online(mission, heuristic: str, steps: int, clear: bool = True) -> dict:
    """Closed-loop run in the grid world; ``clear`` empties the translator caches first
    (cold: first-sight DFA translations are inside the step times)."""
    if clear:
        clear_translator_caches()
    ctl = RecedingHorizonController(mission, heuristic)
    world = GridWorld(mission)
    cell = mission.vehicle.start
    times: list[float] = []
    cpu: list[float] = []
    status = "ok"
    visits = 0
    for k in range(steps):
        world.visit(k, cell)
        sensed = world.sense(k, cell)
        t0, c0 = time.perf_counter(), time.thread_time()
        d = ctl.decide(cell, sensed)
        times.append((time.perf_counter() - t0) * 1000)
        cpu.append((time.thread_time() - c0) * 1000)
        visits += len(d.serviced)
        if d.status != "ok":
            status = d.status
            break
        cell = d.next_cell
    return {
        "steps": len(times),
        "status": status,
        "serviced": visits,
        **_pct(times),
        "cpu": _pct(cpu),
    }


def _pct(xs: list[float]) -> dict:
    xs = sorted(xs)
    return {
        "p50_ms": round(xs[len(xs) // 2], 3),
        "p99_ms": round(xs[min(len(xs) - 1, int(0.99 * len(xs)))], 3),
        "max_ms": round(xs[-1], 3),
    }


def main(argv: list[str]) -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true", help="fewer steps (a smoke run)")
    args = ap.parse_args(argv)
    steps = 120 if args.quick else 400
    paper_text = PAPER.read_text()
    out: dict = {
        "machine": platform.processor() or platform.machine(),
        "python": platform.python_version(),
        "load_avg_1min": round(os.getloadavg()[0], 2),
        "cpu_count": os.cpu_count(),
        "note": "step times are wall clock (perf_counter); 'cpu' is the thread's CPU time",
    }
    paper = load_mission(PAPER)
    out["paper"] = {
        h: {
            "offline_ms": offline_ms(paper_text, h, 20),
            "online_cold": online(paper, h, steps),
            "online_warm": online(paper, h, steps, clear=False),
        }
        for h in ("adaptive", "manhattan")
    }
    out["grid64"] = {}
    for window, seed in ((11, 4), (21, 5)):  # seeds where the adaptive run lasts the whole horizon
        text = big_mission_text(64, window, seed=seed)
        m = parse_mission(text, source=f"bench64w{window}")
        out["grid64"][f"window{window}"] = {
            "seed": seed,
            **{
                h: {
                    "offline_ms": offline_ms(text, h, 3),
                    "online_cold": online(m, h, steps),
                    "online_warm": online(m, h, steps, clear=False),
                }
                for h in ("adaptive", "manhattan")
            },
        }
    table = []
    for size in (16, 32, 64):
        for window in (5, 11, 21):
            if window > size:
                continue
            m = parse_mission(big_mission_text(size, window, seed=2), source="table")
            r = online(m, "adaptive", steps // 2, clear=False)
            table.append(
                {
                    "grid": size,
                    "window": window,
                    "steps": r["steps"],
                    "p50_ms": r["p50_ms"],
                    "p99_ms": r["p99_ms"],
                    "max_ms": r["max_ms"],
                    "cpu_p99_ms": r["cpu"]["p99_ms"],
                }
            )
    out["cost_table_adaptive"] = table
    json.dump(out, sys.stdout, indent=1)
    print()
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
