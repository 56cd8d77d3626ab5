"""The flight interface's side of ``--lockstep`` (the protocol: :mod:`rhtl.lockstep`).

The responder follows the SITL's steps (:class:`rhtl.lockstep.StepTick` on
:func:`rhtl.keys.lockstep_step`) and is this process's clock: it moves the clock to a step
only once the motion-capture pose the step names has been handled (forwarded to the
autopilot, in the pose stream), because zenoh runs each key's callbacks on a thread of its
own and a tick can otherwise overtake the pose published before it. It answers every step
with a :class:`rhtl.lockstep.LockstepAck` on
:func:`rhtl.keys.lockstep_ack` (``done_t_s`` = the tick, ``next_due_s`` = the tick: the SITL
waits for the next one too), once everything this process does because of that tick has
been sent to the autopilot. Three things can still be owed:

* **the setpoint loop's setpoint** due at or before the tick
  (:attr:`onboard.flight_interface.FlightInterface.setpoint_due_s`): the loop answers
  itself through ``on_schedule``, called once the setpoint is on the MAVLink socket;
* **the actor**: before the loop runs, the start-up (heartbeat, streams, origin, preflight
  parameters) and the take-off (arming, the climb, the hand-over) are sequential scripts
  that poll the autopilot's state on the clock. The one thread running such a script is the
  *actor* (:meth:`LockstepResponder.actor`); it sleeps through :class:`ActorClock`, which
  marks it parked until its wake-up time and, when it wakes, waits until the autopilot's
  MAVLink of that tick has been read (the SITL's ``SYSTEM_TIME`` marker, counted by the
  port) before the script looks at it. While the actor is awake the tick is not answered;
  when it parks again it answers. So every command of the script leaves at a tick fixed by
  the ticks before it, and the SITL reads it right after that tick on any machine.
* **a command being taken** (the planner's): the server pokes the responder once a move
  has started or the take-off actor has begun, so the answer that releases the world
  already says ``awaiting_seq`` -1.

``awaiting_seq`` (who the world waits for, see :mod:`rhtl.lockstep`) comes from the
server: 0 before the first command, the command whose move has arrived while the vehicle
flies and waits, -1 otherwise.

The forwarder sends a pose's ODOMETRY from the pose's zenoh callback, so a pose "handled"
(:meth:`rhtl.pose_stream.PoseStream.add_handled_listener`) is on the socket: before the
step is applied, so before the answer.
"""

from __future__ import annotations

import contextlib
import logging
import threading
import time
from collections.abc import Callable, Iterator
from typing import Any

import zenoh

from onboard.flight_interface import FlightInterface
from rhtl import keys
from rhtl.clock import ExtrapolatingFollowerClock
from rhtl.lockstep import LockstepAck, StepTick, never_s
from rhtl.messages import MocapPose, decode_sample
from rhtl.pose_stream import PoseStream
from rhtl.publisher_lock import PublisherLock, put_with_source

log = logging.getLogger(__name__)

MARKER_WAIT_WALL_S = 2.0  # the autopilot's marker of a tick, at most this late (then go on)


class LockstepResponder:
    """Answers the SITL's ticks. :meth:`attach` gives it the flight interface (its loop then
    answers through ``fi.on_schedule``) and the server's ``awaiting`` function; until then
    only the actor (the start-up) can hold a tick."""

    def __init__(
        self,
        session: zenoh.Session,
        vehicle: str = keys.DEFAULT_VEHICLE,
        stall_wall_s: float = 10.0,
    ) -> None:
        # the clock this process runs on: moved by the steps, never extrapolated
        self.sim_clock = ExtrapolatingFollowerClock(stall_wall_s=stall_wall_s)
        self._pending: StepTick | None = None  # a step whose pose has not been handled yet
        self._pose_seq_done = -1
        self._poses: PoseStream | None = None
        self._fi: FlightInterface | None = None
        self._awaiting: Callable[[], int] = lambda: -1
        self._on_resent: Callable[[], None] = lambda: None
        self._lock = threading.RLock()
        self._tick_s: float | None = None
        self._last: LockstepAck | None = None
        self._actor_busy = False  # a script under way (its thread may not have claimed it yet)
        self._actor_parked_until: float | None = None  # the actor sleeps until this tick
        self._actor_thread: int | None = None
        self.marker_s: Callable[[], float | None] = lambda: None
        self.acks_sent = 0
        self.marker_waits_timed_out = 0
        self._closed = False
        self._pub = session.declare_publisher(
            keys.lockstep_ack(vehicle),
            congestion_control=zenoh.CongestionControl.BLOCK,
            express=True,
        )
        self._step_source = PublisherLock(keys.lockstep_step(vehicle))
        self._sub: Any = session.declare_subscriber(keys.lockstep_step(vehicle), self._on_step)

    # ------------------------------------------------------------------ wiring
    def attach(
        self,
        fi: FlightInterface,
        awaiting: Callable[[], int] | None = None,
        on_resent: Callable[[], None] | None = None,
    ) -> None:
        """``on_resent``: called (outside this responder's lock) when the SITL sends a step
        again because it is still waiting: the server republishes its state then, since
        a planner that subscribed after the world stopped would otherwise never hear it
        (the state goes out at 10 Hz of a clock that no longer moves)."""
        with self._lock:
            self._fi = fi
            if on_resent is not None:
                self._on_resent = on_resent
            fi.lockstep = True
            fi.on_schedule = self.poke
            if awaiting is not None:
                self._awaiting = awaiting
            self._answer()

    def clock(self) -> ActorClock:
        """The clock of this process: the steps, and the actor's sleeps park it."""
        return ActorClock(self.sim_clock, self)

    def watch_poses(self, poses: PoseStream) -> None:
        """From now on a step is applied once the pose it names is handled by ``poses``."""
        with self._lock:
            self._poses = poses
        poses.add_handled_listener(self._on_pose_handled)

    # ------------------------------------------------------------------ the actor
    @contextlib.contextmanager
    def acting(self) -> Iterator[None]:
        """The calling thread runs the script announced by :meth:`actor_pending` (see the
        module): claimed on entry, done on exit, whatever it raised."""
        self.actor_claim()
        try:
            yield
        finally:
            self.actor_done()

    def actor_pending(self) -> None:
        """A script is about to start on another thread (a command was taken): hold the
        tick until that thread claims it and parks. One script at a time."""
        with self._lock:
            self._actor_busy = True
            self._actor_parked_until = None

    def actor_claim(self) -> None:
        with self._lock:
            self._actor_thread = threading.get_ident()
            self._actor_parked_until = None

    def actor_done(self) -> None:
        """The script has ended (or handed over to the setpoint loop); idempotent."""
        with self._lock:
            self._actor_busy = False
            self._actor_thread = None
            self._actor_parked_until = None
            self._answer()

    def _parking(self, until_s: float) -> bool:
        """Called by :class:`ActorClock` before a sleep: True if the caller is the actor."""
        with self._lock:
            if self._actor_thread != threading.get_ident() or not self._actor_busy:
                return False
            self._actor_parked_until = until_s
            self._answer()
            return True

    def _woken(self) -> None:
        with self._lock:
            if self._actor_thread == threading.get_ident():
                self._actor_parked_until = None

    def wait_marker(self, t_s: float) -> None:
        """Until the autopilot's MAVLink of tick ``t_s`` has been read (its marker)."""
        want_ms = round(t_s * 1000.0)
        deadline = time.monotonic() + MARKER_WAIT_WALL_S
        while True:
            m = self.marker_s()
            if m is None or round(m * 1000.0) >= want_ms:
                return
            if time.monotonic() > deadline:
                self.marker_waits_timed_out += 1
                if self.marker_waits_timed_out in (1, 10, 100):
                    log.warning("lockstep: no MAVLink marker of t=%.3f s (a lost packet?)", t_s)
                return
            time.sleep(0.0002)

    # ------------------------------------------------------------------ steps
    def _on_step(self, sample: Any) -> None:
        if not self._step_source.admit(sample):
            return
        step = decode_sample(sample, StepTick.from_bytes, "step tick", log)
        if step is None:
            return
        with self._lock:
            if self._pending is None or step.t_s >= self._pending.t_s:
                self._pending = step
            resent = self._apply_pending()
        if resent:
            self._on_resent()

    def _on_pose_handled(self, pose: MocapPose) -> None:
        with self._lock:
            self._pose_seq_done = max(self._pose_seq_done, pose.seq)
            resent = self._apply_pending()
        if resent:
            self._on_resent()

    def _apply_pending(self) -> bool:
        """Apply the pending step if its pose is in; True if it was a step sent again."""
        step = self._pending
        if step is None:
            return False
        if self._poses is not None and step.pose_seq > self._pose_seq_done:
            return False  # its pose is still on its way (another callback thread)
        self._pending = None
        if not self.sim_clock.update(step.t_s, 0.0):
            return False  # refused as a jump: never answered, so the world cannot skip ahead
        if self._tick_s is None or step.t_s > self._tick_s:
            self._tick_s = step.t_s
            self._answer()
            return False
        if step.t_s == self._tick_s:
            # the SITL re-sent its step while waiting (a lost answer?): answer again
            self._answer(resend=True)
            return True
        return False

    # ------------------------------------------------------------------ answers

    def poke(self) -> None:
        """Something owed may have been done (a setpoint sent, a command taken)."""
        with self._lock:
            self._answer()

    def _answer(self, resend: bool = False) -> None:
        tick = self._tick_s
        if tick is None:
            return
        if self._actor_busy and (
            self._actor_parked_until is None or self._actor_parked_until <= tick
        ):
            return  # the actor is awake, or due at this tick
        fi = self._fi
        due = None if fi is None else fi.setpoint_due_s
        if due is not None and due <= tick:
            return  # the setpoint due at this tick is not on the wire yet
        ack = LockstepAck(done_t_s=tick, next_due_s=tick, awaiting_seq=self._awaiting())
        if (ack == self._last and not resend) or self._closed:
            return  # closed: a step arriving during close must not answer (undeclared key)
        self._last = ack
        put_with_source(self._pub, ack.to_bytes(), self.acks_sent)
        self.acks_sent += 1

    def close(self) -> None:
        """Leave: a last answer says nothing more is due, so the world no longer waits."""
        with self._lock:
            self._closed = True
            if self._fi is not None:
                self._fi.on_schedule = None
            if self._tick_s is not None:
                with contextlib.suppress(Exception):  # the session may be closing
                    put_with_source(
                        self._pub, LockstepAck(self._tick_s, never_s()).to_bytes(), self.acks_sent
                    )
        self._sub.undeclare()
        self._pub.undeclare()


class ActorClock:
    """A clock whose sleeps, taken by the responder's actor thread, park the actor (the
    tick is answered) and, on waking, wait for the autopilot's marker of the tick woken at.
    Every other thread sleeps as on the clock inside."""

    def __init__(self, inner: ExtrapolatingFollowerClock, responder: LockstepResponder) -> None:
        self.inner = inner
        self.responder = responder

    def now_s(self) -> float:
        return self.inner.now_s()

    def sleep_until(self, t_s: float) -> None:
        if not self.responder._parking(t_s):
            self.inner.sleep_until(t_s)
            return
        try:
            self.inner.sleep_until(t_s)
        finally:
            self.responder._woken()
        self.responder.wait_marker(self.inner.now_s())

    def sleep(self, dt_s: float) -> None:
        self.sleep_until(self.inner.now_s() + dt_s)

    def __getattr__(self, name: str) -> Any:  # close(), wait_started(), ... of the inner clock
        return getattr(self.inner, name)
