"""The planner's side of the process boundary: :class:`OnboardClient` is a :class:`rhtl.flight.Flight`
that drives ``rhtl onboard`` over zenoh (:mod:`rhtl.onboard_messages`).

Design decisions:

* Every verb is a :class:`~rhtl.onboard_messages.FlightCommand` with the next sequence
  number, resent every ``resend_s`` of mission time until the onboard state acknowledges it
  (``acked_seq``); ``take_off`` and ``fly_to`` then wait for the
  :class:`~rhtl.onboard_messages.Arrival` with that number.
* A heartbeat thread publishes a :class:`~rhtl.onboard_messages.PlannerHeartbeat` every
  ``heartbeat_s`` of mission time, so the vehicle knows the planner is alive while it
  thinks or hovers.
* **A lost onboard process**: no state for ``lost_after_s`` of mission time (or
  ``lost_after_wall_s`` of wall time, for a clock that stopped with it), or the child
  process gone (``check_alive`` raises): every waiting verb raises
  :class:`rhtl.flight.OnboardLost`, which the runner reports as ``failed``. The vehicle's
  own planner timeout then lands it.
* An ``aborted`` reason in the state (a failsafe landed the vehicle) raises
  :class:`rhtl.flight.FlightAborted`, as the in-process flight interface does.
"""

from __future__ import annotations

import contextlib
import logging
import threading
import time
import uuid
from collections.abc import Callable
from typing import Any

from rhtl import keys
from rhtl.clock import Clock, ClockClosed, ClockStalled
from rhtl.flight import CellReached, FlightAborted, OnboardLost
from rhtl.grid import Cell
from rhtl.messages import decode_sample
from rhtl.onboard_messages import (
    Arrival,
    CommandKind,
    FlightCommand,
    OnboardState,
    PlannerHeartbeat,
)

log = logging.getLogger(__name__)

ON_GROUND = ("disarmed", "landed")


class OnboardClient:
    def __init__(
        self,
        session: Any,
        clock: Clock,
        *,
        vehicle: str = keys.DEFAULT_VEHICLE,
        planner_id: str | None = None,
        check_alive: Callable[[], None] | None = None,
        lost_after_s: float = 3.0,
        lost_after_wall_s: float = 10.0,
        resend_s: float = 0.2,
        heartbeat_s: float = 0.25,
        move_timeout_s: float = 60.0,
        take_off_timeout_s: float = 120.0,
    ) -> None:
        self.session = session
        self.clock = clock
        self.planner_id = planner_id or f"planner-{uuid.uuid4().hex[:12]}"
        self.check_alive = check_alive
        self.lost_after_s = lost_after_s
        self.lost_after_wall_s = lost_after_wall_s
        self.resend_s = resend_s
        self.heartbeat_s = heartbeat_s
        self.move_timeout_s = move_timeout_s
        self.take_off_timeout_s = take_off_timeout_s
        self.seq = 0
        self.state: OnboardState | None = None
        self.stats: dict[str, Any] = {}
        self._cond = threading.Condition()
        self._heard_s = 0.0
        self._heard_wall_s = 0.0
        self._arrivals: dict[int, Arrival] = {}
        self._pending: FlightCommand | None = None
        self._sent_s = 0.0
        self._took_off = False
        self._lost: str | None = None
        self._local_abort: str | None = None  # abort(): this side gave up the flight
        self._stop = threading.Event()
        self.beat_errors = 0  # errors the heartbeat thread survived
        # called with a command's seq once the onboard state acknowledges it (--lockstep:
        # ground_station.lockstep_planner), on the zenoh callback thread
        self.on_command_acked: Callable[[int], None] | None = None
        self._pub_cmd = session.declare_publisher(keys.planner_decision(vehicle))
        self._pub_hb = session.declare_publisher(keys.planner_heartbeat(vehicle))
        self._subs = [
            session.declare_subscriber(keys.onboard_state(vehicle), self._on_state),
            session.declare_subscriber(keys.onboard_arrival(vehicle), self._on_arrival),
        ]
        self._thread = threading.Thread(target=self._beat, name="planner-heartbeat", daemon=True)
        self._thread.start()

    # ------------------------------------------------------------------ input
    def _on_state(self, sample: Any) -> None:
        st = decode_sample(sample, OnboardState.from_bytes, "onboard state", log)
        if st is None:
            return
        if st.planner_id not in (None, self.planner_id):
            log.warning("the onboard process serves planner %s, not us", st.planner_id)
        with self._cond:
            self.state = st
            if st.stats is not None:
                self.stats = st.stats
            with contextlib.suppress(ClockClosed, ClockStalled):
                self._heard_s = self.clock.now_s()
            self._heard_wall_s = time.monotonic()
            acked = None
            if self._pending is not None and st.acked_seq >= self._pending.seq:
                acked, self._pending = self._pending.seq, None
            self._cond.notify_all()
        if acked is not None and self.on_command_acked is not None:
            self.on_command_acked(acked)

    def _on_arrival(self, sample: Any) -> None:
        a = decode_sample(sample, Arrival.from_bytes, "arrival", log)
        if a is None:
            return
        with self._cond:
            self._arrivals[a.seq] = a
            self._cond.notify_all()

    # ------------------------------------------------------------------ output
    def _beat(self) -> None:
        """Resends the pending command and beats; a clock that stops ends it (the flight is
        then lost, and said so); any other error is logged and counted and the beat goes on
        (a thread that died of a send error once stopped the heartbeat unnoticed, and the
        onboard process landed 8 s later on planner silence)."""
        while not self._stop.is_set():
            try:
                with self._cond:
                    pending, seq = self._pending, self.seq
                    due = pending is not None and self.clock.now_s() - self._sent_s >= self.resend_s
                if due:
                    assert pending is not None
                    self._put(pending)
                self._pub_hb.put(
                    PlannerHeartbeat(self.planner_id, seq, time.monotonic()).to_bytes()
                )
                self.clock.sleep(min(self.heartbeat_s, self.resend_s))
            except (ClockClosed, ClockStalled) as exc:
                log.warning("planner heartbeat stopped: %s", exc)
                with self._cond:
                    self._lost = self._lost or f"the mission clock stopped ({exc})"
                    self._cond.notify_all()
                return
            except Exception as exc:  # never a silent death
                self.beat_errors += 1
                if self.beat_errors in (1, 10, 100) or self.beat_errors % 1000 == 0:
                    log.warning("planner heartbeat error %d: %s: %s", self.beat_errors,
                                type(exc).__name__, exc)  # fmt: skip
                self._stop.wait(0.05)

    def _put(self, cmd: FlightCommand) -> None:
        with self._cond:
            self._sent_s = self.clock.now_s()
        self._pub_cmd.put(cmd.to_bytes())

    def _send(
        self, kind: CommandKind, next_cell: Cell | None = None, target: Cell | None = None
    ) -> int:
        with self._cond:
            self.seq += 1
            cmd = FlightCommand(
                self.planner_id, self.seq, kind, next_cell, target, time.monotonic()
            )
            self._pending = cmd
        self._put(cmd)
        return cmd.seq

    # ------------------------------------------------------------------ waiting
    def abort(self, kind: str, reason: str) -> None:
        """Land now because something on this side failed (a child process exited, ...):
        the land command goes out at once and every waiting verb raises
        :class:`FlightAborted` with ``reason``; :meth:`land` then waits for the ground."""
        log.error("aborting the flight (%s): %s", kind, reason)
        with self._cond:
            self._local_abort = reason
            self._cond.notify_all()
        if self._took_off:
            self._send("land")

    def _check(self, seq: int) -> None:
        """Raise if the onboard process is lost or the flight was aborted (caller holds the
        condition)."""
        if self._lost is not None:
            raise OnboardLost(self._lost)
        if self._local_abort is not None:
            raise FlightAborted(self._local_abort)
        now, wall = self.clock.now_s(), time.monotonic()
        if self.state is not None:
            if (
                now - self._heard_s > self.lost_after_s
                or wall - self._heard_wall_s > self.lost_after_wall_s
            ):
                self._lost = (
                    f"onboard process lost: no state on {keys.onboard_state()} for "
                    f"{max(now - self._heard_s, 0):.1f} s"
                )
                raise OnboardLost(self._lost)
            if self.state.aborted is not None:
                raise FlightAborted(self.state.aborted)
        if self.check_alive is not None:
            try:
                self.check_alive()
            except Exception as exc:  # the supervisor's ChildError: the process is gone
                self._lost = f"onboard process lost: {exc}"
                raise OnboardLost(self._lost) from None

    def wait_ready(self, timeout_wall_s: float) -> OnboardState:
        """The first onboard state, within ``timeout_wall_s``; else :class:`OnboardLost`."""
        deadline = time.monotonic() + timeout_wall_s
        with self._cond:
            while self.state is None:
                self._check(0)
                if time.monotonic() > deadline:
                    raise OnboardLost(
                        f"no onboard state on {keys.onboard_state()} within {timeout_wall_s:.0f} s"
                        " (is `rhtl onboard` running and connected to this zenoh peer?)"
                    )
                self._cond.wait(0.1)
            with contextlib.suppress(ClockClosed, ClockStalled):
                self._heard_s = self.clock.now_s()  # the clock may have started since
            return self.state

    def _wait_arrival(self, seq: int, timeout_s: float, what: str) -> CellReached:
        deadline = self.clock.now_s() + timeout_s
        with self._cond:
            while True:
                a = self._arrivals.pop(seq, None)
                if a is not None:
                    return CellReached(a.cell, a.t_s)
                self._check(seq)
                if self.clock.now_s() > deadline:
                    raise FlightAborted(f"{what}: no arrival within {timeout_s:.0f} s")
                self._cond.wait(0.05)

    # ------------------------------------------------------------------ the Flight verbs
    def take_off(self) -> CellReached:
        seq = self._send("take_off")
        self._took_off = True
        return self._wait_arrival(seq, self.take_off_timeout_s, "take-off")

    def fly_to(self, cell: Cell, target: Cell | None = None) -> CellReached:
        c = (int(cell[0]), int(cell[1]))
        seq = self._send("move", c, target)
        return self._wait_arrival(seq, self.move_timeout_s, f"cell {list(c)}")

    def hold(self, duration_s: float) -> None:
        """The vehicle holds its cell between moves on its own; wait, watching it."""
        end = self.clock.now_s() + duration_s
        with self._cond:
            while self.clock.now_s() < end:
                self._check(self.seq)
                self._cond.wait(min(0.05, max(0.0, end - self.clock.now_s())))

    def land(self, timeout_s: float = 60.0) -> None:
        """Land and wait for the vehicle on the ground; idempotent. Raises
        :class:`OnboardLost` if the onboard process does not answer."""
        if not self._took_off:
            return
        with self._cond:
            landed = self.state is not None and self.state.state in ON_GROUND
            if landed and self.state is not None and self.state.stats is not None:
                return
        self._send("land")
        deadline = self.clock.now_s() + timeout_s
        wall_deadline = time.monotonic() + timeout_s * 2
        with self._cond:
            while True:
                st = self.state
                on_ground = st is not None and st.state in ON_GROUND and st.acked_seq >= self.seq
                if on_ground and st is not None and st.stats is not None:
                    self.stats = st.stats
                    return
                with contextlib.suppress(FlightAborted):  # an aborted flight lands all the same
                    self._check(self.seq)
                if self.clock.now_s() > deadline or time.monotonic() > wall_deadline:
                    raise OnboardLost(f"the vehicle did not report landed within {timeout_s:.0f} s")
                self._cond.wait(0.1)

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2.0)
        for sub in self._subs:
            with contextlib.suppress(Exception):
                sub.undeclare()


def start_onboard_child(
    sup: Any, argv: list[str], timeout_s: float, name: str = "onboard"
) -> Callable[[], None]:
    """Start ``rhtl onboard ARGV`` under the supervisor (:class:`rhtl.processes.ProcessSupervisor`),
    wait for its ready line, and return the ``check_alive`` for :class:`OnboardClient`: it
    raises :class:`rhtl.processes.ChildError` once the child has exited."""
    from rhtl.processes import rhtl_argv

    child = sup.start(name, rhtl_argv("onboard", *argv))
    child.wait_for_json_event("ready", timeout_s=timeout_s)
    return child_alive_check(child)


def child_alive_check(child: Any) -> Callable[[], None]:
    """The ``check_alive`` for :class:`OnboardClient` of an ``rhtl onboard`` child
    (:class:`rhtl.processes.ChildProcess`): it raises :class:`rhtl.processes.ChildError`
    once the child has exited."""
    from rhtl.processes import ChildError

    def check_alive() -> None:
        status = child.poll()
        if status is not None:
            raise ChildError(f"{child.name} exited with status {status}" + child.stderr_suffix())

    return check_alive
