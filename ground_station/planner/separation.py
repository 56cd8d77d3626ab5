"""Separation in a fleet: which cells a vehicle may not enter at a decision, who is waiting
for whom, and how a deadlock is detected and broken.

Design decisions (docs/architecture.md, "A fleet", says why this excludes collisions):

* **Reservations.** Every vehicle holds the cell it is on and the cell its last decision
  sent it to (the same cell while it hovers). A deciding vehicle may not enter any cell
  another vehicle holds: those cells leave U for this decision
  (``RecedingHorizonController.decide(blocked=...)``). Holding its own cell is always
  allowed, so a vehicle always has a safe action: wait.
* **Waiting.** A vehicle *waits* when its decision keeps it on its cell while some other
  vehicle's reservation lies in its sensing window; it waits *on* those vehicles.
* **Deadlock** is a set of vehicles, each waiting for ``patience`` decisions in a row on
  others of the set (a closed set of the wait-for graph: none of them moves, and none
  waits on a vehicle outside the set that could move away). It is broken by the member
  that is not on a static cell (the others wait for that one to leave), has given way
  least since its G last reached an accepting state, and has the lowest priority (last
  in the fleet file) stepping aside: to a
  neighbour cell that nobody holds, is not a state of its T (the static word is
  untouched), nor a known avoidance, unknown or claimed cell, farthest from the others
  of the set, and then holds there for ``aside_for`` (stamp units) so the others pass
  (without the hold it steps straight back into the way). If no member can step aside the
  deadlock is reported, never hidden.
* Pure: no clocks, no I/O.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass

from rhtl.grid import Cell


@dataclass(frozen=True)
class Occupancy:
    """What one vehicle holds: where it is and where its last decision sent it."""

    cell: Cell
    next_cell: Cell

    def cells(self) -> frozenset[Cell]:
        return frozenset({self.cell, self.next_cell})


def reserved_by_others(occupancy: Mapping[str, Occupancy], me: str) -> dict[Cell, str]:
    """Cell -> the other vehicle that holds it (first by name if several do)."""
    out: dict[Cell, str] = {}
    for name in sorted(occupancy):
        if name == me:
            continue
        for c in sorted(occupancy[name].cells()):
            out.setdefault(c, name)
    return out


def neighbours(cell: Cell) -> tuple[Cell, ...]:
    x, y = cell
    return ((x, y - 1), (x - 1, y), (x, y + 1), (x + 1, y))


class WaitGraph:
    """Who has been waiting on whom, and for how many decisions in a row."""

    def __init__(self, patience: int, priority: Mapping[str, int]) -> None:
        """``priority``: vehicle -> rank, lower first (the fleet file's order)."""
        if patience < 1:
            raise ValueError(f"patience must be >= 1, got {patience}")
        self.patience = patience
        self.priority = dict(priority)
        self._count: dict[str, int] = {}
        self._on: dict[str, frozenset[str]] = {}

    def record(self, vehicle: str, waiting_on: frozenset[str]) -> None:
        """``vehicle`` decided: waiting on ``waiting_on`` (empty: it moved or is free)."""
        if waiting_on:
            self._count[vehicle] = self._count.get(vehicle, 0) + 1
            self._on[vehicle] = waiting_on
        else:
            self._count.pop(vehicle, None)
            self._on.pop(vehicle, None)

    def waiting(self, vehicle: str) -> int:
        return self._count.get(vehicle, 0)

    def deadlock_of(self, vehicle: str) -> tuple[str, ...]:
        """The deadlocked set ``vehicle`` belongs to (sorted), or () if none: every
        member has waited ``patience`` decisions, and the set is closed under "waits on"."""
        if self._count.get(vehicle, 0) < self.patience:
            return ()
        members = {vehicle}
        frontier = [vehicle]
        while frontier:
            v = frontier.pop()
            for w in self._on.get(v, ()):
                if self._count.get(w, 0) < self.patience:
                    return ()  # waits on someone who is not stuck: not a deadlock
                if w not in members:
                    members.add(w)
                    frontier.append(w)
        return tuple(sorted(members)) if len(members) > 1 else ()

    def give_way_order(
        self, members: tuple[str, ...], first: Callable[[str], tuple[int, ...]] = lambda v: ()
    ) -> tuple[str, ...]:
        """``members`` in the order they step aside: by ``first`` (the caller's rule),
        then lowest priority first."""
        return tuple(sorted(members, key=lambda v: (*first(v), -self.priority.get(v, 0), v)))

    def broken(self, members: tuple[str, ...]) -> None:
        for m in members:
            self._count.pop(m, None)
            self._on.pop(m, None)


def step_aside(
    cell: Cell,
    others: list[Cell],
    allowed: Callable[[Cell], bool],
) -> Cell | None:
    """The neighbour of ``cell`` that ``allowed`` admits, farthest (Manhattan, summed)
    from ``others``; ties by cell order. None if there is none."""
    best: tuple[int, Cell] | None = None
    for c in neighbours(cell):
        if not allowed(c):
            continue
        score = sum(abs(c[0] - o[0]) + abs(c[1] - o[1]) for o in others)
        key = (-score, c)
        if best is None or key < (-best[0], best[1]):
            best = (score, c)
    return None if best is None else best[1]
