"""The shared graph searches: cyclic SCCs against networkx, reachability, exploration order."""

from __future__ import annotations

import random

import networkx as nx

from ground_station.planner.graph_search import cyclic_components, explore, reachable


def _random_graph(rnd: random.Random) -> dict[int, list[int]]:
    n = rnd.randint(1, 15)
    return {v: rnd.sample(range(n), rnd.randint(0, min(3, n))) for v in range(n)}


def test_cyclic_components_are_the_sccs_with_a_cycle() -> None:
    rnd = random.Random(7)
    for _ in range(200):
        succ = _random_graph(rnd)
        g = nx.DiGraph()
        g.add_nodes_from(succ)
        g.add_edges_from((v, w) for v, ws in succ.items() for w in ws)
        expected = {
            frozenset(c)
            for c in nx.strongly_connected_components(g)
            if len(c) > 1 or any(g.has_edge(v, v) for v in c)
        }
        got = cyclic_components(sorted(succ), succ)
        assert {frozenset(c) for c in got} == expected
        assert len(got) == len(expected)  # each component once


def test_cyclic_components_come_successors_first() -> None:
    # 0 -> {1 <-> 2} -> {3 self-loop}; 4 alone without a loop
    succ = {0: [1], 1: [2], 2: [1, 3], 3: [3], 4: []}
    assert [sorted(c) for c in cyclic_components([0, 1, 2, 3, 4], succ)] == [[3], [1, 2]]


def test_reachable_includes_the_roots_and_follows_edges_only_forward() -> None:
    succ = {0: [1], 1: [2], 2: [], 3: [0]}
    assert reachable([0], succ) == {0, 1, 2}
    assert reachable([2, 3], succ) == {0, 1, 2, 3}
    assert reachable([], succ) == set()


def test_explore_expands_each_reached_node_once_depth_first() -> None:
    calls: list[int] = []

    def step(v: int) -> list[int]:
        calls.append(v)
        return [w for w in (2 * v, 2 * v + 1) if w < 8]

    succ = explore([1], step)
    assert sorted(calls) == sorted(set(calls)) == list(range(1, 8))
    assert list(succ) == calls == [1, 3, 7, 6, 2, 5, 4]
    assert succ[3] == (6, 7) and succ[7] == ()
