"""Benchmark of ``--lockstep`` (issue 13 item 5): the paper mission at ``--speed max`` with
vision and the flight interface in the loop, with and without lockstep. Prints one JSON
object: for each mode the wall time, the simulated time, the real-time factor
(sim_s / wall_s), the number of decisions and the status, and whether the lockstep runs'
outcome fingerprints, summaries (machine fields aside) and setpoint tracks
(:mod:`ground_station.run_fingerprint`) are equal.

usage: python benchmarks/bench_lockstep.py [--runs 1] [--mission missions/paper.toml]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from ground_station.run_fingerprint import (  # noqa: E402
    differences,
    outcome_fingerprint,
    setpoint_track,
    summary_fingerprint,
)
from rhtl.processes import rhtl_argv  # noqa: E402


def one_run(mission: Path, lockstep: bool, seed: int, out: Path) -> dict:
    argv = [*rhtl_argv("run"), str(mission), "--sitl", "--speed", "max",
            "--seed", str(seed), "--record", str(out), "--quiet", "--no-plot"]  # fmt: skip
    if lockstep:
        argv.append("--lockstep")
    t0 = time.monotonic()
    proc = subprocess.run(argv, capture_output=True, text=True, timeout=1200, cwd=REPO)
    wall = time.monotonic() - t0
    summary = json.loads((out / "summary.json").read_text())
    return {
        "exit": proc.returncode,
        "status": summary["status"],
        "decisions": summary["decisions"],
        "wall_s": round(wall, 2),
        "sim_s": summary["sim_s"],
        "real_time_factor": round(summary["sim_s"] / wall, 3) if wall > 0 else None,
    }


def _first_difference(a: list, b: list) -> dict:
    """Where two setpoint tracks part: the index and both entries (or the lengths)."""
    i = next((i for i, (x, y) in enumerate(zip(a, b, strict=False)) if x != y), None)
    if i is None:
        return {"lengths": [len(a), len(b)]}
    return {"index": i, "of": len(a), "a": list(a[i]), "b": list(b[i])}


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--runs", type=int, default=1)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--mission", type=Path, default=REPO / "missions" / "paper.toml")
    args = ap.parse_args()
    result: dict = {"mission": args.mission.name, "speed": "max", "cpus": os.cpu_count(),
                    "loadavg_before": os.getloadavg()[0]}  # fmt: skip
    with tempfile.TemporaryDirectory() as tmp:
        prints, summaries, tracks = [], [], []
        for mode in ("lockstep", "free"):
            runs = []
            for i in range(args.runs):
                out = Path(tmp) / f"{mode}{i}"
                runs.append(one_run(args.mission, mode == "lockstep", args.seed, out))
                if mode == "lockstep":
                    prints.append(outcome_fingerprint(out))
                    summaries.append(summary_fingerprint(out))
                    tracks.append(setpoint_track(out))
            result[mode] = runs
        result["lockstep_outcomes_equal"] = all(p == prints[0] for p in prints)
        result["lockstep_differences"] = [differences(prints[0], p) for p in prints[1:]]
        result["lockstep_summaries_equal"] = all(x == summaries[0] for x in summaries)
        result["lockstep_setpoints_equal"] = all(x == tracks[0] for x in tracks)
        result["lockstep_setpoint_differences"] = [
            _first_difference(tracks[0], t) for t in tracks[1:] if t != tracks[0]
        ]
        result["lockstep_setpoints"] = len(tracks[0]) if tracks else 0
    lw = sum(r["wall_s"] for r in result["lockstep"]) / args.runs
    fw = sum(r["wall_s"] for r in result["free"]) / args.runs
    result["wall_ratio_lockstep_over_free"] = round(lw / fw, 3)
    result["loadavg_after"] = os.getloadavg()[0]
    print(json.dumps(result, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
