"""Serviced means gone: which dynamic service requests the vehicle serves at a decision,
and the sensed labels with every served request taken out, before Alg. 2 forms φ_l.

The paper serves a request "by visiting that cell" (Sec. III). A request on the vehicle's
own cell is therefore already served when the controller decides there, and must not be
in φ_l: with a higher-priority request in sight, ``(!low U high)`` would be false at the
first letter and Alg. 3 would abort on the very cell it has just served. What the floor
shows at that moment depends on the world, not on the mission:

* the SITL (like an operator switching a projector off) clears the colour the moment the
  vehicle enters the cell, so the observation taken after arrival shows it ``free``;
* ``rhtl plan``'s grid world and a slow real projector still show it at that decision,
  and a slow projector keeps showing it for a while after the vehicle has left.

:class:`ServedRequests` makes the decision the same in every case, from the inputs alone:

* **Served** at a decision at cell c: the service request the previous decision's
  (cleaned) labels showed on c — the vehicle has arrived where it was — and the service
  request the camera shows on c now, each once.
* **Gone**: a served ``(cell, request)`` stays out of the labels, wherever the vehicle
  is, until that cell is sensed (not ``unknown``) without that request: then the colour
  has cleared, and a request seen there later is a new one. So a slow projector cannot
  draw the vehicle back to a cell it has served.
* Avoidance requests are never served and never removed.

Pure and deterministic (no clocks): replaying the same ``(cell, labels)`` inputs in order
reproduces the same served requests.
"""

from __future__ import annotations

from collections.abc import Collection, Mapping
from collections.abc import Set as AbstractSet

from rhtl.grid import Cell


class ServedRequests:
    """The memory behind "serviced means gone" (see the module docstring)."""

    def __init__(self, service: AbstractSet[str]) -> None:
        self.service = frozenset(service)
        self._still_shown: set[tuple[Cell, str]] = set()  # served, colour not yet seen cleared
        self._previous: dict[Cell, str] = {}  # the cleaned labels of the previous decision

    def visit(
        self, cell: Cell, labels: Mapping[Cell, str], known: Collection[Cell]
    ) -> tuple[tuple[str, ...], dict[Cell, str]]:
        """The vehicle decides at ``cell`` with the window's dynamic ``labels`` (as sensed)
        and ``known`` the window cells whose label the camera could tell. Returns the
        service requests served here (in order: the one seen on the way in, then the one
        shown now) and the labels with every served request removed."""
        served: list[str] = []
        before = self._previous.get(cell)
        if before in self.service:
            served.append(before)
        now = labels.get(cell)
        if now in self.service and now not in served and (cell, now) not in self._still_shown:
            served.append(now)
        self._still_shown.update((cell, r) for r in served)
        self._still_shown = {
            (c, r) for c, r in self._still_shown if c not in known or labels.get(c) == r
        }
        cleaned = {c: r for c, r in labels.items() if (c, r) not in self._still_shown}
        self._previous = cleaned
        return tuple(served), cleaned

    def memory(self) -> tuple[frozenset[tuple[Cell, str]], frozenset[tuple[Cell, str]]]:
        """A hashable snapshot of what the next :meth:`visit` depends on besides its inputs."""
        return frozenset(self._still_shown), frozenset(self._previous.items())
