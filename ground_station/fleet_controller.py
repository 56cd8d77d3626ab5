"""One vehicle's view of a :class:`~ground_station.planner.fleet_planner.FleetPlanner`, as
the :class:`~ground_station.mission_runner.Controller` a ``MissionRunner`` takes.

A fleet flight runs one ``MissionRunner`` per vehicle (each with its own flight interface,
motion-capture tracker and vision input), all sharing one ``FleetPlanner``. Design:

* Decisions are serialised by one lock, so a decision always sees every other vehicle's
  latest commitment (the fleet's separation argument, docs/architecture.md "A fleet",
  needs that); a decision takes milliseconds, a cell flight seconds.
* The stamp of a decision (claims and their ``ttl``) is the injected clock's time.
* Motion capture between decisions keeps the vehicle's reservation on the cell it is
  really in (:meth:`on_pose`, a ``PoseStream`` listener).
* Every :class:`~ground_station.planner.fleet_planner.FleetDecision` goes to
  ``on_fleet_decision`` (a recorder, the claim publisher) outside the lock.
* A deadlock nobody can break comes back as a ``stuck`` decision (the runner lands that
  vehicle and the run is not "ok").
"""

from __future__ import annotations

import dataclasses
import threading
from collections.abc import Callable, Mapping
from typing import Any

from ground_station.mission_runner import decision_to_json, sensed_to_json
from ground_station.planner.controller import Decision
from ground_station.planner.fleet_planner import FleetDecision, FleetPlanner
from rhtl.clock import Clock
from rhtl.grid import Cell
from rhtl.messages import MocapPose


class FleetVehicleController:
    """``decide(cell, sensed)`` for vehicle ``vehicle`` of ``planner``."""

    def __init__(
        self,
        planner: FleetPlanner,
        vehicle: str,
        clock: Clock,
        lock: threading.Lock,
        on_fleet_decision: Callable[[FleetDecision], None] | None = None,
        journal: Callable[[dict[str, Any]], None] | None = None,
    ) -> None:
        """``journal`` gets, inside the lock (so in the order the planner saw them), every
        input that changed the planner: each decision with its inputs and result, and each
        motion-capture move that changed a reservation; ``rhtl replay`` feeds them to a
        fresh planner and compares."""
        self.planner = planner
        self.vehicle = vehicle
        self.clock = clock
        self.lock = lock
        self.on_fleet_decision = on_fleet_decision
        self.journal = journal
        self.grid = planner.fleet.vehicle(vehicle).mission.grid
        self.last: FleetDecision | None = None

    def decide(self, cell: Cell, sensed: Mapping[Cell, str]) -> Decision:
        with self.lock:
            now = self.clock.now_s()
            fd = self.planner.decide(self.vehicle, cell, sensed, now)
            if self.journal is not None:
                self.journal(journal_decision(self.vehicle, cell, sensed, now, fd))
        self.last = fd
        if self.on_fleet_decision is not None:
            self.on_fleet_decision(fd)
        if fd.deadlock:
            return dataclasses.replace(
                fd.decision,
                status="stuck",
                next_cell=fd.decision.cell,
                reason=f"deadlock: {fd.deadlock_reason}",
            )
        return fd.decision

    def on_pose(self, pose: MocapPose) -> None:
        cell = self.grid.cell_at_enu_m(pose.pos_enu_m[0], pose.pos_enu_m[1])
        if cell is not None:
            with self.lock:
                if self.planner.moved(self.vehicle, cell) and self.journal is not None:
                    self.journal({"kind": "moved", "vehicle": self.vehicle, "cell": list(cell)})


def journal_decision(
    vehicle: str, cell: Cell, sensed: Mapping[Cell, str], now: float, fd: FleetDecision
) -> dict[str, Any]:
    """One decision of the fleet journal: its inputs and what the planner decided."""
    return {
        "kind": "decide",
        "vehicle": vehicle,
        "cell": list(cell),
        "sensed": sensed_to_json(sensed),
        "stamp": now,
        "decision": decision_to_json(fd.decision),
        "waiting_on": list(fd.waiting_on),
        "gave_way": fd.gave_way,
        "claims": [[r, list(c)] for r, c in fd.claims],
        "served": [[r, list(c)] for r, c in fd.served],
        "deadlock": list(fd.deadlock),
    }
