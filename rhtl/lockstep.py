"""Lockstep between the SITL and the processes that answer it (``--lockstep``).

Protocol (one simulated world, opt-in; without ``--lockstep`` nothing here runs):

* The SITL steps its physics, publishes that step's mocap pose, camera frame and clock tick
  (:class:`rhtl.messages.ClockTick`, with ``speed`` 0 so no follower extrapolates past a
  tick), and then *waits* before the next step until every gate due at this tick is open:

  - ``onboard``: the flight interface publishes a :class:`LockstepAck` on
    :func:`rhtl.keys.lockstep_ack` saying it has done everything due up to ``done_t_s``
    (the setpoint of that period is on the MAVLink socket) and will next need to act at
    ``next_due_s``. While an arrival it published waits for the planner's decision, its
    ``next_due_s`` is its ``done_t_s``: the world stops until the decision has reached the
    flight interface. The SITL waits at tick t iff ``next_due_s <= t`` and
    ``done_t_s < t``; between setpoints no round trip is made.
  - ``vision``: on a tick that rendered a frame, the SITL waits until the vision process
    has published that frame's :class:`rhtl.messages.Observation` (``frame_seq`` ≥ the
    frame's). The vision process needs no change: its observation *is* its answer.

* Why deterministic: every input a participant acts on (poses, frames, the clock) has been
  published before the SITL waits, and the SITL does not produce the next input until the
  answer to this one is in. So what each process computes at tick t depends on the ticks
  up to t only, never on how fast the machine is; the MAVLink setpoint is sent before the
  ack on the same host, so it is in the SITL's socket when the next step reads it.

* A participant that stops answering does not hang the run: :meth:`StepBarrier.wait`
  gives up after ``timeout_wall_s`` of wall time (the only wall-clock in the protocol) and
  raises :class:`LockstepTimeout` naming who did not answer and for which tick.

This module is pure bookkeeping (no sockets): the SITL (:mod:`sitl.app`) and the flight
interface (:mod:`onboard.lockstep_responder`) wire it to zenoh.
"""

from __future__ import annotations

import math
import struct
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass

from rhtl.errors import RhtlError
from rhtl.messages import MAX_TIME_S, WIRE_VERSION, MessageError

PARTICIPANTS = ("onboard", "vision")
_ACK = struct.Struct("<4sBxxxdd")
_NEVER_S = MAX_TIME_S  # next_due_s of a participant with nothing scheduled


class LockstepTimeout(RhtlError, TimeoutError):
    """A participant did not answer a tick within the wall-clock timeout."""

    def __init__(self, missing: tuple[str, ...], t_s: float, timeout_wall_s: float) -> None:
        self.missing = missing
        self.t_s = t_s
        super().__init__(
            f"lockstep: {', '.join(missing)} did not answer the tick at t={t_s:.3f} s "
            f"within {timeout_wall_s:.1f} s of wall time"
        )


@dataclass(frozen=True)
class LockstepAck:
    """``done_t_s``: everything due up to this simulated time is done; ``next_due_s``: the
    next simulated time the sender must act at (:data:`_NEVER_S` for nothing scheduled)."""

    done_t_s: float
    next_due_s: float

    def to_bytes(self) -> bytes:
        return _ACK.pack(b"RLCK", WIRE_VERSION, self.done_t_s, min(self.next_due_s, _NEVER_S))

    @classmethod
    def from_bytes(cls, data: bytes) -> LockstepAck:
        if len(data) != _ACK.size:
            raise MessageError(f"lockstep ack: {len(data)} bytes, expected {_ACK.size}")
        magic, version, done, due = _ACK.unpack(data)
        if magic != b"RLCK":
            raise MessageError(f"lockstep ack: magic {magic!r}, expected b'RLCK'")
        if version != WIRE_VERSION:
            raise MessageError(f"lockstep ack: version {version}, expected {WIRE_VERSION}")
        for name, v in (("done_t_s", done), ("next_due_s", due)):
            if not math.isfinite(v) or not 0.0 <= v <= MAX_TIME_S:
                raise MessageError(f"lockstep ack: {name} = {v!r}, expected [0, {MAX_TIME_S:g}]")
        return cls(done_t_s=done, next_due_s=due)


class StepBarrier:
    """The SITL's side: the latest answer of each participant, and the wait for a tick.

    ``required``: who is waited for. The flight interface is waited for from its first
    answer on (``rhtl run`` starts it only once poses and an observation are in, so the
    world cannot wait for it at t = 0; nothing before take-off is on its schedule anyway);
    vision from the first frame on, with ``join_timeout_wall_s`` for its first answer.
    Thread-safe: answers arrive on zenoh callback threads."""

    def __init__(
        self,
        required: tuple[str, ...],
        timeout_wall_s: float = 10.0,
        join_timeout_wall_s: float = 60.0,
        monotonic: Callable[[], float] = time.monotonic,
    ) -> None:
        unknown = [p for p in required if p not in PARTICIPANTS]
        if unknown:
            raise ValueError(f"lockstep participants {unknown}: expected some of {PARTICIPANTS}")
        self.required = required
        self.timeout_wall_s = timeout_wall_s
        self.join_timeout_wall_s = join_timeout_wall_s
        self._monotonic = monotonic
        self._cond = threading.Condition()
        self._onboard: LockstepAck | None = None
        self._vision_seq = -1
        self.waits = 0  # ticks at which the SITL had to wait for someone
        self.wait_wall_s = 0.0

    # ------------------------------------------------------------------ answers
    def onboard_ack(self, ack: LockstepAck) -> None:
        with self._cond:
            old = self._onboard
            if old is None or ack.done_t_s >= old.done_t_s:
                self._onboard = ack
            self._cond.notify_all()

    def vision_observed(self, frame_seq: int) -> None:
        with self._cond:
            self._vision_seq = max(self._vision_seq, frame_seq)
            self._cond.notify_all()

    # ------------------------------------------------------------------ the wait
    def missing(self, t_s: float, frame_seq: int | None) -> tuple[str, ...]:
        """Who must still answer before the world steps past tick ``t_s`` (``frame_seq``:
        the frame rendered at this tick, if any)."""
        with self._cond:
            return self._missing(t_s, frame_seq)

    def _missing(self, t_s: float, frame_seq: int | None) -> tuple[str, ...]:
        out = []
        if "onboard" in self.required:
            a = self._onboard  # not joined yet: nothing of it is due (see the class)
            if a is not None and a.next_due_s <= t_s and a.done_t_s < t_s:
                out.append("onboard")
        if "vision" in self.required and frame_seq is not None and self._vision_seq < frame_seq:
            out.append("vision")
        return tuple(out)

    def wait(
        self,
        t_s: float,
        frame_seq: int | None,
        stop: threading.Event,
        republish: Callable[[], None] | None = None,
    ) -> None:
        """Block until nobody is missing at ``t_s`` (or ``stop`` is set). Raises
        :class:`LockstepTimeout` after the timeout (``join_timeout_wall_s`` while a
        required participant has never answered). ``republish`` is called every 0.1 s of
        waiting (the SITL re-sends its tick for processes that subscribed late)."""
        with self._cond:
            missing = self._missing(t_s, frame_seq)
            if not missing:
                return
            self.waits += 1
            start = self._monotonic()
            last_pub = start
            while missing and not stop.is_set():
                now = self._monotonic()
                joined = self._vision_seq >= 0 or "vision" not in self.required
                limit = self.timeout_wall_s if joined else self.join_timeout_wall_s
                if now - start > limit:
                    self.wait_wall_s += now - start
                    raise LockstepTimeout(missing, t_s, limit)
                if republish is not None and now - last_pub >= 0.1:
                    last_pub = now
                    self._cond.release()
                    try:
                        republish()
                    finally:
                        self._cond.acquire()
                self._cond.wait(0.02)
                missing = self._missing(t_s, frame_seq)
            self.wait_wall_s += self._monotonic() - start


def never_s() -> float:
    """``next_due_s`` for "nothing scheduled"."""
    return _NEVER_S
