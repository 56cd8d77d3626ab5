"""The flight interface as a service: planner commands in over zenoh, state and arrivals out.

:class:`OnboardServer` wraps one :class:`onboard.flight_interface.FlightInterface` (which owns
the MAVLink backend, the vector fields, the safety monitor and the motion-capture forwarder)
and speaks :mod:`rhtl.onboard_messages` with the planner (:class:`rhtl.onboard_client.OnboardClient`).

Design decisions:

* **Commands.** :class:`~rhtl.onboard_messages.FlightCommand` on
  :func:`rhtl.keys.planner_decision`. The first planner heard owns the vehicle; commands
  from another planner id are refused (logged, counted). A sequence number at or below the
  last one taken is a resend or stale and is ignored, so the planner can resend until the
  state acknowledges (``acked_seq``). ``take_off`` and ``move`` run one at a time on the
  worker thread, whose end publishes an :class:`~rhtl.onboard_messages.Arrival`; ``land``
  pre-empts whatever runs.
* **State** at 10 Hz of the mission clock on :func:`rhtl.keys.onboard_state`, with the
  flight statistics once a second and on every state after landing: it is the onboard
  process's heartbeat.
* **A lost planner.** No command and no :class:`~rhtl.onboard_messages.PlannerHeartbeat`
  for ``hold_after_s`` (2 s, as :attr:`onboard.safety.SafetyLimits.planner_silent_s`) while
  airborne: the move under way is given up and the vehicle holds the cell it is in
  (:meth:`FlightInterface.hold_current_cell`). For ``planner_timeout_s`` (8 s): it lands.
  Both in mission-clock seconds, like every other failsafe limit.
* **One flight per process.** Once the vehicle is on the ground after a take-off was
  commanded (:attr:`OnboardServer.flight_over`) ``rhtl onboard`` keeps publishing its final
  state for a moment, then exits 0; a companion computer restarts it for the next flight
  (a fresh flight interface, a fresh planner owner).
* **Threads whose death is noticed.** The worker and the state thread catch everything at
  their top: an unexpected error is logged, becomes the abort reason, and lands.
"""

from __future__ import annotations

import contextlib
import logging
import queue
import threading
import time
from dataclasses import dataclass
from typing import Any, Protocol

from onboard.flight_interface import FlightInterface
from onboard.safety import AIRBORNE, State
from rhtl import keys
from rhtl.clock import Clock, ClockClosed, ClockStalled
from rhtl.flight import FlightAborted
from rhtl.messages import decode_sample
from rhtl.onboard_messages import Arrival, FlightCommand, OnboardState, PlannerHeartbeat

log = logging.getLogger(__name__)

STATE_HZ = 10.0
HOLD_AFTER_S = 2.0
PLANNER_TIMEOUT_S = 8.0


class LockstepHooks(Protocol):
    """What the server tells ``--lockstep`` (:class:`onboard.lockstep_responder.LockstepResponder`)."""

    def actor_pending(self) -> None: ...

    def actor_claim(self) -> None: ...

    def actor_done(self) -> None: ...

    def acting(self) -> contextlib.AbstractContextManager[None]: ...

    def poke(self) -> None: ...


@dataclass(frozen=True)
class _Started:
    """A move started from the command callback (or the error that refused it)."""

    cmd: FlightCommand
    error: Exception | None


class OnboardServer:
    def __init__(
        self,
        fi: FlightInterface,
        session: Any,
        clock: Clock,
        *,
        vehicle: str = keys.DEFAULT_VEHICLE,
        planner_timeout_s: float = PLANNER_TIMEOUT_S,
        hold_after_s: float = HOLD_AFTER_S,
        preflight: Any = None,
        lockstep: LockstepHooks | None = None,
    ) -> None:
        if not 0 < hold_after_s < planner_timeout_s:
            raise ValueError(
                f"planner hold after {hold_after_s} s and timeout {planner_timeout_s} s: "
                "expected 0 < hold < timeout"
            )
        self.fi = fi
        self.clock = clock
        self.session = session
        self.planner_timeout_s = planner_timeout_s
        self.hold_after_s = hold_after_s
        self.preflight = preflight
        self.lockstep = lockstep
        if lockstep is not None:  # the take-off script ends where the setpoint loop takes over
            fi.on_handover = lockstep.actor_done
        self.planner_id: str | None = None
        self.acked_seq = 0
        self.done_seq = 0
        self.refused = 0
        self.aborted: str | None = None
        self._lock = threading.Lock()
        self._heard_s: float | None = None  # clock time of the planner's last word
        self._held = False
        self._queue: queue.Queue[FlightCommand | _Started | None] = queue.Queue()
        self._idle = threading.Event()  # the worker waits for a command
        self._idle.set()
        self._stop = threading.Event()
        self._landing: threading.Thread | None = None
        self._pub_state = session.declare_publisher(keys.onboard_state(vehicle))
        self._pub_arrival = session.declare_publisher(keys.onboard_arrival(vehicle))
        self._subs = [
            session.declare_subscriber(keys.planner_decision(vehicle), self._on_command),
            session.declare_subscriber(keys.planner_heartbeat(vehicle), self._on_heartbeat),
        ]
        self._threads = [
            threading.Thread(target=self._guard(self._work), name="onboard-worker", daemon=True),
            threading.Thread(target=self._guard(self._publish), name="onboard-state", daemon=True),
        ]

    def start(self) -> OnboardServer:
        for t in self._threads:
            t.start()
        return self

    # ------------------------------------------------------------------ input
    def _owner_ok(self, planner_id: str) -> bool:
        with self._lock:
            if self.planner_id is None:
                self.planner_id = planner_id
                log.info("planner %s owns this vehicle", planner_id)
            if planner_id != self.planner_id:
                self.refused += 1
                log.warning(
                    "refused a command of planner %s (owner %s)", planner_id, self.planner_id
                )
                return False
            return True

    def _on_heartbeat(self, sample: Any) -> None:
        hb = decode_sample(sample, PlannerHeartbeat.from_bytes, "planner heartbeat", log)
        if hb is None:
            return
        with self._lock:
            if hb.planner_id == self.planner_id:
                self._heard()

    def _heard(self) -> None:
        with contextlib.suppress(ClockClosed, ClockStalled):
            self._heard_s = self.clock.now_s()
            self._held = False

    def _on_command(self, sample: Any) -> None:
        cmd = decode_sample(sample, FlightCommand.from_bytes, "flight command", log)
        if cmd is None or not self._owner_ok(cmd.planner_id):
            return
        with self._lock:
            self._heard()
            if cmd.seq <= self.acked_seq:
                return  # a resend (or stale): already taken
            self.acked_seq = cmd.seq
        if cmd.kind == "take_off" and self.lockstep is not None:
            self.lockstep.actor_pending()  # the world waits for the take-off script
        if cmd.kind == "land":
            self._land(f"planner command {cmd.seq}")
        elif cmd.kind == "move" and self._idle.is_set() and self.aborted is None:
            # the first setpoint from this thread, one hand-over sooner; the worker waits
            self._idle.clear()
            self._queue.put(self._started(cmd))
        else:
            self._queue.put(cmd)
        if self.lockstep is not None:
            self.lockstep.poke()  # its answer already says the command is taken
        self._publish_state()  # acknowledge at once

    # ------------------------------------------------------------------ work
    def _guard(self, fn: Any) -> Any:
        def run() -> None:
            try:
                fn()
            except (ClockClosed, ClockStalled) as exc:
                self._fail(f"clock stopped: {exc}")
            except Exception as exc:  # a dying thread must land the vehicle, not vanish
                log.exception("%s died", threading.current_thread().name)
                self._fail(f"{threading.current_thread().name}: {type(exc).__name__}: {exc}")

        return run

    def _fail(self, reason: str) -> None:
        if self.aborted is None:
            self.aborted = reason
        self._land(reason)

    def _started(self, cmd: FlightCommand) -> _Started:
        """Start ``cmd``'s move here; the worker then only waits for the arrival."""
        assert cmd.next_cell is not None
        try:
            self.fi.start_move(
                cmd.next_cell, cmd.target_cell, command_mono_s=cmd.sent_mono_s, seq=cmd.seq
            )
            return _Started(cmd, None)
        except (FlightAborted, ValueError) as exc:
            return _Started(cmd, exc)

    def _work(self) -> None:
        while not self._stop.is_set():
            self._idle.set()
            item = self._queue.get()
            self._idle.clear()
            if item is None or self._stop.is_set():
                return
            cmd = item.cmd if isinstance(item, _Started) else item
            if self.aborted is not None:
                continue
            try:
                if isinstance(item, _Started):
                    if item.error is not None:
                        raise item.error
                    reached = self.fi.wait_arrival()
                elif cmd.kind == "take_off":
                    reached = self._take_off(cmd.seq)
                else:
                    assert cmd.next_cell is not None
                    reached = self.fi.fly_to(
                        cmd.next_cell, command_mono_s=cmd.sent_mono_s, seq=cmd.seq
                    )
            except FlightAborted as exc:
                self.aborted = exc.reason
                self._publish_state()
                continue
            except ValueError as exc:  # a command the vehicle cannot fly: the safe action
                self._fail(f"command {cmd.seq} refused: {exc}")
                continue
            self.done_seq = cmd.seq
            self._pub_arrival.put(Arrival(cmd.seq, reached.cell, reached.t_s).to_bytes())
            self._publish_state()

    def _script(self) -> contextlib.AbstractContextManager[None]:
        """Around the take-off and the landing: ``--lockstep`` waits for them as its actor."""
        return contextlib.nullcontext() if self.lockstep is None else self.lockstep.acting()

    def _take_off(self, seq: int) -> Any:
        with self._script():
            return self.fi.take_off(self.preflight, seq=seq)

    def awaiting_seq(self) -> int:
        """``--lockstep``: the vehicle waits for a planner command newer than this one (0:
        the take-off; the command whose move has arrived); -1: for none."""
        if self.aborted is not None or self._landing is not None:
            return -1
        if self.acked_seq == 0:
            return 0
        return self.fi.awaiting_seq

    def _land(self, reason: str) -> None:
        with self._lock:
            if self._landing is not None:
                return
            log.warning("landing: %s", reason)
            if self.lockstep is not None:
                self.lockstep.actor_pending()  # the landing script, like the take-off's
            self._landing = threading.Thread(
                target=self._land_script, name="onboard-land", daemon=True
            )
            self._landing.start()

    def _land_script(self) -> None:
        with self._script():
            self.fi.land()

    # ------------------------------------------------------------------ state and watchdog
    def _publish(self) -> None:
        period = 1.0 / STATE_HZ
        n = 0
        while not self._stop.is_set():
            self._watch_planner()
            self._publish_state(with_stats=n % int(STATE_HZ) == 0)
            n += 1
            self.clock.sleep(period)

    def _watch_planner(self) -> None:
        if self.fi.state not in AIRBORNE or self._heard_s is None or self._landing is not None:
            return
        silent = self.clock.now_s() - self._heard_s
        if silent >= self.planner_timeout_s:
            self._fail(f"planner silent for {silent:.1f} s (timeout {self.planner_timeout_s:g} s)")
        elif silent >= self.hold_after_s and not self._held:
            self._held = True
            self.fi.hold_current_cell(f"planner silent for {silent:.1f} s")

    @property
    def flight_over(self) -> bool:
        """A take-off was commanded and the vehicle is on the ground again (landed, or
        refused before it left): this process has served its one flight."""
        return (
            self.acked_seq > 0
            and self.fi.state in (State.LANDED, State.DISARMED)
            and (self._landing is not None or self.aborted is not None)
        )

    def state(self, with_stats: bool = False) -> OnboardState:
        st = self.fi.state
        landed = st in (State.LANDED, State.DISARMED, State.EMERGENCY) and self.acked_seq > 0
        return OnboardState(
            t_s=self.clock.now_s(),
            state=st.value,
            cell=self.fi.cell,
            acked_seq=self.acked_seq,
            done_seq=self.done_seq,
            planner_id=self.planner_id,
            aborted=self.aborted,
            stats=self.fi.stats.to_json_dict() if with_stats or landed else None,
        )

    def republish_state(self) -> None:
        """The state again, now (``--lockstep``: the SITL is waiting and the clock that
        paces :meth:`_publish` has stopped)."""
        if not self._stop.is_set():
            self._publish_state()

    def _publish_state(self, with_stats: bool = False) -> None:
        with contextlib.suppress(ClockClosed, ClockStalled):
            self._pub_state.put(self.state(with_stats).to_bytes())

    # ------------------------------------------------------------------ shutdown
    def close(self, land_timeout_wall_s: float = 60.0) -> None:
        """Land if airborne (waiting up to ``land_timeout_wall_s``), then stop; idempotent."""
        if self._stop.is_set():
            return
        if self.fi.state in AIRBORNE or self.fi.state == State.EMERGENCY:
            self._land("onboard process stopping")
        if self._landing is not None:
            self._landing.join(land_timeout_wall_s)
        self._publish_state(with_stats=True)
        self._stop.set()
        self._queue.put(None)
        for sub in self._subs:
            with contextlib.suppress(Exception):
                sub.undeclare()
        deadline = time.monotonic() + 2.0
        for t in self._threads:
            if t.is_alive():
                t.join(max(0.0, deadline - time.monotonic()))
