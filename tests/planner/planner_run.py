"""Test helper: run a controller in the grid world and collect what happened."""

from __future__ import annotations

from dataclasses import dataclass, field

from ground_station.grid_world import GridWorld
from ground_station.planner.controller import Decision, RecedingHorizonController
from rhtl.grid import Cell
from rhtl.mission import Mission


@dataclass
class Run:
    decisions: list[Decision] = field(default_factory=list)
    floors: list[dict[Cell, str]] = field(default_factory=list)  # floor at each step
    sensed: list[dict[Cell, str]] = field(default_factory=list)

    @property
    def cells(self) -> list[Cell]:
        return [d.cell for d in self.decisions]

    @property
    def serviced(self) -> list[tuple[int, str]]:
        return [(k, r) for k, d in enumerate(self.decisions) for r in d.serviced]


def run_grid(
    mission: Mission,
    heuristic: str,
    steps: int,
    ctl: RecedingHorizonController | None = None,
    stop_on_status: bool = True,
    shown_after_service: int = 1,
) -> Run:
    ctl = ctl or RecedingHorizonController(mission, heuristic)
    world = GridWorld(mission, shown_after_service=shown_after_service)
    run = Run()
    cell = mission.vehicle.start
    for k in range(steps):
        run.floors.append(world.floor(k))
        world.visit(k, cell)
        sensed = world.sense(k, cell)
        run.sensed.append(sensed)
        d = ctl.decide(cell, sensed)
        run.decisions.append(d)
        if d.status != "ok" and stop_on_status:
            break
        cell = d.next_cell
    return run
