"""The transition system T of Sec. IV-A: the motion of the vehicle between the cells with
static requests and its start cell (Def. II.1).

Design decisions:

* States are the start cell followed by the static cells in mission-file order; the
  label of a state is the set holding its static request (empty for a start cell
  without one).
* A weight ``w_T(q, q')`` is the length of the shortest path between the two cells that
  does not pass through another state of T. The metric is injected
  (:mod:`ground_station.planner.known_map`): the paper's Manhattan distance, or the adaptive
  mode's known-map shortest path. Pairs at infinite distance get no transition.
* Every state has a self-loop of weight :data:`EPSILON` (0 < ε ≪ 1) so the vehicle may
  stay without zero-weight loops blocking progress (Sec. IV-A).
* Pure and immutable; rebuilding T with new weights is cheap (|Q_T|² look-ups).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Protocol

from rhtl.grid import Cell
from rhtl.mission import Mission

EPSILON = 1e-3


class CellMetric(Protocol):
    def distance(self, src: Cell, dst: Cell) -> float: ...

    def distances(self, srcs: Sequence[Cell], dst: Cell) -> list[float]: ...


@dataclass(frozen=True)
class TransitionSystem:
    states: tuple[Cell, ...]
    initial: Cell
    labels: Mapping[Cell, frozenset[str]]
    weights: Mapping[tuple[Cell, Cell], float]  # (q, q') -> w_T; self-loops included

    def successors(self, q: Cell) -> tuple[Cell, ...]:
        return tuple(q2 for q2 in self.states if (q, q2) in self.weights)


def transition_system_states(mission: Mission) -> tuple[Cell, ...]:
    """Q_T: the start cell, then every cell with a static request (file order)."""
    cells = [mission.vehicle.start]
    for _, cs in mission.static:
        cells.extend(cs)
    return tuple(dict.fromkeys(cells))


def build_transition_system(mission: Mission, metric: CellMetric) -> TransitionSystem:
    """T for ``mission`` with weights from ``metric``."""
    states = transition_system_states(mission)
    static_label = mission.static_label
    labels = {q: frozenset({static_label[q]}) if q in static_label else frozenset() for q in states}
    weights: dict[tuple[Cell, Cell], float] = {}
    for q in states:
        for q2 in states:
            if q == q2:
                weights[(q, q2)] = EPSILON
                continue
            w = metric.distance(q, q2)
            if w != float("inf"):
                weights[(q, q2)] = w
    return TransitionSystem(
        states=states, initial=mission.vehicle.start, labels=labels, weights=weights
    )
