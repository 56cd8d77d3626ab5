"""CPU each process of ``rhtl run FLEET.toml --sitl --speed 1`` uses: the ground station
(planners, runners, the onboard clients), the SITL, each vision process and each ``rhtl
onboard`` process (the flight interfaces, one per vehicle since issue 16 item 4), as a share of
one core over the flight. Polls /proc (Linux) for the run's process tree every 0.5 s and
keeps each process's last user + system time. Prints one JSON document.

    python benchmarks/bench_fleet_run.py [--vehicles 2] [--duration-s 30]
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
TICK = os.sysconf("SC_CLK_TCK")


def _children(pid: int) -> list[int]:
    out = []
    for task in Path(f"/proc/{pid}/task").glob("*"):
        with contextlib.suppress(OSError), open(task / "children") as f:  # a thread ended
            out += [int(x) for x in f.read().split()]
    return out


def _tree(pid: int) -> list[int]:
    todo, seen = [pid], []
    while todo:
        p = todo.pop()
        seen.append(p)
        with contextlib.suppress(OSError):
            todo += _children(p)
    return seen


def _cpu_and_name(pid: int) -> tuple[float, str] | None:
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
        cmd = Path(f"/proc/{pid}/cmdline").read_bytes().split(b"\0")
    except OSError:
        return None
    fields = stat[stat.rindex(")") + 2 :].split()
    cpu = (int(fields[11]) + int(fields[12])) / TICK
    args = [a.decode() for a in cmd if a]
    role = "rhtl run (ground station)"
    if "sitl" in args:
        role = "rhtl sitl"
    elif "onboard" in args:
        role = (
            f"rhtl onboard {args[args.index('--vehicle') + 1]}"
            if "--vehicle" in args
            else "rhtl onboard"
        )
    elif "vision" in args:
        role = (
            f"rhtl vision {args[args.index('--vehicle') + 1]}"
            if "--vehicle" in args
            else "rhtl vision"
        )
    return cpu, role


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--vehicles", type=int, choices=(2, 4), default=2)
    ap.add_argument("--duration-s", type=float, default=30.0)
    args = ap.parse_args()
    mission = ROOT / "missions" / f"paper_fleet{args.vehicles}.toml"
    with tempfile.TemporaryDirectory() as d:
        cmd = [sys.executable, "-m", "rhtl.cli", "run", str(mission), "--sitl", "--speed", "1",
               "--duration-s", str(args.duration_s), "--record", d, "--no-plot"]  # fmt: skip
        t0 = time.monotonic()
        proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
        last: dict[int, tuple[float, str]] = {}
        while proc.poll() is None:
            for pid in _tree(proc.pid):
                got = _cpu_and_name(pid)
                if got is not None:
                    last[pid] = got
            time.sleep(0.5)
        wall = time.monotonic() - t0
        out = proc.stdout.read() if proc.stdout else ""
        summary = json.loads(out.strip().splitlines()[-1]) if out.strip() else {}
    sim = float(summary.get("sim_s") or args.duration_s)
    per: dict[str, float] = {}
    for cpu, role in last.values():
        if role.startswith("rhtl run") and cpu < 0.05:
            continue  # the python -m wrapper's own shell, if any
        per[role] = per.get(role, 0.0) + cpu
    print(json.dumps({
        "benchmark": "fleet_run_cpu", "vehicles": args.vehicles, "speed": 1, "cpus": os.cpu_count(),
        "status": summary.get("status"), "sim_s": sim, "wall_s": round(wall, 1),
        "cpu_s": {k: round(v, 2) for k, v in sorted(per.items())},
        "core_share_over_sim_time": {k: round(v / sim, 3) for k, v in sorted(per.items())},
    }, indent=2))  # fmt: skip
    return 0


if __name__ == "__main__":
    sys.exit(main())
