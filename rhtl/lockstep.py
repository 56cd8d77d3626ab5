"""Lockstep between the SITL and the processes that answer it (``--lockstep``).

Protocol (one simulated world, opt-in; without ``--lockstep`` nothing here runs):

* The SITL steps its physics, sends that step's MAVLink (ending with a ``SYSTEM_TIME``
  marker stamped with the step's time), publishes that step's mocap pose, camera frame and
  clock tick (:class:`rhtl.messages.ClockTick`, with ``speed`` 0 so no follower
  extrapolates past a tick) and a :class:`StepTick` naming the last pose and frame
  published (zenoh gives no order across keys: the flight interface and the vision process
  wait for those before they act on the step), and then *waits* before the next step until every gate due
  at this tick is open; then it reads the MAVLink that came in while it waited (at this
  tick, on any machine and at any ``--speed``) and steps on.

  - ``onboard``: the flight interface publishes a :class:`LockstepAck` on
    :func:`rhtl.keys.lockstep_ack` saying it has done everything due up to ``done_t_s``
    (whatever it sends because of that tick is on the MAVLink socket) and will next need
    to act at ``next_due_s``. Its actors are the setpoint loop and, before the loop, the
    one thread running the start-up or the take-off (:mod:`onboard.lockstep_responder`):
    the world waits at every tick that thread wakes at until it sleeps again. The SITL
    waits at tick t iff ``next_due_s <= t`` and ``done_t_s < t``; between those no round
    trip is made. With ``join=("onboard", ...)`` it also waits for the first answer.
  - ``vision``: on a tick that rendered a frame, the SITL waits until the vision process
    has published that frame's :class:`rhtl.messages.Observation` (``frame_seq`` ≥ the
    frame's). The vision process needs no change: its observation *is* its answer.
  - ``planner`` (``rhtl run``): the onboard ack's ``awaiting_seq`` says the vehicle waits
    for a planner command newer than that one (-1: it does not): 0 before the take-off
    was commanded, ``S`` once the move of command ``S`` has arrived. Awaiting 0 the SITL
    waits at every tick until the planner has had a command acknowledged (its
    :class:`PlannerAck` ``command_seq``); awaiting ``S`` it waits on every rendered frame
    until the planner has *handled* that frame's observation (``frame_seq``): found it
    unfit (taken before the arrival, from another cell, empty) or decided on it. A
    decision to move ends the wait once the onboard process has acknowledged the command
    (``command_seq`` > ``awaiting_seq``); until the onboard ack says so too (a fresh
    ``awaiting_seq`` of -1, sent as the command is taken) the SITL waits for *onboard*.
    So the take-off starts, and every move starts, at a tick fixed by the ticks before it;
    a hover decision handles the frame and waits ``hover_s`` of frames, not of anybody's
    clock. With ``join=(..., "planner")`` a planner that has not answered yet counts as
    one that has commanded nothing.

* Why deterministic: every input a participant acts on (poses, frames, the clock, the
  autopilot's MAVLink up to the marker) has been published before the SITL waits, and the
  SITL does not produce the next input until the answer to this one is in. So what each
  process computes at tick t depends on the ticks up to t only, never on how fast the
  machine is; what it sends to the autopilot is on the socket before its answer, so the
  SITL reads it at the same tick in every run.

* A participant that stops answering does not hang the run: :meth:`StepBarrier.wait`
  gives up after ``timeout_wall_s`` of wall time (the only wall-clock in the protocol) and
  raises :class:`LockstepTimeout` naming who did not answer and for which tick.

This module is pure bookkeeping (no sockets): the SITL (:mod:`sitl.app`), the flight
interface (:mod:`onboard.lockstep_responder`) and the planner
(:mod:`ground_station.lockstep_planner`) wire it to zenoh.
"""

from __future__ import annotations

import logging
import math
import struct
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass

from rhtl.errors import RhtlError
from rhtl.messages import MAX_TIME_S, WIRE_VERSION, MessageError, unpack_message

PARTICIPANTS = ("onboard", "vision", "planner")
_ACK = struct.Struct("<4sBxxxddq")
_PLANNER_ACK = struct.Struct("<4sBxxxqq")
_STEP = struct.Struct("<4sBxxxdqq")
_MAX_SEQ = 2**62
_T_EPS_S = 1e-9  # ticks travel as doubles: an honest answer repeats the tick exactly

log = logging.getLogger(__name__)
PLANNER_DONE_SEQ = _MAX_SEQ  # command_seq of a planner that has finished: never wait for it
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
    next simulated time the sender must act at (:data:`_NEVER_S` for nothing scheduled);
    ``awaiting_seq``: the vehicle waits for a planner command newer than this one (0: the
    take-off; ``S``: the move of command ``S`` has arrived), -1: it waits for none."""

    done_t_s: float
    next_due_s: float
    awaiting_seq: int = -1

    def to_bytes(self) -> bytes:
        return _ACK.pack(
            b"RLCK", WIRE_VERSION, self.done_t_s, min(self.next_due_s, _NEVER_S), self.awaiting_seq
        )

    @classmethod
    def from_bytes(cls, data: bytes) -> LockstepAck:
        _, _, done, due, awaiting = unpack_message(_ACK, b"RLCK", data, "lockstep ack")
        _check_time("lockstep ack", "done_t_s", done)
        _check_time("lockstep ack", "next_due_s", due)
        _check_seq("lockstep ack", "awaiting_seq", awaiting, -1)
        return cls(done_t_s=done, next_due_s=due, awaiting_seq=awaiting)


@dataclass(frozen=True)
class PlannerAck:
    """The planner's answer: every observation up to ``frame_seq`` is handled (-1: none
    yet), and the onboard process has acknowledged every command up to ``command_seq``
    (:data:`PLANNER_DONE_SEQ`: the planner has finished and is never waited for again)."""

    frame_seq: int
    command_seq: int

    def to_bytes(self) -> bytes:
        return _PLANNER_ACK.pack(b"RLPA", WIRE_VERSION, self.frame_seq, self.command_seq)

    @classmethod
    def from_bytes(cls, data: bytes) -> PlannerAck:
        _, _, frame_seq, command_seq = unpack_message(_PLANNER_ACK, b"RLPA", data, "planner ack")
        _check_seq("planner ack", "frame_seq", frame_seq, -1)
        _check_seq("planner ack", "command_seq", command_seq, 0)
        return cls(frame_seq=frame_seq, command_seq=command_seq)


@dataclass(frozen=True)
class StepTick:
    """The SITL's step, for followers that must see it whole: its time, and the seq of the
    last motion-capture pose and camera frame published up to it (-1: none yet). zenoh runs
    each subscriber's callbacks on its own thread, so a tick can be handled before the pose
    published ahead of it; a follower that acts on a tick waits until it has handled that
    pose (and, for a frame, the poses up to it)."""

    t_s: float
    pose_seq: int
    frame_seq: int

    def to_bytes(self) -> bytes:
        return _STEP.pack(b"RLST", WIRE_VERSION, self.t_s, self.pose_seq, self.frame_seq)

    @classmethod
    def from_bytes(cls, data: bytes) -> StepTick:
        _, _, t_s, pose_seq, frame_seq = unpack_message(_STEP, b"RLST", data, "step tick")
        _check_time("step tick", "t_s", t_s)
        _check_seq("step tick", "pose_seq", pose_seq, -1)
        _check_seq("step tick", "frame_seq", frame_seq, -1)
        return cls(t_s=t_s, pose_seq=pose_seq, frame_seq=frame_seq)


def _check_time(what: str, name: str, v: float) -> None:
    if not math.isfinite(v) or not 0.0 <= v <= MAX_TIME_S:
        raise MessageError(f"{what}: {name} = {v!r}, expected [0, {MAX_TIME_S:g}]")


def _check_seq(what: str, name: str, v: int, lowest: int) -> None:
    if not lowest <= v <= _MAX_SEQ:
        raise MessageError(f"{what}: {name} = {v}, expected [{lowest}, 2**62]")


class StepBarrier:
    """The SITL's side: the latest answer of each participant, and the wait for a tick.

    ``required``: who is waited for: the flight interface and the planner from their first
    answer on, vision from the first frame on; ``join``: who is also waited for *before*
    its first answer (``rhtl run``: the flight interface from the first step, so the world
    does not move while the stack starts; the planner from the moment the vehicle waits
    for the take-off), with ``join_timeout_wall_s`` for a first answer.
    Thread-safe: answers arrive on zenoh callback threads."""

    def __init__(
        self,
        required: tuple[str, ...],
        timeout_wall_s: float = 10.0,
        join_timeout_wall_s: float = 60.0,
        monotonic: Callable[[], float] = time.monotonic,
        join: tuple[str, ...] = (),
    ) -> None:
        unknown = [p for p in (*required, *join) if p not in PARTICIPANTS]
        if unknown:
            raise ValueError(f"lockstep participants {unknown}: expected some of {PARTICIPANTS}")
        self.required = required
        self.join = join
        self.timeout_wall_s = timeout_wall_s
        self.join_timeout_wall_s = join_timeout_wall_s
        self._monotonic = monotonic
        self._cond = threading.Condition()
        self._onboard: LockstepAck | None = None
        self._vision_seq = -1
        self._planner: PlannerAck | None = None
        self.waits = 0  # ticks at which the SITL had to wait for someone
        self.wait_wall_s = 0.0
        # what the SITL has published so far (:meth:`published`): an answer for a later tick
        # or frame cannot be honest and is refused (one such answer once switched the wait
        # off for good, since answers only grow)
        self._horizon_t_s = -math.inf
        self._horizon_frame_seq = -1
        self.answers_refused = 0

    def published(self, t_s: float, frame_seq: int | None = None) -> None:
        """The SITL is about to publish tick ``t_s`` (and frame ``frame_seq``): answers up to
        these are possible from now on. Call before the step's messages go out."""
        with self._cond:
            self._horizon_t_s = max(self._horizon_t_s, t_s)
            if frame_seq is not None:
                self._horizon_frame_seq = max(self._horizon_frame_seq, frame_seq)

    def _refuse(self, what: str) -> None:
        self.answers_refused += 1
        if self.answers_refused in (1, 10, 100) or self.answers_refused % 1000 == 0:
            log.warning("lockstep: %s not published yet: refused (%d so far)", what,
                        self.answers_refused)  # fmt: skip

    # ------------------------------------------------------------------ answers
    def onboard_ack(self, ack: LockstepAck) -> None:
        with self._cond:
            if ack.done_t_s > self._horizon_t_s + _T_EPS_S:
                self._refuse(f"an onboard answer for t={ack.done_t_s:g} s")
                return
            old = self._onboard
            if old is None or ack.done_t_s >= old.done_t_s:
                self._onboard = ack
            self._cond.notify_all()

    def vision_observed(self, frame_seq: int) -> None:
        with self._cond:
            if frame_seq > self._horizon_frame_seq:
                self._refuse(f"an observation of frame {frame_seq}")
                return
            self._vision_seq = max(self._vision_seq, frame_seq)
            self._cond.notify_all()

    def planner_answered(self, ack: PlannerAck) -> None:
        with self._cond:
            if ack.frame_seq > self._horizon_frame_seq:
                self._refuse(f"a planner answer for frame {ack.frame_seq}")
                return
            old = self._planner
            if old is None:
                self._planner = ack
            else:  # both fields only grow: a reordered answer never moves them back
                self._planner = PlannerAck(
                    max(old.frame_seq, ack.frame_seq), max(old.command_seq, ack.command_seq)
                )
            self._cond.notify_all()

    # ------------------------------------------------------------------ the wait
    def missing(self, t_s: float, frame_seq: int | None, joins: bool = True) -> tuple[str, ...]:
        """Who must still answer before the world steps past tick ``t_s`` (``frame_seq``:
        the frame rendered at this tick, if any; ``joins``: whether those in ``join`` are
        waited for before their first answer: the SITL holds that until it has published
        what they start from, a pose and a frame)."""
        with self._cond:
            return self._missing(t_s, frame_seq, joins)

    def _missing(self, t_s: float, frame_seq: int | None, joins: bool = True) -> tuple[str, ...]:
        out = []
        a, p = self._onboard, self._planner
        if "onboard" in self.required:
            if a is None:
                if joins and "onboard" in self.join:
                    out.append("onboard")
            elif a.next_due_s <= t_s and a.done_t_s < t_s:
                out.append("onboard")
            elif p is not None and 0 <= a.awaiting_seq < p.command_seq:
                out.append("onboard")  # a command taken that its ack does not show yet
        if "vision" in self.required and frame_seq is not None and self._vision_seq < frame_seq:
            out.append("vision")
        if "planner" in self.required and a is not None and a.awaiting_seq >= 0:
            if p is None:
                if joins and "planner" in self.join:
                    out.append("planner")
            elif p.command_seq <= a.awaiting_seq and (
                a.awaiting_seq == 0 or (frame_seq is not None and p.frame_seq < frame_seq)
            ):
                out.append("planner")
        return tuple(out)

    def _joined(self) -> bool:
        """Every participant waited for has answered once (the timeout is the short one)."""
        return (
            ("vision" not in self.required or self._vision_seq >= 0)
            and ("onboard" not in self.join or self._onboard is not None)
            and ("planner" not in self.join or self._planner is not None)
        )

    def wait(
        self,
        t_s: float,
        frame_seq: int | None,
        stop: threading.Event,
        republish: Callable[[], None] | None = None,
        joins: bool = True,
    ) -> None:
        """Block until nobody is missing at ``t_s`` (or ``stop`` is set). Raises
        :class:`LockstepTimeout` after the timeout (``join_timeout_wall_s`` while a
        required participant has never answered). ``republish`` is called every 0.1 s of
        waiting (the SITL re-sends its tick for processes that subscribed late)."""
        with self._cond:
            missing = self._missing(t_s, frame_seq, joins)
            if not missing:
                return
            self.waits += 1
            start = self._monotonic()
            last_pub = start
            while missing and not stop.is_set():
                now = self._monotonic()
                limit = self.timeout_wall_s if self._joined() else self.join_timeout_wall_s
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
                missing = self._missing(t_s, frame_seq, joins)
            self.wait_wall_s += self._monotonic() - start


def never_s() -> float:
    """``next_due_s`` for "nothing scheduled"."""
    return _NEVER_S
