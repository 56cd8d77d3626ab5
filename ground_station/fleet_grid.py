"""``rhtl plan`` for a fleet: every vehicle on the grid world, without physics.

One :class:`~ground_station.grid_world.GridWorld` (one floor: a request served by one
vehicle is served for all, an ``after_visit`` trigger fires on any vehicle's visit) and
one :class:`~ground_station.planner.fleet_planner.FleetPlanner`. At every step the
vehicles decide one after the other in file order (each sees the cells the earlier ones
committed to), then all move at once.

Design decisions:

* The truth is the world's, not the planners': :meth:`GridWorld.visit` says which
  request a vehicle really served on arrival; the run records both, so a test can check
  that no request was served twice and that the served-by the planner reports is the
  world's.
* Each vehicle senses with its own window (its own ``sensing``); static cells read
  "free", as for one vehicle.
* Pure apart from the caller's clock: :func:`run_fleet_grid` takes an optional
  ``timer`` (``time.perf_counter`` in the CLI and benchmarks) to measure each decision.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from dataclasses import dataclass

from ground_station.grid_world import GridWorld
from ground_station.planner.fleet_planner import FleetDecision, FleetPlanner
from rhtl.fleet import Fleet
from rhtl.grid import Cell


@dataclass(frozen=True)
class FleetStep:
    step: int
    vehicle: str
    cell: Cell
    world_served: tuple[str, ...]  # what the floor says this vehicle served on arrival
    decision: FleetDecision
    plan_ms: float | None
    sensed: dict[Cell, str]  # what its camera saw (the planner's input before the fleet rules)


def sense(world: GridWorld, step: int, fleet: Fleet, vehicle: str, cell: Cell) -> dict[Cell, str]:
    """A perfect camera on ``vehicle`` at ``cell``: every cell of its own window."""
    m = fleet.vehicle(vehicle).mission
    floor = world.floor(step)
    return {c: floor.get(c, "free") for c in m.grid.window(cell, m.vehicle.sensing)}


def run_fleet_grid(
    fleet: Fleet,
    steps: int,
    planner: FleetPlanner,
    *,
    step_s: float | None = None,
    timer: Callable[[], float] | None = None,
) -> Iterator[FleetStep]:
    """Yield one :class:`FleetStep` per vehicle per step; stops after the step in which a
    vehicle's decision is not "ok" or a deadlock nobody could break is reported."""
    world = GridWorld(fleet.shared, step_s=step_s)
    cells = {v.name: v.vehicle.start for v in fleet.vehicles}
    for k in range(steps):
        nxt: dict[str, Cell] = {}
        stop = False
        for v in fleet.vehicles:
            cell = cells[v.name]
            served = world.visit(k, cell)
            sensed = sense(world, k, fleet, v.name, cell)
            t0 = timer() if timer else 0.0
            fd = planner.decide(v.name, cell, sensed, float(k))
            ms = (timer() - t0) * 1000.0 if timer else None
            nxt[v.name] = fd.next_cell
            yield FleetStep(k, v.name, cell, served, fd, ms, sensed)
            stop = stop or fd.decision.status != "ok" or bool(fd.deadlock)
        if stop:
            return
        cells = nxt
