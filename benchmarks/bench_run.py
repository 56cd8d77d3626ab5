"""Benchmark of `rhtl run` on the paper mission (issue 7). Prints one JSON object.

* ``paper_trajectory_sim_s``: simulated seconds from take-off until the vehicle is back at the
  photo cell after the story of Sec. V-C (photo, upload, assist, extinguish, photo), the
  trajectory of the paper's Fig. 3, which took about 90 s in the lab.
* ``wall_s`` for ``--duration-s 150`` at each ``--speed`` (the target is <= 40 s at 5x with
  vision and the flight interface in the loop).
* ``planner_ms``: the planner's online p50/p99/max during the flight, against the paper's
  180 ms worst case.
* ``same_outcome``: with several speeds, whether the served requests (request, cell) agree
  over their common prefix.

usage: python benchmarks/bench_run.py [--speeds 5,1] [--duration-s 150] [--mission missions/paper.toml]
"""

from __future__ import annotations

import argparse
import itertools
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def paper_trajectory_sim_s(summary: dict) -> float | None:
    """Take-off to the photo served after both dynamic requests of the story."""
    t0 = summary.get("t_takeoff_s") or 0.0
    seen: set[str] = set()
    for s in summary["served"]:
        seen.add(s["request"])
        if s["request"] == "photo" and {"upload", "assist", "extinguish"} <= seen:
            return round(s["t_s"] - t0, 2)
    return None


def recorded_setpoint_period_ms(run_dir: Path) -> dict | None:
    """p50/p99/max of the clock ms between the setpoints the flight interface published (as
    recorded in run.mcap): the same figure for a flight interface in ``rhtl run``'s process
    (before issue 12) and in its own (after)."""
    try:
        from ground_station.recording_reader import read_recording

        ts = [float(sp["t_s"]) for sp in read_recording(run_dir).setpoints if "t_s" in sp]
    except Exception as exc:  # a benchmark figure, never a failure of the run
        return {"error": str(exc)}
    ts.sort()
    d = sorted((b - a) * 1000.0 for a, b in itertools.pairwise(ts))
    if not d:
        return None
    return {"n": len(d), "p50": round(d[len(d) // 2], 3), "p99": round(d[int(0.99 * (len(d) - 1))], 3),
            "max": round(d[-1], 3)}  # fmt: skip


def run_once(
    mission: Path, speed: str, duration_s: float, run_dir: Path, extra: tuple[str, ...] = ()
) -> dict:
    wall0 = time.monotonic()
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "rhtl.cli",
            "run",
            str(mission),
            "--speed",
            speed,
            "--duration-s",
            str(duration_s),
            "--record",
            str(run_dir),
            "--quiet",
            "--seed",
            "1",
            *extra,
        ],
        capture_output=True,
        text=True,
        timeout=duration_s * 3 + 300,
    )
    wall = time.monotonic() - wall0
    if not (run_dir / "summary.json").is_file():
        return {
            "speed": speed,
            "exit": proc.returncode,
            "error": proc.stderr.strip().splitlines()[-3:],
        }
    summary = json.loads((run_dir / "summary.json").read_text())
    recorded = recorded_setpoint_period_ms(run_dir)
    return {
        "recorded_setpoint_period_ms": recorded,
        "speed": speed,
        "exit": proc.returncode,
        "status": summary["status"],
        "reason": summary["reason"],
        "flight_s": summary.get("flight_s"),
        "wall_s_process": round(wall, 2),
        "wall_s": summary["wall_s"],
        "sim_s": summary["sim_s"],
        "paper_trajectory_sim_s": paper_trajectory_sim_s(summary),
        "planner_ms": summary["planner_ms"],
        "planner_cpu_ms": summary.get("planner_cpu_ms"),
        "flight": summary.get("flight"),
        "decisions": summary.get("decisions"),
        "served": len(summary["served"]),
        "static_word": "".join(w[0].upper() for w in summary["static_word"]),
        "violations": len(summary["violations"]),
        "min_distance_to_avoid_m": summary["min_distance_to_avoid_m"],
        "setpoint_hz": summary["setpoint_hz"],
        "failsafes": len(summary["failsafes"]),
        "failsafe_kinds": sorted(
            {f.get("kind", "?") for f in summary["failsafes"] if isinstance(f, dict)}
        ),
        "_served": [(s["request"], tuple(s["cell"])) for s in summary["served"]],
    }


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--speeds", default="5", help="comma-separated speeds, e.g. 5,1")
    ap.add_argument("--duration-s", type=float, default=150.0)
    ap.add_argument("--mission", type=Path, default=REPO / "missions" / "paper.toml")
    args = ap.parse_args()
    runs = []
    with tempfile.TemporaryDirectory(prefix="bench_run_") as tmp:
        for speed in args.speeds.split(","):
            runs.append(
                run_once(args.mission, speed.strip(), args.duration_s, Path(tmp) / f"speed_{speed}")
            )
    out: dict = {
        "mission": str(
            args.mission.relative_to(REPO) if args.mission.is_relative_to(REPO) else args.mission
        ),
        "duration_s": args.duration_s,
        "paper": {"trajectory_s": 90, "online_worst_ms": 180},
    }
    served = [r.pop("_served", None) for r in runs]
    if len(runs) > 1 and all(served):
        n = min(len(s) for s in served) - 1  # the last request may fall either side of the end
        out["same_outcome"] = all(s[:n] == served[0][:n] for s in served)
        out["compared_requests"] = n
    out["runs"] = runs
    print(json.dumps(out))
    return 0 if all(r.get("exit") == 0 for r in runs) else 1


if __name__ == "__main__":
    sys.exit(main())
