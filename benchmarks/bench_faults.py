"""The fault matrix as JSON: for each row of ``tests/faults/fault_matrix.py`` the outcome,
the failsafes, the clock time from the fault to the safe action, and safety on the
vehicle's true position from the SITL (entries into unsafe cells, the smallest distance to
one); ``repeat`` runs of each, with p50/max of that time and the smallest margin.

    python benchmarks/bench_faults.py [--repeat N] [--only NAME ...]

Prints one JSON document on stdout: ``{"rows": [...], "time_to_safe_s": {name: {p50, max}},
"min_distance_to_avoid_m": {name: m}, "violations": n}``.
"""

from __future__ import annotations

import argparse
import json
import logging
import statistics
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests" / "faults"))

from fault_matrix import BY_NAME, ROWS, check_row, run_row  # noqa: E402


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=1)
    ap.add_argument("--only", nargs="*", default=None)
    a = ap.parse_args(argv)
    logging.basicConfig(level=logging.ERROR)
    names = a.only or [r.name for r in ROWS]
    rows, times, margins = [], {}, {}
    t0 = time.monotonic()
    for name in names:
        row = BY_NAME[name]
        ts = []
        for _ in range(a.repeat):
            res = run_row(row)
            try:
                check_row(row, res)
                res["as_expected"] = True
            except AssertionError:
                res["as_expected"] = False
            rows.append(res)
            if res["time_to_safe_s"] is not None:
                ts.append(res["time_to_safe_s"])
        ds = [r["min_distance_to_avoid_m"] for r in rows if r["scenario"] == name]
        margins[name] = None if None in ds or not ds else min(ds)
        times[name] = (
            {"p50": round(statistics.median(ts), 3), "max": round(max(ts), 3), "n": len(ts)}
            if ts
            else None
        )
    doc = {
        "rows": rows,
        "time_to_safe_s": times,
        "min_distance_to_avoid_m": margins,
        "violations": sum(r["violations"] for r in rows),
        "wall_s": round(time.monotonic() - t0, 1),
    }
    print(json.dumps(doc, indent=1))
    return 0 if all(r["as_expected"] for r in rows) else 1


if __name__ == "__main__":
    sys.exit(main())
