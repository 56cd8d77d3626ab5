"""What must be equal between two runs of the same mission and seed (``--lockstep``).

:func:`outcome_fingerprint` keeps, from a run directory's ``summary.json`` and the
decisions recorded in its ``run.mcap``, only what the flight *decided and achieved*:

* ``summary.json``: ``status``, ``reason``, ``served`` and ``deferred`` (request, cell, why
  — not their times), ``static_word``, ``visited`` cells, the number of ``violations`` and
  of ``decisions``, and the failsafe kinds;
* each recorded decision: its step, input cell, next cell, target cell, status and the
  sensed window.

Left out: every wall-clock or latency field, and the simulated times, which
:func:`timing_fingerprint` keeps relative to take-off.

Under ``--lockstep`` the whole flight is on the step schedule (:mod:`rhtl.lockstep`), so
much more is equal than that: :func:`summary_fingerprint` is ``summary.json`` without the
fields that measure the machine (:data:`MACHINE_FIELDS`: wall time, planner and latency
figures, link and recorder counters, and how far the SITL ran while the stack shut down
after landing), and :func:`setpoint_track` every setpoint sent, time and velocity.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from ground_station.recording_reader import read_recording


def _cells(items: list[dict[str, Any]], *fields: str) -> list[list[Any]]:
    return [[item.get(f) for f in fields] for item in items]


def outcome_fingerprint(run_dir: Path) -> dict[str, Any]:
    summary = json.loads((run_dir / "summary.json").read_text())
    rec = read_recording(run_dir / "run.mcap")
    return {
        "status": summary["status"],
        "reason": summary["reason"],
        "served": _cells(summary["served"], "request", "cell"),
        "deferred": _cells(summary["deferred"], "request", "cell", "why"),
        "static_word": summary["static_word"],
        "visited": [v["cell"] for v in summary["visited"]],
        "violations": len(summary["violations"]),
        "decisions": summary["decisions"],
        "failsafes": [f.get("kind") for f in summary["failsafes"]],
        "decision_sequence": [
            [
                d.get("step"),
                d.get("input_cell"),
                d.get("next_cell"),
                d.get("target_cell"),
                d.get("status"),
                d.get("sensed"),
            ]
            for d in rec.decisions
        ],
    }


# summary.json fields that measure the machine or the shutdown, not the flight
MACHINE_FIELDS = ("wall_s", "speed", "sim_s", "planner_ms", "planner_cpu_ms", "link",
                  "recorder", "sitl")  # fmt: skip
# in summary["flight"]: wall-clock latency figures of the flight interface
MACHINE_FLIGHT_SUFFIXES = ("_ms_p50", "_ms_p99")


def summary_fingerprint(run_dir: Path) -> dict[str, Any]:
    """``summary.json`` without :data:`MACHINE_FIELDS` (and the flight interface's
    latency figures): what two lockstep runs of one seed must agree on exactly."""
    summary = json.loads((run_dir / "summary.json").read_text())
    out = {k: v for k, v in summary.items() if k not in MACHINE_FIELDS}
    flight = out.get("flight")
    if isinstance(flight, dict):
        out["flight"] = {k: v for k, v in flight.items() if not k.endswith(MACHINE_FLIGHT_SUFFIXES)}
    return out


def setpoint_track(run_dir: Path) -> list[tuple[Any, Any, Any]]:
    """Every recorded setpoint: time, velocity, mode."""
    rec = read_recording(run_dir / "run.mcap")
    return [(s.get("t_s"), s.get("vel_ned_mps"), s.get("mode")) for s in rec.setpoints]


def timing_fingerprint(run_dir: Path) -> dict[str, Any]:
    summary = json.loads((run_dir / "summary.json").read_text())
    t0 = summary.get("t_takeoff_s") or 0.0
    return {
        "t_takeoff_s": summary.get("t_takeoff_s"),
        "served_t_rel_s": [round(s["t_s"] - t0, 3) for s in summary["served"]],
        "visited_t_rel_s": [round(v["t_s"] - t0, 3) for v in summary["visited"]],
        "min_distance_to_avoid_m": summary.get("min_distance_to_avoid_m"),
    }


def differences(a: dict[str, Any], b: dict[str, Any]) -> list[str]:
    """The fields where two fingerprints differ (first differing index for lists)."""
    out = []
    for k in sorted(set(a) | set(b)):
        x, y = a.get(k), b.get(k)
        if x == y:
            continue
        if isinstance(x, list) and isinstance(y, list):
            i = next((i for i, (p, q) in enumerate(zip(x, y, strict=False)) if p != q), None)
            where = f"first at [{i}]" if i is not None else f"lengths {len(x)} vs {len(y)}"
            out.append(f"{k}: {where}")
        else:
            out.append(f"{k}: {x!r} vs {y!r}")
    return out
