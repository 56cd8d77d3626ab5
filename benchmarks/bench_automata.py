"""Benchmark of the built-in LTL → Büchi and scLTL → DFA translators, next to spin.

Prints one JSON document. For every formula of a fixed set of ~20 standard formulas
(response, recurrence, sequencing, stability, until chains over 3–6 propositions) it
reports our state/edge counts and the median (and min) in-process translation time with
all caches bypassed, and spin's state/edge counts and wall time (``spin -f`` with a
timeout and a memory limit; spin's time includes its process start). Then the big
recurrence conjunction ``[]<>p1 && ... && []<>p10`` and the local formulas of Alg. 2 for
1..6 dynamic requests (DFA cold, and cached as the planner sees it).

    python benchmarks/bench_automata.py [--spin-timeout 20] [--repeat 7] [--no-spin]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import shutil
import statistics
import sys
import time

from ground_station.planner.ltl import normalize, parse, to_dfa
from ground_station.planner.ltl.buchi import build_buchi
from ground_station.planner.ltl.cosafe import build_dfa
from ground_station.planner.ltl.external import ExternalTranslatorError, run_external
from ground_station.planner.ltl.reduction import _merge_cubes

PAPER = "[]<> photo && [](photo -> (photo U (!photo U upload)))"

FORMULAS: list[tuple[str, str]] = [
    ("paper", PAPER),
    ("response", "[](a -> <>b)"),
    ("response_chain", "[](a -> <>b) && [](b -> <>c) && [](c -> <>a)"),
    ("recurrence_4_response", "[]<>a && []<>b && []<>c && []<>d && [](e -> <>a)"),
    ("recurrence_3", "[]<>a && []<>b && []<>c"),
    ("recurrence_6", "[]<>a && []<>b && []<>c && []<>d && []<>e && []<>f"),
    ("fairness", "[]<>a -> []<>b"),
    ("fairness_2", "([]<>a && []<>b) -> []<>c"),
    ("stability", "<>[]a"),
    ("stability_or_recurrence", "<>[]a || []<>b"),
    ("stability_and_safety", "<>[]a && [](b -> !c)"),
    ("sequencing_4", "<>(a && <>(b && <>(c && <>d)))"),
    ("reach_4", "<>a && <>b && <>c && <>d"),
    ("ordered_until_chain_5", "<>e && (!b U a) && (!c U b) && (!d U c) && (!e U d)"),
    ("ordered_until_chain_6", "<>f && (!b U a) && (!c U b) && (!d U c) && (!e U d) && (!f U e)"),
    ("nested_until", "a U (b U (c U d))"),
    ("guarded_until", "[](a -> (b U c)) && []<>d"),
    ("avoid_and_patrol", "[]!d && []<>a && []<>b && []<>c"),
    ("release", "(a V b) && <>c"),
    ("strong_fairness_pair", "([]<>a -> []<>b) && ([]<>c -> []<>d)"),
]

GF10 = " && ".join(f"[]<>p{i}" for i in range(1, 11))


def local_formula(k: int, n_service: int | None = None, ordered: bool = True) -> str:
    """Alg. 2 with k dynamic requests: ``n_service`` services (default half, rounded up)
    with distinct priorities (or all equal if not ``ordered``), the rest to avoid."""
    if n_service is None:
        n_service = (k + 1) // 2
    services = [f"s{i}" for i in range(1, n_service + 1)]
    avoids = [f"u{i}" for i in range(1, k - n_service + 1)]
    parts = ["(true U end)", *(f"(<> {s})" for s in services), *(f"(!{u} U end)" for u in avoids)]
    if ordered:
        parts += [f"(!{hi} U {lo})" for i, lo in enumerate(services) for hi in services[i + 1 :]]
    return " && ".join(parts)


def _ms(seconds: float) -> float:
    return round(seconds * 1e3, 3)


def time_ours_buchi(formula: str, repeat: int) -> dict[str, object]:
    f = parse(formula)
    props = tuple(sorted(f.props()))
    times = []
    b = None
    for _ in range(repeat):
        _merge_cubes.cache_clear()  # every repetition is a cold translation
        t0 = time.perf_counter()
        b = build_buchi(normalize(parse(formula)), props)
        times.append(time.perf_counter() - t0)
    assert b is not None
    return {
        "states": len(b.states),
        "edges": len(b.edges),
        "accepting": len(b.accepting),
        "ms_median": _ms(statistics.median(times)),
        "ms_min": _ms(min(times)),
    }


def time_spin(formula: str, timeout_s: float) -> dict[str, object]:
    t0 = time.perf_counter()
    try:
        b = run_external("spin", formula, timeout_s=timeout_s, memory_mb=1024)
    except ExternalTranslatorError as exc:
        return {
            "error": str(exc).split(": ", 1)[0] if "timed out" in str(exc) else str(exc)[:160],
            "ms": _ms(time.perf_counter() - t0),
        }
    return {"states": len(b.states), "edges": len(b.edges), "ms": _ms(time.perf_counter() - t0)}


def time_ours_dfa(formula: str, repeat: int) -> dict[str, object]:
    f = parse(formula)
    props = tuple(sorted(f.props()))
    times = []
    d = None
    for _ in range(repeat):
        _merge_cubes.cache_clear()
        t0 = time.perf_counter()
        d = build_dfa(normalize(parse(formula)), props)
        times.append(time.perf_counter() - t0)
    assert d is not None
    to_dfa(formula)
    t0 = time.perf_counter()
    for _ in range(1000):
        to_dfa(formula)
    cached = (time.perf_counter() - t0) / 1000
    return {
        "states": len(d.states),
        "edges": len(d.edges),
        "props": len(props),
        "ms_median": _ms(statistics.median(times)),
        "ms_min": _ms(min(times)),
        "us_cached": round(cached * 1e6, 2),
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=7)
    ap.add_argument("--spin-timeout", type=float, default=20.0)
    ap.add_argument("--no-spin", action="store_true")
    args = ap.parse_args(argv)
    use_spin = not args.no_spin and shutil.which("spin") is not None

    time_ours_buchi("(a U b) && []<>c", 2)  # warm up lazily compiled code paths
    time_ours_dfa("(true U end) && <>a", 2)
    rows = []
    for name, formula in FORMULAS:
        row: dict[str, object] = {
            "name": name,
            "formula": formula,
            "ours": time_ours_buchi(formula, args.repeat),
        }
        if use_spin:
            row["spin"] = time_spin(formula, args.spin_timeout)
        rows.append(row)
        print(f"# {name}: {json.dumps(row)}", file=sys.stderr, flush=True)

    ours_states = [r["ours"]["states"] for r in rows]  # type: ignore[index]
    ours_ms = [r["ours"]["ms_median"] for r in rows]  # type: ignore[index]
    spin_rows = [r for r in rows if use_spin and "states" in r["spin"]]  # type: ignore[operator]
    summary: dict[str, object] = {
        "formulas": len(rows),
        "ours_ms_max": max(ours_ms),  # type: ignore[type-var]
        "ours_ms_median": statistics.median(ours_ms),  # type: ignore[type-var]
        "ours_states_median": statistics.median(ours_states),  # type: ignore[type-var]
    }
    if use_spin:
        summary["spin_completed"] = len(spin_rows)
        summary["spin_failed"] = [r["name"] for r in rows if "error" in r["spin"]]  # type: ignore[operator]
        summary["spin_states_median_on_completed"] = (
            statistics.median(r["spin"]["states"] for r in spin_rows) if spin_rows else None
        )  # type: ignore[index]
        summary["ours_states_median_on_completed"] = (
            statistics.median(r["ours"]["states"] for r in spin_rows) if spin_rows else None
        )  # type: ignore[index]
        summary["ours_not_larger_than_spin"] = sum(
            r["ours"]["states"] <= r["spin"]["states"] for r in spin_rows
        )  # type: ignore[index]
        summary["spin_ms_median_on_completed"] = (
            statistics.median(r["spin"]["ms"] for r in spin_rows) if spin_rows else None
        )  # type: ignore[index]

    gf10 = {"formula": GF10, "ours": time_ours_buchi(GF10, max(3, args.repeat // 2))}
    local = []
    for k in range(1, 7):
        formula = local_formula(k)
        local.append(
            {
                "requests": k,
                "kind": "half services (ordered), half avoid",
                "formula": formula,
                "dfa": time_ours_dfa(formula, args.repeat),
            }
        )
    for kind, n_service, ordered in (
        ("6 services, distinct priorities", 6, True),
        ("6 services, equal priorities", 6, False),
        ("6 avoid", 0, True),
    ):
        formula = local_formula(6, n_service, ordered)
        local.append(
            {
                "requests": 6,
                "kind": kind,
                "formula": formula,
                "dfa": time_ours_dfa(formula, args.repeat),
            }
        )
    doc = {
        "benchmark": "automata",
        "python": platform.python_version(),
        "machine": platform.machine(),
        "cpus": os.cpu_count(),
        "load_avg_1min": round(os.getloadavg()[0], 2),
        "spin": use_spin,
        "buchi": rows,
        "summary": summary,
        "recurrence_10": gf10,
        "local_dfa": local,
    }
    print(json.dumps(doc, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
