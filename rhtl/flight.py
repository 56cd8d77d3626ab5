"""What the mission runner flies through: the :class:`Flight` protocol and its results.

Two implementations: :class:`onboard.flight_interface.FlightInterface` (the flight
interface itself, in the process that talks MAVLink) and
:class:`rhtl.onboard_client.OnboardClient` (the planner's side of the process boundary:
the same verbs carried over zenoh to ``rhtl onboard``). The runner knows only this module.

Errors: :class:`FlightError` is the base; :class:`FlightAborted` means a failsafe or a
refusal has started a landing (the mission is *aborted*); :class:`OnboardLost` means the
planner can no longer reach the flight interface at all (the run has *failed*: the
vehicle's own timeout lands it).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Protocol

from rhtl.errors import RhtlError
from rhtl.grid import Cell


class FlightError(RhtlError, RuntimeError):
    """Base class of the flight errors."""


class FlightAborted(FlightError):
    """A failsafe ended the flight (a landing has been started). ``reason`` says why."""

    def __init__(self, reason: str) -> None:
        super().__init__(reason)
        self.reason = reason


class OnboardLost(FlightError):
    """The flight-interface process stopped answering (no state within its timeout, or its
    process exited). ``reason`` says which."""

    def __init__(self, reason: str) -> None:
        super().__init__(reason)
        self.reason = reason


@dataclass(frozen=True)
class CellReached:
    cell: Cell
    t_s: float  # clock time of arrival


class Flight(Protocol):
    """The verbs the runner uses. ``fly_to`` and ``take_off`` block until arrival and raise
    :class:`FlightAborted` or :class:`OnboardLost`; ``hold`` keeps the current cell for a
    while of mission time; ``land`` is idempotent; ``stats`` is a JSON-able summary."""

    def take_off(self) -> CellReached: ...

    def fly_to(self, cell: Cell, target: Cell | None = None) -> CellReached: ...

    def hold(self, duration_s: float) -> None: ...

    def land(self) -> Any: ...
