"""The flight interface's side of ``--lockstep`` (the protocol: :mod:`rhtl.lockstep`).

On every SITL clock tick, and after every scheduled setpoint of the flight loop, the
responder publishes a :class:`rhtl.lockstep.LockstepAck` on :func:`rhtl.keys.lockstep_ack`:
``done_t_s`` = the latest tick, ``next_due_s`` = the loop's next scheduled setpoint
(:attr:`onboard.flight_interface.FlightInterface.setpoint_due_s`; none before take-off and
after the loop has stopped). It says nothing while the setpoint due at or before the latest
tick has not been sent yet: the loop's own callback (``on_schedule``, called after the
setpoint is on the MAVLink socket) answers then. An answer equal to the previous one is not
sent again, so between setpoints the SITL steps without a round trip.
"""

from __future__ import annotations

import logging
import threading
from typing import Any

import zenoh

from onboard.flight_interface import FlightInterface
from rhtl import keys
from rhtl.lockstep import LockstepAck, never_s
from rhtl.messages import ClockTick, decode_sample

log = logging.getLogger(__name__)


class LockstepResponder:
    """Answers the SITL's ticks; until :meth:`attach` gives it the flight interface (which it
    then hooks through ``fi.on_schedule``) nothing is due, so the SITL is not held while
    this process waits for its first pose and the autopilot's heartbeat."""

    def __init__(self, session: zenoh.Session, vehicle: str = keys.DEFAULT_VEHICLE) -> None:
        self._fi: FlightInterface | None = None
        self._lock = threading.Lock()
        self._tick_s: float | None = None
        self._last: LockstepAck | None = None
        self.acks_sent = 0
        self._pub = session.declare_publisher(
            keys.lockstep_ack(vehicle),
            congestion_control=zenoh.CongestionControl.BLOCK,
            express=True,
        )
        self._sub: Any = session.declare_subscriber(keys.sim_clock(), self._on_tick)

    def _on_tick(self, sample: Any) -> None:
        tick = decode_sample(sample, ClockTick.from_bytes, "clock tick", log)
        if tick is None:
            return
        with self._lock:
            if self._tick_s is None or tick.t_s > self._tick_s:
                self._tick_s = tick.t_s
                self._answer()
            elif self._last is not None and tick.t_s == self._last.done_t_s:
                # the SITL re-sent its tick while waiting (a lost answer): say it again
                self._pub.put(self._last.to_bytes())

    def attach(self, fi: FlightInterface) -> None:
        with self._lock:
            self._fi = fi
            fi.on_schedule = self.poke
            self._answer()

    def poke(self) -> None:
        """The flight loop has sent a scheduled setpoint (or stopped): answer if we can."""
        with self._lock:
            self._answer()

    def _answer(self) -> None:
        tick = self._tick_s
        if tick is None:
            return
        due = None if self._fi is None else self._fi.setpoint_due_s
        if due is not None and due <= tick:
            return  # the setpoint due at this tick is not on the wire yet
        ack = LockstepAck(done_t_s=tick, next_due_s=never_s() if due is None else due)
        if ack == self._last:
            return
        self._last = ack
        self._pub.put(ack.to_bytes())
        self.acks_sent += 1

    def close(self) -> None:
        if self._fi is not None:
            self._fi.on_schedule = None
        self._sub.undeclare()
        self._pub.undeclare()
