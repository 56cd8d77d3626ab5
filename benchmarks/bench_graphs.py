"""networkx against the planner's hand-written graph code (issue 12, item 4). Prints JSON.

What is measured is Alg. 3 lines 2 and 5 on the global product G = T ⊗ B — the cyclic
strongly connected components that prune F_G, then ``fd``, the shortest distance from every
state to the pruned accepting set — which the controller recomputes whenever the known
map's weights change (:func:`ground_station.planner.global_product.potential`):

* ``hand``: ``potential`` itself (iterative Tarjan in ``graph_search.cyclic_components``,
  Dijkstra over a dict of predecessors with ``heapq``);
* ``networkx``: the same two steps with ``nx.strongly_connected_components`` and
  ``nx.multi_source_dijkstra_path_length`` on the reversed graph, *including* building the
  ``DiGraph`` (the planner's G is dicts; networkx would need its own copy per weighting).

Both give the same ``fd`` and accepting set (checked here), on the paper mission and on a
64x64 grid (``bench_planner.big_mission_text``). Also: ``import networkx`` time in a fresh
interpreter.

usage: python benchmarks/bench_graphs.py [--repeats 30]
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

from bench_planner import big_mission_text  # noqa: E402

from ground_station.planner.controller import RecedingHorizonController  # noqa: E402
from ground_station.planner.global_product import potential  # noqa: E402
from rhtl.mission import load_mission, parse_mission  # noqa: E402

ROOT = HERE.parent


def potential_networkx(g, ts):  # type: ignore[no-untyped-def]
    import networkx as nx

    w = ts.weights
    dg = nx.DiGraph()
    dg.add_nodes_from(g.states)
    for s in g.states:
        for s2 in g.successors[s]:
            if (s[0], s2[0]) in w:
                dg.add_edge(s, s2, weight=w[(s[0], s2[0])])
    on_cycle = set()
    for comp in nx.strongly_connected_components(dg):
        if len(comp) > 1 or any(dg.has_edge(v, v) for v in comp):
            on_cycle |= comp
    accepting = frozenset(s for s in g.accepting if s in on_cycle)
    fd = {s: float("inf") for s in g.states}
    if accepting:
        fd.update(nx.multi_source_dijkstra_path_length(dg.reverse(copy=False), accepting))
    return fd, accepting


def _time(fn, repeats: int) -> dict[str, float]:  # type: ignore[no-untyped-def]
    ts = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        ts.append((time.perf_counter() - t0) * 1000)
    ts.sort()
    return {
        "median_ms": round(statistics.median(ts), 3),
        "p99_ms": round(ts[int(0.99 * (len(ts) - 1))], 3),
    }


def case(mission, repeats: int) -> dict[str, object]:  # type: ignore[no-untyped-def]
    ctl = RecedingHorizonController(mission, "adaptive")
    g, ts = ctl.g, ctl.ts
    hand = potential(g, ts)
    fd_nx, acc_nx = potential_networkx(g, ts)
    same = hand.accepting == acc_nx and all(
        abs(hand.fd[s] - fd_nx[s]) < 1e-9 or hand.fd[s] == fd_nx[s] for s in g.states
    )
    return {
        "g_states": len(g.states),
        "same_result": same,
        "hand": _time(lambda: potential(g, ts), repeats),
        "networkx": _time(lambda: potential_networkx(g, ts), repeats),
    }


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeats", type=int, default=30)
    args = ap.parse_args()
    out: dict[str, object] = {
        "paper": case(load_mission(ROOT / "missions" / "paper.toml"), args.repeats),
        "grid64": case(
            parse_mission(big_mission_text(64, 11, seed=4), "grid64"), max(3, args.repeats // 10)
        ),
    }
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-c", "import networkx"], check=True)
    with_nx = time.perf_counter() - t0
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-c", "pass"], check=True)
    out["import_networkx_ms"] = round((with_nx - (time.perf_counter() - t0)) * 1000, 1)
    print(json.dumps(out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
