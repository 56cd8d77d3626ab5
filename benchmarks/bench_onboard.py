"""Benchmark of the flight interface in its own process (issue 12). Prints one JSON object.

For each ``--speeds`` value (and with ``--setpoint-on-pose``, the event-driven option, too)
it flies ``rhtl run`` on the paper mission against the bundled SITL with the ``rhtl onboard``
child and reads from ``summary.json``:

* ``setpoint_period_ms_p99`` (clock ms between the setpoints the onboard process sent;
  bars: <= 21 ms at speed 1, <= 22 ms at speed 4);
* ``mocap_to_setpoint_ms_p99`` (wall ms from a pose's arrival in the onboard process to the
  first setpoint computed from it; bar <= 5 ms at speed 1);
* ``decision_to_setpoint_ms_p99`` (wall ms from the planner's ``time.monotonic()`` at sending
  a move to the onboard process's first setpoint towards it: across the process boundary
  and zenoh; bar <= 5 ms);
* the in-flight planner p99 (wall and thread CPU) against the offline p99 of
  ``bench_planner.py`` (``online_cold`` on the paper mission, same machine, same run; bar
  <= 2x).

usage: python benchmarks/bench_onboard.py [--speeds 1,4] [--duration-s 60] [--no-event-driven]
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

from bench_planner import online  # noqa: E402
from bench_run import REPO, run_once  # noqa: E402

BARS_PERIOD_MS = {"1": 21.0, "4": 22.0}
BAR_LATENCY_MS = 5.0


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--speeds", default="1,4")
    ap.add_argument("--duration-s", type=float, default=60.0)
    ap.add_argument("--mission", type=Path, default=REPO / "missions" / "paper.toml")
    ap.add_argument("--no-event-driven", action="store_true", help="only the 50 Hz loop")
    args = ap.parse_args()
    from rhtl.mission import load_mission

    offline = online(load_mission(args.mission), "adaptive", 400)
    modes: list[tuple[str, tuple[str, ...]]] = [("loop", ())]
    if not args.no_event_driven:
        modes.append(("setpoint_on_pose", ("--setpoint-on-pose",)))
    runs = []
    with tempfile.TemporaryDirectory(prefix="bench_onboard_") as tmp:
        for speed in (s.strip() for s in args.speeds.split(",")):
            for name, extra in modes:
                r = run_once(
                    args.mission, speed, args.duration_s, Path(tmp) / f"{speed}-{name}", extra
                )
                r.pop("_served", None)
                f = r.get("flight") or {}
                planner_p99 = (r.get("planner_ms") or {}).get("p99")
                bars = {
                    "setpoint_period_ms_p99": _le(f.get("setpoint_period_ms_p99"), BARS_PERIOD_MS.get(speed)),
                    "mocap_to_setpoint_ms_p99": _le(f.get("mocap_to_setpoint_ms_p99"), BAR_LATENCY_MS if speed == "1" else None),
                    "decision_to_setpoint_ms_p99": _le(f.get("decision_to_setpoint_ms_p99"), BAR_LATENCY_MS),
                    "planner_p99_within_2x_offline": _le(planner_p99, 2 * offline["p99_ms"]),
                }  # fmt: skip
                runs.append({"mode": name, **r, "bars": bars})
    print(json.dumps({"offline_planner": offline, "runs": runs}))
    return 0 if all(r.get("exit") == 0 for r in runs) else 1


def _le(value: float | None, bar: float | None) -> dict[str, object] | None:
    if bar is None:
        return None
    return {"value": value, "bar": round(bar, 3), "ok": value is not None and value <= bar}


if __name__ == "__main__":
    sys.exit(main())
