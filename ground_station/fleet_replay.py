"""``rhtl replay DIR`` for a fleet run: feed the recorded fleet journal to a fresh
:class:`~ground_station.planner.fleet_planner.FleetPlanner` and compare every decision.

The journal (topic :data:`JOURNAL_TOPIC` of ``run.mcap``) holds, in the order the planner
saw them, each decision's inputs (vehicle, cell, sensed window, stamp) and result, and each
motion-capture move that changed a reservation. Unlike the single-vehicle replay, the
sensed windows are taken from the journal rather than rebuilt from the recorded vision
observations (the per-vehicle observations are recorded too; rebuilding from them is a
follow-up). The planner's parameters come from the recording's ``run`` metadata.
"""

from __future__ import annotations

import json
from collections.abc import Iterable, Mapping
from typing import Any

from ground_station.mission_runner import decision_to_json
from ground_station.planner.fleet_planner import FleetPlanner
from rhtl.fleet import Fleet

JOURNAL_TOPIC = "rhtl/fleet/journal"
COMPARED = ("next_cell", "target_cell", "status", "serviced", "deferred", "g_state")


def planner_for(fleet: Fleet, meta: Mapping[str, str]) -> FleetPlanner:
    return FleetPlanner(
        fleet,
        heuristic=meta.get("heuristic", "adaptive"),
        claim_ttl=float(meta.get("claim_ttl", 3.0)),
        livelock=float(meta.get("livelock", 40.0)),
        aside_for=float(meta.get("aside_for", 3.0)),
    )


def replay_journal(planner: FleetPlanner, entries: Iterable[dict[str, Any]]) -> dict[str, Any]:
    """Replays ``entries``; returns ``{"ok", "decisions", "by_vehicle", "first_difference"}``."""
    n = 0
    by_vehicle: dict[str, int] = {}
    for i, e in enumerate(entries):
        v = e["vehicle"]
        cell = (int(e["cell"][0]), int(e["cell"][1]))
        if e["kind"] == "moved":
            planner.moved(v, cell)
            continue
        sensed = {(int(x), int(y)): str(lab) for x, y, lab in e["sensed"]}
        fd = planner.decide(v, cell, sensed, float(e["stamp"]))
        got = json.loads(json.dumps(decision_to_json(fd.decision)))
        want = e["decision"]
        for key in COMPARED:
            if got.get(key) != want.get(key):
                return {
                    "ok": False,
                    "decisions": n,
                    "by_vehicle": by_vehicle,
                    "first_difference": {
                        "entry": i,
                        "vehicle": v,
                        "field": key,
                        "recorded": want.get(key),
                        "replayed": got.get(key),
                    },
                }
        n += 1
        by_vehicle[v] = by_vehicle.get(v, 0) + 1
    return {"ok": True, "decisions": n, "by_vehicle": by_vehicle, "first_difference": None}
