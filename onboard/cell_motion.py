"""When has the vehicle reached its target cell, and how far did it stray (pure).

Arrival is declared once the measured position has stayed inside the target cell shrunk
by ``margin_m`` for ``dwell_s`` of clock time, and the horizontal speed is below
``max_speed_mps``: a single noisy mocap sample on the facet never counts, and the
planner's next decision starts from a vehicle that is well inside its cell.

The *excursion* of a move is the largest distance by which the flown path left the union
of the current and target rectangles (0 while it stays inside), the figure the flight
summary reports as ``max_excursion_m``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

from onboard.vector_field import Point, Rect


@dataclass(frozen=True)
class ArrivalParams:
    margin_m: float = 0.12  # distance from every facet of the target
    dwell_s: float = 0.2  # time continuously inside the shrunk target
    max_speed_mps: float = 0.35  # horizontal speed at which arrival may be declared

    def __post_init__(self) -> None:
        if self.margin_m < 0 or self.dwell_s < 0 or self.max_speed_mps <= 0:
            raise ValueError(
                "ArrivalParams: expected margin_m >= 0, dwell_s >= 0, max_speed_mps > 0"
            )


DEFAULT_ARRIVAL = ArrivalParams()


class ArrivalDetector:
    """Feed it ``(t_s, pos_enu_m, speed)``; :meth:`update` returns True once arrived."""

    def __init__(self, target: Rect, params: ArrivalParams = DEFAULT_ARRIVAL) -> None:
        margin = min(params.margin_m, 0.45 * float(min(target.size_m)))
        self.target = target
        self.params = params
        self._margin_m = margin
        self._inside_since_s: float | None = None
        self.arrived_at_s: float | None = None

    def update(self, t_s: float, pos_enu_m: Point, speed_mps: float) -> bool:
        if self.arrived_at_s is not None:
            return True
        inside = (
            self.target.contains(pos_enu_m, self._margin_m)
            and speed_mps <= self.params.max_speed_mps
        )
        if not inside:
            self._inside_since_s = None
            return False
        if self._inside_since_s is None:
            self._inside_since_s = t_s
        if t_s - self._inside_since_s >= self.params.dwell_s:
            self.arrived_at_s = t_s
            return True
        return False


def excursion_m(pos_enu_m: Point, rects: Sequence[Rect]) -> float:
    """Distance from the point to the union of ``rects`` (0 inside any of them)."""
    return min(r.distance_outside_m(pos_enu_m) for r in rects)
