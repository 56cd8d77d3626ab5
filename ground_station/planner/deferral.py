"""Service requests that cannot be served inside the sensing window, and why a local
specification cannot be met there.

The paper aborts (Alg. 3 line 22) as soon as no local plan meets φ_l — also when the only
trouble is one service request that no path in the window can reach (walled in by
avoidance, unknown or static cells). The adaptive mode defers such a request instead;
the paper mode keeps the abort and says which request made it.

Design decisions:

* **Only when φ_l is infeasible.** Nothing is deferred while some plan meets the whole
  φ_l, so the paper's behaviour is unchanged wherever it does not abort.
* **Greedy in priority order** (:func:`keep_in_priority_order`): the service requests in
  sight are taken from the highest priority (lowest value) down, ties by name; each is
  kept if φ_l over the avoidance requests in sight, the requests kept so far and it still
  has a plan, and deferred otherwise. A higher-priority request is never dropped to make
  room for a lower one, and avoidance requests are never dropped.
* **For this decision only.** The next decision starts again from everything in sight,
  so a deferred request is taken up again as soon as what the vehicle knows (the window,
  the known map) lets a plan serve it: in particular as soon as the known map changes.
* **Why.** A deferred request is either *walled in* — none of its cells is reachable from
  the vehicle's cell through the cells of U that hold no avoidance request; the cells
  that close it off are named — or it *blocks* higher-priority requests it must wait
  for: it is reachable, but every way to those requests crosses it. (U is undirected, so
  a reachable request can always be left again; a kept set plus a reachable request of
  equal or higher priority is always feasible, so nothing else can make it fail.)
* Pure; the planner passes the window, U's cells and a feasibility test in.
"""

from __future__ import annotations

from collections.abc import Callable, Collection, Iterable, Mapping, Sequence
from collections.abc import Set as AbstractSet
from dataclasses import dataclass
from typing import Any

from ground_station.planner.graph_search import reachable
from ground_station.planner.local_system import Window
from rhtl.grid import Cell

MAX_CELLS_NAMED = 6


@dataclass(frozen=True)
class Deferred:
    """A service request in sight that this decision does not serve, and why."""

    request: str
    cell: Cell
    why: str

    def to_json(self) -> dict[str, Any]:
        """``{"request", "cell": [x, y], "why"}``, as decision logs carry it."""
        return {"request": self.request, "cell": [self.cell[0], self.cell[1]], "why": self.why}


def keep_in_priority_order(
    services: Iterable[str],
    priority: Mapping[str, int],
    feasible: Callable[[frozenset[str]], bool],
) -> tuple[frozenset[str], tuple[str, ...]]:
    """(kept, deferred): the greedy rule of the module docstring. ``feasible(kept)`` says
    whether φ_l over the avoidance requests and ``kept`` has a plan."""
    kept: frozenset[str] = frozenset()
    deferred: list[str] = []
    for r in sorted(set(services), key=lambda r: (priority[r], r)):
        trial = kept | {r}
        if feasible(trial):
            kept = trial
        else:
            deferred.append(r)
    return kept, tuple(deferred)


def passable_cells(
    cells: Collection[Cell], labels: Mapping[Cell, str], avoid: AbstractSet[str], center: Cell
) -> frozenset[Cell]:
    """The cells of U the vehicle may move through: no avoidance request (its own cell
    always, it is there)."""
    return frozenset(c for c in cells if labels.get(c) not in avoid) | {center}


def connected(window: Window, roots: Iterable[Cell], passable: AbstractSet[Cell]) -> set[Cell]:
    """The passable cells connected to ``roots`` by facet moves inside the window."""
    order, index, nbrs = window.order, window.index, window.nbrs
    succ = {c: [order[j] for j in nbrs[index[c]] if order[j] in passable] for c in passable}
    return reachable([r for r in roots if r in passable], succ)


def walls_of(
    window: Window,
    region: AbstractSet[Cell],
    passable: AbstractSet[Cell],
    labels: Mapping[Cell, str],
    unknown: AbstractSet[Cell],
) -> str:
    """The window cells that close ``region`` off, by kind, e.g. ``unsafe at [1, 2], [1, 3];
    unknown [4, 4]; static cells [3, 1]``."""
    order, index, nbrs = window.order, window.index, window.nbrs
    closing = sorted(
        {order[j] for c in region for j in nbrs[index[c]] if order[j] not in passable},
    )
    by_kind: dict[str, list[Cell]] = {}
    for c in closing:
        kind = f"{labels[c]} at" if c in labels else "unknown" if c in unknown else "static cells"
        by_kind.setdefault(kind, []).append(c)
    parts = []
    for kind, cells in sorted(by_kind.items()):
        named = ", ".join(f"[{x}, {y}]" for x, y in cells[:MAX_CELLS_NAMED])
        more = f" and {len(cells) - MAX_CELLS_NAMED} more" if len(cells) > MAX_CELLS_NAMED else ""
        parts.append(f"{kind} {named}{more}")
    return "; ".join(parts) if parts else "the edge of the grid"


def why_deferred(
    request: str,
    cells: Sequence[Cell],
    window: Window,
    passable: AbstractSet[Cell],
    from_center: AbstractSet[Cell],
    labels: Mapping[Cell, str],
    unknown: AbstractSet[Cell],
    waits_for: Sequence[str],
) -> str:
    """The reason a request is deferred (see the module docstring)."""
    if not any(c in from_center for c in cells):
        region = connected(window, cells, passable)
        return (
            "walled in: no path inside the sensing window reaches it (closed off by "
            f"{walls_of(window, region, passable, labels, unknown)})"
        )
    if waits_for:
        names = ", ".join(f"'{r}'" for r in waits_for)
        return (
            f"in the way: every path inside the sensing window to the higher-priority {names}, "
            f"which must be served first, crosses '{request}'"
        )
    return "no plan inside the sensing window serves it and leads towards the target"
