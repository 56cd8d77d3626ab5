"""``rhtl plan MISSION.toml --steps N [--heuristic adaptive|manhattan] [--seed S]
[--step-s SECONDS] [--plot out.png]``: run the receding-horizon planner on the grid,
without physics, and print one JSON object a step, then a status line. A fleet file
(``[[vehicles]]``) runs every vehicle (:mod:`ground_station.cli_plan_fleet`).

Exit status: 0 ok, 2 bad input, 3 unsatisfiable global mission, 4 aborted or stuck.

Design decisions:

* The world is :class:`~ground_station.grid_world.GridWorld` (scripted dynamic requests,
  perfect sensing). It is deterministic, so ``--seed`` changes nothing; it is accepted
  for interface stability with randomised worlds and echoed in the status line.
* ``appear = { at_s = t }`` needs a nominal step duration: without ``--step-s`` the run
  is refused (exit 2) with a message naming the field.
* ``plan_ms`` is measured here, around ``decide`` (the controller has no clock).
* ``d_star`` is ``null`` when infinite (JSON has no infinity).
* ``deferred`` lists, at every step, the service requests in sight that the decision
  left out of φ_l (adaptive mode), as ``{"request", "cell", "why"}``, the same objects as
  the decision log of ``rhtl run``; the status line counts the requests served and the
  distinct ``(request, cell)`` pairs deferred.
"""

from __future__ import annotations

import argparse
import json
import sys
import time

from ground_station.grid_world import GridWorld, TimedTriggerError
from ground_station.planner.controller import HEURISTICS, RecedingHorizonController, Unsatisfiable
from rhtl.cli_options import int_in, number_in, seed
from rhtl.cli_usage import OneLineParser
from rhtl.fleet import load_fleet
from rhtl.mission import MissionError

EXIT_OK, EXIT_BAD_INPUT, EXIT_UNSAT, EXIT_NO_PROGRESS = 0, 2, 3, 4


def _parser() -> argparse.ArgumentParser:
    p = OneLineParser(
        prog="rhtl plan", description="Run the receding-horizon planner on the grid (no physics)."
    )
    p.add_argument("mission", help="mission TOML file")
    p.add_argument(
        "--steps",
        type=int_in(1, 10**7, "a number of steps"),
        required=True,
        help="number of planner steps (step 0 is the start)",
    )
    p.add_argument(
        "--heuristic",
        choices=HEURISTICS,
        default="adaptive",
        help="adaptive (default: known-map shortest paths) or manhattan (the paper)",
    )
    p.add_argument(
        "--seed", type=seed, default=0, help="world seed (the grid world is deterministic; echoed)"
    )
    p.add_argument(
        "--step-s",
        type=number_in(0.0, 3600.0, "number of seconds", above=True),
        default=None,
        help="nominal seconds per step, to map appear = { at_s = t } to a step",
    )
    p.add_argument(
        "--plot", default=None, metavar="OUT.png", help="write the grid, requests and path"
    )
    return p


def _err(msg: str) -> None:
    print(f"rhtl plan: {msg}", file=sys.stderr)


def _finite(x: float) -> float | None:
    return None if x == float("inf") else round(x, 6)


def main(argv: list[str]) -> int:
    args = _parser().parse_args(argv)
    if args.plot:
        from rhtl.cli_usage import unwritable

        why = unwritable(args.plot)
        if why:
            _err(f"--plot {args.plot}: {why}")
            return EXIT_BAD_INPUT
    try:
        fleet = load_fleet(args.mission)
        if fleet.is_fleet:
            from ground_station.cli_plan_fleet import plan_fleet

            return plan_fleet(args, fleet)
        mission = fleet.shared
        world = GridWorld(mission, step_s=args.step_s)
    except (MissionError, TimedTriggerError) as exc:
        _err(str(exc))
        return EXIT_BAD_INPUT
    from ground_station.planner.ltl import LtlSyntaxError, NotCoSafeError

    try:
        ctl = RecedingHorizonController(mission, heuristic=args.heuristic)
    except (LtlSyntaxError, NotCoSafeError) as exc:
        _err(f"{mission.source}: [spec].global: {exc}".replace("\n", " "))
        return EXIT_BAD_INPUT
    except MissionError as exc:  # e.g. a misspelt proposition
        _err(str(exc))
        return EXIT_BAD_INPUT
    except Unsatisfiable as exc:
        _err(str(exc))
        print(
            json.dumps(
                {"status": "unsatisfiable", "reason": str(exc), "steps": 0, "seed": args.seed}
            )
        )
        return EXIT_UNSAT

    out = sys.stdout
    cell = mission.vehicle.start
    path = [cell]
    seen_floor: dict[tuple[int, int], str] = {}
    status, reason, steps = "ok", "", 0
    served = 0
    deferred: set[tuple[str, tuple[int, int]]] = set()
    for k in range(args.steps):
        world.visit(k, cell)
        sensed = world.sense(k, cell)
        seen_floor.update({c: r for c, r in sensed.items() if r != "free"})
        t0 = time.perf_counter()
        d = ctl.decide(cell, sensed)
        plan_ms = (time.perf_counter() - t0) * 1000.0
        served += len(d.serviced)
        deferred.update((x.request, x.cell) for x in d.deferred)
        out.write(
            json.dumps(
                {
                    "step": k,
                    "cell": list(cell),
                    "serviced": list(d.serviced),
                    "target": list(d.target_cell),
                    "d_star": _finite(d.d_star),
                    "deferred": [x.to_json() for x in d.deferred],
                    "plan_ms": round(plan_ms, 3),
                }
            )
            + "\n"
        )
        steps = k + 1
        if d.status != "ok":
            status, reason = d.status, d.reason
            break
        cell = d.next_cell
        path.append(cell)
    end = {"status": status, "reason": reason, "steps": steps, "seed": args.seed}
    out.write(json.dumps({**end, "served": served, "deferred": len(deferred)}) + "\n")
    out.flush()
    if args.plot:
        from ground_station.plot import plot_trajectory

        try:
            plot_trajectory(
                mission,
                args.plot,
                cells=path,
                sensed=seen_floor,
                title=f"{mission.name} ({args.heuristic}, {steps} steps, {status})",
            )
        except OSError as exc:
            _err(f"--plot: cannot write {args.plot} ({exc})")
            return EXIT_BAD_INPUT
    return EXIT_OK if status == "ok" else EXIT_NO_PROGRESS
