"""Hand-built automata for unit tests of the planner pieces (no translator involved).

* :func:`paper_buchi` is a 4-state deterministic Büchi automaton (accepting when a
  photo block begins) for the paper's
  φ_g = []<> photo && [](photo -> (photo U (!photo U upload))), written by hand.
* :func:`local_dfa` builds the DFA of an Alg. 2 formula directly from its ingredients
  (requests present, priorities, avoid set); :func:`local_dfa_from_text` recovers those
  ingredients from the text Alg. 2 prints, so it can stand in for ``to_dfa``.
"""

from __future__ import annotations

import re
from itertools import combinations

from ground_station.planner.automata import Buchi, Cube, Dfa, Edge, Guard

TRUE = Guard((Cube(),))


def _g(pos=(), neg=()) -> Guard:
    return Guard((Cube(frozenset(pos), frozenset(neg)),))


def paper_buchi() -> Buchi:
    """q0: no obligation; P: a photo block has just begun (accepting); q1: inside the
    photo block; q2: after it, waiting for an upload (photo forbidden)."""
    p, u = "photo", "upload"
    e = [
        Edge("q0", _g((p,)), "P"),
        Edge("q0", _g((), (p,)), "q0"),
    ]
    for s in ("P", "q1"):
        e += [
            Edge(s, _g((p, u)), "P"),
            Edge(s, _g((u,), (p,)), "q0"),
            Edge(s, _g((p,), (u,)), "q1"),
            Edge(s, _g((), (p, u)), "q2"),
        ]
    e += [
        Edge("q2", _g((p, u)), "P"),
        Edge("q2", _g((u,), (p,)), "q0"),
        Edge("q2", _g((), (p, u)), "q2"),
    ]
    return Buchi(
        props=(p, u),
        states=("q0", "P", "q1", "q2"),
        initial=("q0",),
        accepting=frozenset({"P"}),
        edges=tuple(e),
    )


def local_dfa(present, priority, avoid) -> Dfa:
    services = sorted(r for r in present if r in priority)
    avoids = sorted(r for r in present if r in avoid)
    props = (*services, *avoids, "end")
    states: list[str] = []
    edges: list[Edge] = []

    def name(done, ended):
        return ("E" if ended else "R") + ":" + ",".join(sorted(done))

    frontier = [(frozenset(), False)]
    seen = set(frontier)
    accepting = set()
    while frontier:
        done, ended = frontier.pop()
        src = name(done, ended)
        states.append(src)
        if ended:
            if len(done) == len(services):
                accepting.add(src)
            edges.append(Edge(src, TRUE, src))
            continue
        succ = {}
        for p in props:
            others = [q for q in props if q != p]
            if p == "end":
                nxt = (done, True)
            elif p in avoids or any(
                priority[s1] < priority[p] and s1 not in done for s1 in services
            ):
                nxt = None
            else:
                nxt = (done | {p}, False)
            succ[p] = (nxt, _g((p,), others))
        for nxt, guard in succ.values():
            dst = "dead" if nxt is None else name(*nxt)
            edges.append(Edge(src, guard, dst))
            if nxt is not None and nxt not in seen:
                seen.add(nxt)
                frontier.append(nxt)
        edges.append(Edge(src, _g((), props), src))
        for a, b in combinations(props, 2):
            edges.append(Edge(src, _g((a, b)), "dead"))
    states.append("dead")
    edges.append(Edge("dead", TRUE, "dead"))
    return Dfa(
        props=props,
        states=tuple(states),
        initial=name(frozenset(), False),
        accepting=frozenset(accepting),
        edges=tuple(edges),
    )


def local_dfa_from_text(text: str) -> Dfa:
    present = set(re.findall(r"\(<> (\w+)\)", text)) | set(re.findall(r"\(!(\w+) U end\)", text))
    services = set(re.findall(r"\(<> (\w+)\)", text))
    avoid = set(re.findall(r"\(!(\w+) U end\)", text))
    order = re.findall(r"\(!(\w+) U (\w+)\)", text)
    rank = {s: 0 for s in services}
    for _ in range(len(order) + 1):  # (!lo U hi): hi has a strictly smaller priority value
        for lo, hi in order:
            if hi != "end":
                rank[lo] = max(rank[lo], rank[hi] + 1)
    return local_dfa(present, rank, avoid)
