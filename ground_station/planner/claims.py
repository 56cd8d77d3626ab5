"""Who serves a dynamic service request in a fleet: claims, and requests already served.

A vehicle that senses a service request nobody else holds *claims* it; the other
vehicles leave it out of φ_l while the claim is live, and a served request disappears
for everyone. The book is a plain value-keeping object that every planner of the fleet
keeps a copy of, fed by the claims and releases published on zenoh
(:mod:`rhtl.keys` ``planner/claim``), so each planner decides from the same facts.

Design decisions:

* A claim is ``(request, cell)`` → :class:`Claim` ``(vehicle, stamp, distance)``. The
  earlier stamp wins; claims of the same stamp are ordered by the claimant's Manhattan
  distance to the cell, then by vehicle name: total and deterministic, so every copy of
  the book agrees whatever order the messages arrive in.
* A claim is live until its vehicle releases it (the request left its window, or it
  deferred it), serves it, or does not renew it for ``ttl`` (stamp units: steps in
  ``rhtl plan``, seconds of mission time in flight). The claimant renews it at every
  decision that still sees it, so a vehicle that stops deciding (landed, crashed, link
  lost) frees its requests after ``ttl``.
* Served ``(request, cell)`` pairs are masked for every vehicle until some vehicle sees
  that cell without the request (the colour cleared); a request seen there later is a
  new one (the rule of :mod:`~ground_station.planner.served_requests`, fleet-wide).
* Pure: no clocks (stamps are passed in), no I/O.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass

from rhtl.grid import Cell

Key = tuple[str, Cell]  # (service request, cell)


@dataclass(frozen=True)
class Claim:
    stamp: float
    distance: int
    vehicle: str
    renewed: float = 0.0  # last renewal (the ttl runs from here)

    def rank(self) -> tuple[float, int, str]:
        return (self.stamp, self.distance, self.vehicle)


class ClaimBook:
    """Claims and served requests of one fleet (see the module docstring)."""

    def __init__(self, ttl: float) -> None:
        if not ttl > 0:
            raise ValueError(f"ttl must be positive, got {ttl}")
        self.ttl = ttl
        self._claims: dict[Key, Claim] = {}
        self._served: dict[Key, str] = {}  # masked until seen cleared -> who served it
        self.served_log: list[tuple[str, Cell, str, float]] = []  # (request, cell, by, stamp)

    # -- queries
    def holder(self, key: Key, now: float) -> str | None:
        """The vehicle whose claim on ``key`` is live at ``now``, or None."""
        c = self._claims.get(key)
        if c is None:
            return None
        if now - c.renewed > self.ttl:
            del self._claims[key]
            return None
        return c.vehicle

    def is_served(self, key: Key) -> bool:
        return key in self._served

    def claims_of(self, vehicle: str) -> frozenset[Key]:
        return frozenset(k for k, c in self._claims.items() if c.vehicle == vehicle)

    def live(self, now: float) -> dict[Key, Claim]:
        return {k: c for k, c in list(self._claims.items()) if self.holder(k, now) is not None}

    # -- updates (what a planner decides, or hears another planner decided)
    def claim(self, key: Key, vehicle: str, stamp: float, distance: int) -> bool:
        """``vehicle`` claims ``key`` at ``stamp`` from ``distance`` cells away; renews its
        own live claim. Returns True when ``vehicle`` holds the claim afterwards."""
        if key in self._served:
            return False
        new = Claim(stamp, distance, vehicle, renewed=stamp)
        old = self._claims.get(key)
        if old is not None and stamp - old.renewed > self.ttl:
            old = None  # expired
        if old is None:
            self._claims[key] = new
            return True
        if old.vehicle == vehicle:
            self._claims[key] = Claim(old.stamp, min(old.distance, distance), vehicle, stamp)
            return True
        if new.rank() < old.rank():
            self._claims[key] = new
            return True
        return False

    def release(self, key: Key, vehicle: str) -> None:
        c = self._claims.get(key)
        if c is not None and c.vehicle == vehicle:
            del self._claims[key]

    def serve(self, key: Key, vehicle: str, stamp: float) -> bool:
        """``vehicle`` served ``key``. Returns False when it was served already (by
        anyone) and not seen cleared since: a second service, which must not happen."""
        self._claims.pop(key, None)
        if key in self._served:
            return False
        self._served[key] = vehicle
        self.served_log.append((key[0], key[1], vehicle, stamp))
        return True

    def seen(self, window: Mapping[Cell, str]) -> None:
        """A vehicle sensed ``window``: served requests whose cell shows something else
        (and is not "unknown") are cleared, so a new request there counts anew."""
        for key in list(self._served):
            request, cell = key
            shown = window.get(cell)
            if shown is not None and shown != "unknown" and shown != request:
                del self._served[key]

    def masked(self, vehicle: str, keys: Iterable[Key], now: float) -> frozenset[Key]:
        """Of ``keys``, those ``vehicle`` must leave out of φ_l: served, or held by
        another vehicle's live claim."""
        out = set()
        for k in keys:
            h = self.holder(k, now)
            if k in self._served or (h is not None and h != vehicle):
                out.add(k)
        return frozenset(out)
