"""Fleet planner benchmark: per-decision planner time (p50/p99/max) of each vehicle, and
dynamic service requests the fleet serves per simulated minute, for 1, 2 and 4 vehicles
on the paper's world (Example III.1) with requests appearing all over the floor.

    python benchmarks/bench_fleet_planner.py [--steps N] [--step-s S]

The world: the paper's grid, static requests and unsafe cells; every ``--every`` steps an
``assist`` or ``extinguish`` appears on a random free cell (seeded, the same for every
fleet size; ``--every``, default 2, more than one vehicle can serve), so what is served
depends on how fast the fleet covers the floor. Simulated
time is ``steps × step_s`` (a nominal cell-to-cell time; ``--step-s``, default 1.7 s, the mean
cell-to-cell time of ``bench_flight.py`` on the bundled SITL). Each vehicle's decision is
timed around ``FleetPlanner.decide`` (its controller plus the fleet rules). Prints one
JSON document.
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

from ground_station.fleet_grid import run_fleet_grid
from ground_station.planner.fleet_planner import FleetPlanner
from rhtl.fleet import parse_fleet

ROOT = Path(__file__).resolve().parents[1]
STARTS = [(3, 1), (7, 1), (1, 4), (8, 10)]


def fleet_text(n: int, steps: int, every: int, seed: int = 7) -> str:
    paper = (ROOT / "missions" / "paper.toml").read_text()
    head = paper[paper.index("[grid]") : paper.index("[vehicle]")]
    spec = paper[paper.index("[spec]") : paper.index("[[dynamic]]")]
    unsafe = paper[
        paper.index("[[dynamic]]") : paper.index("[[dynamic]]", paper.index("[[dynamic]]") + 1)
    ]
    rng = random.Random(seed)
    taken = {(3, 1), (5, 10), (9, 7), *STARTS}
    taken |= {(2, 8), (3, 8), (4, 8), (5, 8), (3, 7), (4, 7), (6, 9), (7, 8), (9, 6)}
    # not next to a static or unsafe cell: a request there can close the only way in
    # (an abort of the single-vehicle planner too, not what this measures)
    near = {(x + dx, y + dy) for x, y in taken for dx in (-1, 0, 1) for dy in (-1, 0, 1)}
    free = [(x, y) for x in range(11) for y in range(12) if (x, y) not in near]
    entries = []
    for k in range(0, steps, every):
        c = rng.choice(free)
        r = rng.choice(["assist", "extinguish"])
        entries.append(
            f'[[dynamic]]\nrequest = "{r}"\ncells = [{list(c)}]\nappear = {{ at_step = {k} }}\n'
        )
    vehicles = [
        f'[[vehicles]]\nname = "v{i}"\nstart = {list(s)}\nsensing = [5, 5]\naltitude_m = 1.2\n'
        for i, s in enumerate(STARTS[:n])
    ]
    return head + spec + unsafe + "\n" + "\n".join(entries) + "\n" + "\n".join(vehicles)


def pct(xs: list[float], q: float) -> float:
    xs = sorted(xs)
    return xs[min(len(xs) - 1, round(q * (len(xs) - 1)))]


def bench(n: int, steps: int, step_s: float, every: int) -> dict:
    fleet = parse_fleet(fleet_text(n, steps, every), source=f"bench fleet of {n}")
    planner = FleetPlanner(fleet)
    times: dict[str, list[float]] = {v: [] for v in fleet.names}
    served: dict[str, int] = {v: 0 for v in fleet.names}
    last_step = 0
    status = "ok"
    waits = 0
    for s in run_fleet_grid(fleet, steps, planner, timer=time.perf_counter):
        assert s.plan_ms is not None
        times[s.vehicle].append(s.plan_ms)
        served[s.vehicle] += len(s.world_served)
        waits += bool(s.decision.waiting_on)
        last_step = s.step
        if s.decision.decision.status != "ok" or s.decision.deadlock:
            status = s.decision.deadlock_reason or s.decision.decision.reason
    minutes = (last_step + 1) * step_s / 60.0
    total = sum(served.values())
    return {
        "vehicles": n,
        "steps": last_step + 1,
        "status": status,
        "simulated_min": round(minutes, 2),
        "served": total,
        "served_per_sim_min": round(total / minutes, 3),
        "served_by": served,
        "decisions_waiting": waits,
        "decide_ms": {
            v: {
                "p50": round(statistics.median(t), 3),
                "p99": round(pct(t, 0.99), 3),
                "max": round(max(t), 3),
                "n": len(t),
            }
            for v, t in times.items()
        },
    }


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--steps", type=int, default=600)
    ap.add_argument("--step-s", type=float, default=1.7)
    ap.add_argument("--every", type=int, default=2, help="a new request every N steps")
    args = ap.parse_args()
    runs = [bench(n, args.steps, args.step_s, args.every) for n in (1, 2, 4)]
    one = runs[0]["served_per_sim_min"] or float("nan")
    for r in runs:
        r["served_vs_one_vehicle"] = round(r["served_per_sim_min"] / one, 3)
    print(
        json.dumps(
            {
                "benchmark": "fleet_planner",
                "python": sys.version.split()[0],
                "machine": platform.machine(),
                "cpus": os.cpu_count(),
                "step_s": args.step_s,
                "request_every_steps": args.every,
                "runs": runs,
            },
            indent=2,
        )
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
