"""``rhtl plan FLEET.toml``: the fleet on the grid world (:mod:`ground_station.fleet_grid`),
one JSON object per vehicle per step, then a status line for the fleet.

Per step and vehicle: ``step``, ``vehicle``, ``cell``, ``serviced``, ``target``, ``d_star``,
``deferred``, ``plan_ms`` (as for one vehicle), and ``waiting_on``, ``gave_way``,
``claims`` (``"request@x,y"``). The status line: ``status`` (``ok``, ``aborted``, ``stuck``,
``deadlock`` or ``violation``), ``served_by`` (``"request@x,y" -> [vehicle, step]``, from
the floor's truth), per-vehicle counts, ``min_separation_cells`` (the smallest Manhattan
distance between two vehicles over the run) and ``violations``, checked here from the
positions alone: two vehicles on one cell, two vehicles swapping cells, a request served
twice. A run with a violation exits 4, never "ok".
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections import defaultdict

from ground_station.fleet_grid import FleetStep, run_fleet_grid
from ground_station.grid_world import GridWorld, TimedTriggerError
from ground_station.planner.controller import Unsatisfiable
from ground_station.planner.fleet_planner import FleetPlanner
from rhtl.fleet import Fleet
from rhtl.grid import Cell

EXIT_OK, EXIT_BAD_INPUT, EXIT_UNSAT, EXIT_NO_PROGRESS = 0, 2, 3, 4


def _key(request: str, cell: Cell) -> str:
    return f"{request}@{cell[0]},{cell[1]}"


def _finite(x: float) -> float | None:
    return None if x == float("inf") else round(x, 6)


def plan_fleet(args: argparse.Namespace, fleet: Fleet) -> int:
    from ground_station.planner.ltl import LtlSyntaxError, NotCoSafeError

    try:
        GridWorld(fleet.shared, step_s=args.step_s)
    except TimedTriggerError as exc:
        print(f"rhtl plan: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    try:
        planner = FleetPlanner(fleet, heuristic=args.heuristic)
    except (LtlSyntaxError, NotCoSafeError, Unsatisfiable) as exc:
        who = _failing_vehicle(fleet, args.heuristic)
        msg = f"{fleet.source}: {who}: {exc}".replace("\n", " ")
        print(f"rhtl plan: {msg}", file=sys.stderr)
        if isinstance(exc, Unsatisfiable):
            print(
                json.dumps(
                    {"status": "unsatisfiable", "reason": msg, "steps": 0, "seed": args.seed}
                )
            )
            return EXIT_UNSAT
        return EXIT_BAD_INPUT
    out = sys.stdout
    paths: dict[str, list[Cell]] = defaultdict(list)
    seen_floor: dict[Cell, str] = {}
    served_by: dict[str, list] = {}
    served_count: dict[str, int] = defaultdict(int)
    waits: dict[str, int] = defaultdict(int)
    gave_way: dict[str, int] = defaultdict(int)
    violations: list[str] = []
    status, reason, steps = "ok", "", 0
    positions: dict[int, dict[str, Cell]] = defaultdict(dict)
    min_sep: int | None = None
    last: FleetStep | None = None
    for s in run_fleet_grid(
        fleet, args.steps, planner, step_s=args.step_s, timer=time.perf_counter
    ):
        fd, d = s.decision, s.decision.decision
        paths[s.vehicle].append(s.cell)
        seen_floor.update({c: r for c, r in s.sensed.items() if r != "free"})
        positions[s.step][s.vehicle] = s.cell
        for r in s.world_served:
            rk = _key(r, s.cell)
            if rk in served_by:
                violations.append(f"step {s.step}: {rk} served again by {s.vehicle}")
            served_by[rk] = [s.vehicle, s.step]
            served_count[s.vehicle] += 1
        for k2 in fd.served_again:
            violations.append(f"step {s.step}: {_key(*k2)} reported served twice ({s.vehicle})")
        waits[s.vehicle] += bool(fd.waiting_on)
        gave_way[s.vehicle] += fd.gave_way
        out.write(
            json.dumps(
                {
                    "step": s.step,
                    "vehicle": s.vehicle,
                    "cell": list(s.cell),
                    "serviced": list(d.serviced),
                    "target": list(d.target_cell),
                    "d_star": _finite(d.d_star),
                    "deferred": [x.to_json() for x in d.deferred],
                    "plan_ms": None if s.plan_ms is None else round(s.plan_ms, 3),
                    "waiting_on": list(fd.waiting_on),
                    "gave_way": fd.gave_way,
                    "claims": [_key(*k3) for k3 in fd.claims],
                }
            )
            + "\n"
        )
        steps = s.step + 1
        last = s
        if fd.deadlock:
            status, reason = "deadlock", f"deadlock: {fd.deadlock_reason}"
        elif d.status != "ok" and status == "ok":
            status, reason = d.status, f"{s.vehicle}: {d.reason}"
    for step, where in sorted(positions.items()):
        cells = list(where.values())
        if len(set(cells)) < len(cells):
            violations.append(f"step {step}: two vehicles on one cell {where}")
        before = positions.get(step - 1, {})
        for a in where:
            for b in where:
                if (
                    a < b
                    and before.get(a) == where[b]
                    and before.get(b) == where[a]
                    and where[a] != where[b]
                ):
                    violations.append(f"step {step}: {a} and {b} swapped cells")
        for i, ca in enumerate(cells):
            for cb in cells[i + 1 :]:
                dist = abs(ca[0] - cb[0]) + abs(ca[1] - cb[1])
                min_sep = dist if min_sep is None else min(min_sep, dist)
    if violations and status == "ok":
        status, reason = "violation", violations[0]
    del last
    end = {
        "status": status,
        "reason": reason,
        "steps": steps,
        "seed": args.seed,
        "served": len(served_by),
        "served_by": served_by,
        "vehicles": {
            v: {"served": served_count[v], "waits": waits[v], "gave_way": gave_way[v]}
            for v in fleet.names
        },
        "min_separation_cells": min_sep,
        "violations": violations,
    }
    out.write(json.dumps(end) + "\n")
    out.flush()
    if args.plot:
        from ground_station.plot import plot_trajectory

        try:
            plot_trajectory(
                fleet.shared,
                args.plot,
                sensed=seen_floor,
                vehicle_cells=dict(paths),
                title=f"{fleet.name} ({len(fleet.vehicles)} vehicles, {args.heuristic}, {steps} steps, {status})",
            )
        except OSError as exc:
            print(f"rhtl plan: --plot: cannot write {args.plot} ({exc})", file=sys.stderr)
            return EXIT_BAD_INPUT
    return EXIT_OK if status == "ok" else EXIT_NO_PROGRESS


def _failing_vehicle(fleet: Fleet, heuristic: str) -> str:
    """The key of the first vehicle whose global formula fails to build."""
    from ground_station.planner.controller import RecedingHorizonController
    from ground_station.planner.ltl import LtlSyntaxError, NotCoSafeError

    for v in fleet.vehicles:
        try:
            RecedingHorizonController(v.mission, heuristic)
        except (LtlSyntaxError, NotCoSafeError, Unsatisfiable):
            return f"[[vehicles]] #{v.index + 1} '{v.name}'.global (or [spec].global)"
    return "[spec].global"
