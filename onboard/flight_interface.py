"""The flight interface: cells in, velocity setpoints out, safety throughout.

``FlightInterface`` is what the mission runner (``rhtl run``) and ``rhtl fly`` drive::

    fi = FlightInterface(backend, grid, altitude_m, clock, pose_source, session=s)
    fi.take_off()               # heartbeat+health, arm, take off, stream, OFFBOARD/GUIDED
    r = fi.fly_to((3, 2))       # -> CellReached(cell, t_s); FlightAborted after a failsafe
    fi.hold(2.0); fi.land()     # land is idempotent
    fi.stats                    # setpoint rate and jitter, failsafes, max excursion

Design decisions:

* After take-off a control thread streams a setpoint every ``1/setpoint_hz`` seconds of
  the injected clock (50 Hz; PX4 drops offboard after 1 s without one, ArduPilot after
  3 s), whether or not a move is under way: between moves it holds the current cell with
  the invariance field, so a silent planner can never starve the autopilot.
* The setpoint is the piecewise multi-affine field of :mod:`onboard.vector_field`
  evaluated at the motion-capture position, plus altitude hold, converted ENU → NED, with
  a fixed yaw (``yaw_enu_rad``, default facing north so the image's top is the grid's +y).
* Each loop asks :class:`onboard.safety.SafetyMonitor` what to do; a failsafe that lands
  does so from the control thread and wakes the caller, whose ``fly_to``/``hold`` raises
  :class:`FlightAborted` with the reason once the landing has been started.
* Motion capture is forwarded to the autopilot by a :class:`MocapForwarder` owned here.
* Every setpoint is published (JSON) on :func:`rhtl.keys.flight_setpoint` and every safety
  transition and failsafe on :func:`rhtl.keys.flight_status`, when a session is given.

A loop that cannot die (issue 13):

* Every exception in a setpoint step is caught and logged, and becomes the safe action: one
  zero-velocity setpoint (hold), then a landing, with a ``loop_died`` failsafe. A clock that
  stops or an autopilot link that fails are handled as before (``emergency``, reported).
* A watchdog thread notices a loop that stops ticking (no step for ``watchdog_s`` of clock
  time *and* of wall time, or a loop thread that ended without being told to) and lands
  (``loop_stalled``). Its own errors are logged and it carries on.
* Link health is the age of the latest valid message of any kind from the locked autopilot
  (heartbeat or LOCAL_POSITION_NED, ...), so 20 % loss with 30 Hz telemetry flies on.
* Latency: the backend's TIMESYNC round trip, halved, against :class:`LatencyLimits`: above
  ``slow_above_s`` the field's speed is scaled by ``slow_above_s / latency`` (never below
  ``min_speed_scale``), which keeps the distance flown on stale information (speed ×
  latency) where it is at ``slow_above_s``; above ``hold_above_s`` the vehicle holds its
  cell, and after ``land_after_s`` of holding it lands. Each is a failsafe entry.
* A disarm in flight (the autopilot's heartbeat says disarmed while we fly) is
  ``disarmed_in_flight``, never "landed".
* Plausibility of motion capture (:mod:`onboard.pose_plausibility`): a pose stream that goes
  back in time or sequence, moves faster than the vehicle can, or disagrees with the
  autopilot's estimate is a ``mocap_fault``: hold, then land.
"""

from __future__ import annotations

import contextlib
import logging
import math
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from onboard.backend import DEFAULT_HEALTH, BackendError, FlightBackend, HealthRequirement
from onboard.cell_motion import DEFAULT_ARRIVAL, ArrivalDetector, ArrivalParams, excursion_m
from onboard.mocap_forwarder import MocapForwarder, PoseSource, VelocityEstimator
from onboard.pose_plausibility import (
    DEFAULT_PLAUSIBILITY,
    PlausibilityLimits,
    PoseFault,
    PosePlausibility,
)
from onboard.safety import (
    AIRBORNE,
    DEFAULT_LIMITS,
    Action,
    SafetyLimits,
    SafetyMonitor,
    State,
    Transition,
)
from onboard.vector_field import DEFAULT_FIELD_PARAMS, CellTransitionField, FieldParams, Rect
from rhtl import keys
from rhtl.clock import Clock, ClockClosed, ClockStalled, FollowerClock
from rhtl.flight import CellReached, FlightAborted
from rhtl.frames import enu_to_ned, ned_to_enu, yaw_enu_to_ned
from rhtl.grid import Cell, Grid
from rhtl.messages import MocapPose, json_bytes

log = logging.getLogger(__name__)

__all__ = ["CellReached", "FlightAborted", "FlightInterface", "FlightStats"]


DISARM_FALL_HEIGHT_M = 0.3  # disarmed above this height: it fell, it did not land


@dataclass(frozen=True)
class LatencyLimits:
    """One-way latency (half the TIMESYNC round trip) at which the vehicle slows down,
    holds, and lands after holding for ``land_after_s``."""

    slow_above_s: float = 0.1
    hold_above_s: float = 0.6
    land_after_s: float = 5.0
    min_speed_scale: float = 0.25


DEFAULT_LATENCY = LatencyLimits()


@dataclass(frozen=True)
class FlightStats:
    setpoints_sent: int
    setpoint_hz: float
    setpoint_period_ms_p50: float
    setpoint_period_ms_p99: float
    setpoint_jitter_ms: float  # standard deviation of the period, clock ms
    mocap_to_setpoint_ms_p50: float | None  # wall ms from pose arrival to the setpoint sent from it
    mocap_to_setpoint_ms_p99: float | None
    setpoint_compute_ms_p99: float | None  # wall ms from reading the pose to the setpoint sent
    decision_to_setpoint_ms_p50: float | None  # wall ms from a command sent to its first setpoint
    decision_to_setpoint_ms_p99: float | None
    max_excursion_m: float
    failsafes: tuple[dict[str, object], ...]
    transitions: tuple[dict[str, object], ...]
    link: dict[str, Any] | None = None  # the MAVLink link's counters (MavlinkPort.link_stats)

    def to_json_dict(self) -> dict[str, object]:
        return {
            "setpoints_sent": self.setpoints_sent,
            "setpoint_hz": round(self.setpoint_hz, 2),
            "setpoint_period_ms_p50": round(self.setpoint_period_ms_p50, 3),
            "setpoint_period_ms_p99": round(self.setpoint_period_ms_p99, 3),
            "setpoint_jitter_ms": round(self.setpoint_jitter_ms, 3),
            "mocap_to_setpoint_ms_p50": _r(self.mocap_to_setpoint_ms_p50),
            "mocap_to_setpoint_ms_p99": _r(self.mocap_to_setpoint_ms_p99),
            "setpoint_compute_ms_p99": _r(self.setpoint_compute_ms_p99),
            "decision_to_setpoint_ms_p50": _r(self.decision_to_setpoint_ms_p50),
            "decision_to_setpoint_ms_p99": _r(self.decision_to_setpoint_ms_p99),
            "max_excursion_m": round(self.max_excursion_m, 4),
            "failsafes": list(self.failsafes),
            "link": self.link,
        }


def _r(x: float | None) -> float | None:
    return None if x is None else round(x, 3)


def _pct(xs: list[float], q: float) -> float | None:
    return float(np.percentile(xs, q)) if xs else None


@dataclass
class _Move:
    current: Cell
    target: Cell
    field: CellTransitionField
    arrival: ArrivalDetector | None
    rects: tuple[Rect, ...]
    started_s: float
    reached: CellReached | None = None
    seq: int = 0  # the planner command this move flies (rhtl onboard); 0: none


@dataclass
class _Record:
    send_t_s: list[float] = field(default_factory=list)
    latency_ms: list[float] = field(default_factory=list)
    compute_ms: list[float] = field(default_factory=list)
    decision_ms: list[float] = field(default_factory=list)
    max_excursion_m: float = 0.0


class FlightInterface:
    def __init__(
        self,
        backend: FlightBackend,
        grid: Grid,
        altitude_m: float,
        clock: Clock,
        pose_source: PoseSource,
        session: Any = None,
        yaw_enu_rad: float = math.pi / 2,
        *,
        vehicle: str = keys.DEFAULT_VEHICLE,
        setpoint_hz: float = 50.0,
        field_params: FieldParams = DEFAULT_FIELD_PARAMS,
        arrival: ArrivalParams = DEFAULT_ARRIVAL,
        limits: SafetyLimits = DEFAULT_LIMITS,
        health: HealthRequirement = DEFAULT_HEALTH,
        forward_mocap: bool = True,
        move_timeout_s: float = 30.0,
        ready_timeout_s: float = 20.0,
        pose_times_on_clock: bool | None = None,
        plausibility: PlausibilityLimits = DEFAULT_PLAUSIBILITY,
        latency: LatencyLimits = DEFAULT_LATENCY,
        watchdog_s: float = 1.0,
        setpoint_on_pose: bool = False,
    ) -> None:
        if not 10.0 <= setpoint_hz <= 100.0:
            raise ValueError(f"setpoint rate {setpoint_hz} Hz: expected 10..100 Hz")
        if altitude_m <= 0:
            raise ValueError(f"altitude {altitude_m} m: expected a positive height")
        self.backend = backend
        self.grid = grid
        self.altitude_m = altitude_m
        self.clock = clock
        self.pose_source = pose_source
        self.session = session
        self.yaw_ned_rad = yaw_enu_to_ned(yaw_enu_rad)
        self.period_s = 1.0 / setpoint_hz
        self.field_params = field_params
        self.arrival_params = arrival
        self.health = health
        self.move_timeout_s = move_timeout_s
        self.ready_timeout_s = ready_timeout_s
        # Pose capture times are on our clock when both follow the SITL's simulated clock;
        # a real bridge stamps poses with its own process's clock, so only arrival counts.
        self.pose_times_on_clock = (
            isinstance(clock, FollowerClock) if pose_times_on_clock is None else pose_times_on_clock
        )
        self.safety = SafetyMonitor(Rect.from_bounds(grid.extent_enu_m()), limits)
        self.safety.add_listener(self._publish_transition)
        self._forwarder = MocapForwarder(backend, pose_source, clock) if forward_mocap else None
        lock = getattr(pose_source, "publisher", None)  # a second publisher on the pose key
        if lock is not None and getattr(lock, "on_second_publisher", 1) is None:
            lock.on_second_publisher = lambda why: self.mocap_fault(f"publisher: {why}")
        self._pub_setpoint = (
            session.declare_publisher(keys.flight_setpoint(vehicle))
            if session is not None
            else None
        )
        self._pub_status = (
            session.declare_publisher(keys.flight_status(vehicle)) if session is not None else None
        )
        self._cond = threading.Condition()
        self._move: _Move | None = None
        self._cell: Cell | None = None
        self._planner_t_s = 0.0
        self._abort: str | None = None
        self._offboard_confirmed = False
        self._stop_loop = threading.Event()
        self._loop_thread: threading.Thread | None = None
        self._landing_thread: threading.Thread | None = None
        self._landed = threading.Event()
        self._velocity = VelocityEstimator()
        self._last_pose_key: tuple[int, float] | None = None
        self._first_seen_s = 0.0
        self._rec = _Record()
        self._land_lock = threading.Lock()
        self._plausibility = PosePlausibility(plausibility)
        self._checked_pose_key: tuple[int, float] | None = None
        self.latency_limits = latency
        self._latency_hold_since: float | None = None
        self._clock_last_s = 0.0  # the last clock reading (clock_now_or_last)
        self.speed_scale = 1.0
        self.watchdog_s = watchdog_s
        self._tick_clock_s = 0.0
        self._tick_wall_s = time.monotonic()
        self._watchdog_thread: threading.Thread | None = None
        # --lockstep (onboard.lockstep_responder): the clock time of the loop's next
        # scheduled setpoint (None: no loop), and who is told after each scheduled step
        self.setpoint_due_s: float | None = None
        self.on_schedule: Callable[[], None] | None = None
        # --lockstep (onboard.lockstep_responder): setpoints due at multiples of the period,
        # and the landing waits on the clock (the world steps only while its script sleeps)
        self.lockstep = False
        self.on_handover: Callable[[], None] | None = None  # take-off: the loop has control
        # --lockstep: a move taken while the loop's setpoint of this tick is still owed
        # leaves that setpoint to the move before it (_slot_move) and sends its own first
        # setpoint right after it (_first_after_slot), so a tick where a decision lands
        # always carries [the slot's setpoint, the move's first], whichever thread ran
        # first (measured: 2 of 6 paper runs had the two in the other order)
        self._slot_served_due_s: float | None = None
        self._slot_move: _Move | None = None
        self._first_after_slot = False
        # one setpoint at a time, from the loop, a new move (decision -> setpoint without
        # waiting for the next tick) or a new pose (setpoint_on_pose)
        self._step_lock = threading.Lock()
        self._last_sent_s: float | None = None
        self.setpoint_on_pose = setpoint_on_pose
        if setpoint_on_pose:
            add_listener = getattr(pose_source, "add_listener", None)
            if add_listener is None:
                raise ValueError("setpoint_on_pose needs a pose source with listeners")
            add_listener(self._on_pose)

    # ------------------------------------------------------------------ helpers
    def _rect(self, cell: Cell) -> Rect:
        return Rect.from_bounds(self.grid.bounds_enu_m(cell))

    def _pose(self) -> MocapPose | None:
        return self.pose_source.latest()

    def _cell_now(self) -> Cell:
        pose = self._pose()
        if pose is None:
            raise FlightAborted("no motion capture pose")
        cell = self.grid.cell_at_enu_m(pose.pos_enu_m[0], pose.pos_enu_m[1])
        if cell is None:
            raise FlightAborted(f"vehicle at {pose.pos_enu_m[:2]} is outside the grid")
        return cell

    def _publish_transition(self, tr: Transition) -> None:
        if self._pub_status is not None:
            self._pub_status.put(json_bytes({"transition": tr.to_json_dict()}))

    def _publish_failsafes(self, before: int) -> None:
        if self._pub_status is None:
            return
        for fs in self.safety.failsafes[before:]:
            self._pub_status.put(json_bytes({"failsafe": fs}))

    def _raise_if_aborted(self) -> None:
        if self._abort is not None:
            raise FlightAborted(self._abort)

    # ------------------------------------------------------------------ take off
    def take_off(self, preflight: Callable[[], None] | None = None, seq: int = 0) -> CellReached:
        """Heartbeat and health, arm, climb, stream setpoints, enter OFFBOARD/GUIDED
        (confirmed from the heartbeat) and settle over the start cell. ``preflight`` runs
        once the autopilot is ready and motion capture is forwarded, before arming; it
        refuses the take-off by raising :class:`FlightAborted` (nothing has moved)."""
        self._raise_if_aborted()
        t = self.clock.now_s
        try:
            self.backend.connect()
            if (
                self._forwarder is not None
            ):  # an estimator that needs external vision is healthy only with it
                self._forwarder.start()
            self.backend.wait_ready(self.health, timeout_s=self.ready_timeout_s)
            if preflight is not None:
                preflight()
            start = self._cell_now()
            self._cell = start
            self.safety.transition(State.ARMING, t(), f"ready over cell {list(start)}")
            self.backend.arm()
            self.safety.transition(
                State.TAKING_OFF, t(), f"armed; taking off to {self.altitude_m:.2f} m"
            )
            self.backend.take_off(self.altitude_m)
        except (BackendError, ClockStalled, FlightAborted) as exc:
            reason = exc.reason if isinstance(exc, FlightAborted) else str(exc)
            self._fail_before_flight(reason)
            raise FlightAborted(reason) from None
        self._set_hold(start, seq)
        self._loop_thread = threading.Thread(
            target=self._loop, name="flight-setpoints", daemon=True
        )
        self._tick_clock_s, self._tick_wall_s = self.clock.now_s(), time.monotonic()
        self.setpoint_due_s = self._tick_clock_s  # the loop's first step is due now
        self._loop_thread.start()
        self._watchdog_thread = threading.Thread(
            target=self._watchdog, name="flight-watchdog", daemon=True
        )
        self._watchdog_thread.start()
        # PX4 refuses OFFBOARD unless setpoints are already streaming
        self._wait_clock(max(0.5, 10 * self.period_s))
        try:
            self.backend.start_offboard()
        except BackendError as exc:
            self._abort_and_land(f"offboard refused: {exc}")
            raise FlightAborted(self._abort or str(exc)) from None
        self._offboard_confirmed = True
        self._planner_t_s = t()
        self.safety.transition(State.FLYING, t(), "offboard control confirmed from the heartbeat")
        if self.on_handover is not None:
            self.on_handover()
        return self._wait_move()

    def _fail_before_flight(self, reason: str) -> None:
        self._abort = reason
        self.safety.record_failsafe(self.clock.now_s(), "setup", reason)
        if self.safety.state in (State.ARMING, State.TAKING_OFF):
            self.safety.transition(State.LANDING, self.clock.now_s(), f"aborted: {reason}")
            try:
                self.backend.land()
                self.safety.transition(State.LANDED, self.clock.now_s(), "landed after abort")
            except BackendError as exc:
                log.error("landing after a failed take-off: %s", exc)
        self._landed.set()
        if self._forwarder is not None:
            self._forwarder.stop()

    def _wait_clock(self, dt_s: float) -> None:
        end = self.clock.now_s() + dt_s
        while self.clock.now_s() < end:
            self._raise_if_aborted()
            self.clock.sleep(min(self.period_s, end - self.clock.now_s()))
        self._raise_if_aborted()

    # ------------------------------------------------------------------ moves
    def _set_hold(self, cell: Cell, seq: int = 0) -> None:
        r = self._rect(cell)
        with self._cond:
            self._move = _Move(
                cell, cell, CellTransitionField(r, r, self.field_params), ArrivalDetector(r, self.arrival_params),
                (r,), self.clock.now_s(), seq=seq,
            )  # fmt: skip

    def fly_to(
        self,
        cell: Sequence[int],
        target: Sequence[int] | None = None,
        command_mono_s: float | None = None,
        seq: int = 0,
    ) -> CellReached:
        """Fly to an adjacent cell (or dwell in the current one) and return on arrival. The
        first setpoint towards it is sent at once, not at the next tick; ``command_mono_s``
        (the ``time.monotonic()`` the command was sent) times that decision → setpoint;
        ``target`` (where the planner is heading) is for the record only; ``seq``: the
        planner command (:attr:`awaiting_seq` names it once the move has arrived)."""
        self.start_move(cell, target, command_mono_s, seq)
        return self.wait_arrival()

    def start_move(
        self,
        cell: Sequence[int],
        target: Sequence[int] | None = None,
        command_mono_s: float | None = None,
        seq: int = 0,
    ) -> None:
        """The first half of :meth:`fly_to`: check the cell, set the move and send its first
        setpoint, without waiting (``rhtl onboard`` calls it from the command's callback)."""
        self._raise_if_aborted()
        if self._cell is None or self._loop_thread is None:
            raise RuntimeError("fly_to before take_off")
        target = (int(cell[0]), int(cell[1]))
        if not self.grid.contains(target):
            raise ValueError(
                f"cell {list(target)} is outside the {self.grid.size[0]}x{self.grid.size[1]} grid"
            )
        cur = self._cell
        if abs(target[0] - cur[0]) + abs(target[1] - cur[1]) > 1:
            raise ValueError(f"cell {list(target)} is not adjacent to the current cell {list(cur)}")
        now = self.clock.now_s()
        self._planner_t_s = now
        if self.safety.state == State.HOLDING:
            self.safety.transition(State.FLYING, now, f"planner target {list(target)}")
        cr, tr = self._rect(cur), self._rect(target)
        move = _Move(
            cur, target, CellTransitionField(cr, tr, self.field_params),
            ArrivalDetector(tr, self.arrival_params), (cr, tr) if cr != tr else (tr,), now,
            seq=seq,
        )  # fmt: skip
        if not self._set_move_after_owed_slot(move, now):
            self._step_now()  # (else the loop sends the slot's setpoint, then this move's)
        if self.on_schedule is not None:  # --lockstep: the answer may say the move is taken
            self.on_schedule()
        if command_mono_s is not None:
            self._rec.decision_ms.append((time.monotonic() - command_mono_s) * 1000.0)

    def _set_move_after_owed_slot(self, move: _Move, now_s: float) -> bool:
        """Make ``move`` the move under way. True (``--lockstep`` only) when the loop's
        setpoint due at this tick has not gone out yet: the loop then sends it for the
        previous move and this move's first setpoint after it; False: send it now."""
        if not self.lockstep:
            with self._cond:
                self._move = move
            return False
        with self._step_lock:
            due = self.setpoint_due_s
            owed = due is not None and due <= now_s and self._slot_served_due_s != due
            with self._cond:
                previous, self._move = self._move, move
            if owed:
                self._slot_move = previous if self._slot_move is None else self._slot_move
                self._first_after_slot = True
            return owed

    @property
    def awaiting_seq(self) -> int:
        """The planner command whose move has arrived while the vehicle flies and no newer
        move has started (it holds the cell and waits for a decision); otherwise (a move
        under way, the take-off, a landing: -1). ``--lockstep`` stops the world on it."""
        with self._cond:
            move = self._move
        if move is None or move.reached is None:
            return -1
        return move.seq if self.safety.state in (State.FLYING, State.HOLDING) else -1

    def wait_arrival(self) -> CellReached:
        """The second half of :meth:`fly_to`: wait for the move under way to arrive."""
        return self._wait_move()

    def hold_current_cell(self, reason: str) -> None:
        """Give up the move under way and hold the cell the vehicle is in (the planner has
        gone silent): a waiting :meth:`fly_to` returns that cell as reached."""
        if self._loop_thread is None or self._abort is not None:
            return
        try:
            here = self._cell_now()
        except FlightAborted:
            return
        r = self._rect(here)
        now = self.clock.now_s()
        with self._cond:
            move = self._move
            if move is None or move.reached is not None:  # between moves: holding already
                self.safety.record_failsafe(now, "planner_silent", f"{reason}; holding")
                return
            log.warning("holding in %s: %s", list(here), reason)
            reached = CellReached(here, now)
            move.reached = reached
            move.target = here
            self._move = _Move(
                here, here, CellTransitionField(r, r, self.field_params), None, (r,), now,
                reached=reached, seq=move.seq,
            )  # fmt: skip
            self._cond.notify_all()
        self.safety.record_failsafe(now, "planner_silent", f"{reason}; holding in {list(here)}")
        self._step_now()

    def _step_now(self) -> None:
        """One setpoint now, outside the loop's schedule (never concurrently with it)."""
        if self._loop_thread is None or self._stop_loop.is_set():
            return
        try:
            with self._step_lock:
                if not self._stop_loop.is_set() and not self._step(scheduled=False):
                    self._stop_loop.set()
        except (ClockClosed, ClockStalled) as exc:
            self._lost("clock_stopped", f"clock stopped: {exc}")
        except BackendError as exc:
            self._lost("link_failed", f"autopilot link failed: {exc}")
        except Exception as exc:  # a move's or a pose's setpoint: the same safe action
            log.exception("setpoint step failed")
            self._loop_failed("loop_died", f"setpoint: {type(exc).__name__}: {exc}")

    def _on_pose(self, _pose: MocapPose) -> None:
        """setpoint_on_pose: a setpoint from each new pose, at most one per 3/4 period; the
        loop's tick then only fills gaps in the motion capture."""
        last = self._last_sent_s
        if last is None or self.clock.now_s() - last >= 0.75 * self.period_s:
            self._step_now()

    def _wait_move(self) -> CellReached:
        with self._cond:
            move = self._move
        assert move is not None
        deadline = self.clock.now_s() + self.move_timeout_s
        while True:
            with self._cond:
                if self._abort is not None:
                    raise FlightAborted(self._abort)
                if move.reached is not None:
                    self._cell = move.target
                    self._planner_t_s = max(
                        move.reached.t_s, self.clock.now_s()
                    )  # the planner's turn
                    return move.reached
                self._cond.wait(0.05)
            if self.clock.now_s() > deadline:
                self._abort_and_land(
                    f"cell {list(move.target)} not reached within {self.move_timeout_s:.0f} s"
                )

    def hold(self, duration_s: float) -> None:
        """Hold the current cell for ``duration_s`` of clock time."""
        self._raise_if_aborted()
        if self._cell is None:
            raise RuntimeError("hold before take_off")
        self._planner_t_s = self.clock.now_s()
        end = self.clock.now_s() + duration_s
        while self.clock.now_s() < end:
            self._raise_if_aborted()
            self.clock.sleep(min(0.1, max(0.0, end - self.clock.now_s())))
            self._planner_t_s = self.clock.now_s()
        self._raise_if_aborted()

    # ------------------------------------------------------------------ control loop
    def _next_slot(self, now_s: float, prev: tuple[float, int] | None) -> tuple[float, int]:
        """When the loop's next setpoint is due, and its slot number. Free-running: one
        period after the last due time (the first: after ``now_s``). ``lockstep``
        (``--lockstep``): slot ``k`` is due at ``k`` periods (less a microsecond, so the
        tick at that multiple counts as reached whatever the rounding of either side), the
        first one after ``now_s``, then every next ``k``: setpoints fall on the same ticks
        however late the loop started."""
        if not self.lockstep:
            return (now_s if prev is None else prev[0]) + self.period_s, 0
        k = math.floor(now_s / self.period_s + 1e-9) + 1 if prev is None else prev[1] + 1
        return k * self.period_s - 1e-6, k

    def _loop(self) -> None:
        slot: tuple[float, int] | None = None
        try:
            while not self._stop_loop.is_set():
                self._tick_clock_s, self._tick_wall_s = self.clock.now_s(), time.monotonic()
                try:
                    with self._step_lock:
                        last = self._last_sent_s
                        fresh = (
                            self.setpoint_on_pose
                            and last is not None
                            and self.clock.now_s() - last < 0.75 * self.period_s
                        )
                        if not fresh and not self._stop_loop.is_set() and not self._slot_step():
                            return
                except (ClockClosed, ClockStalled, BackendError):
                    raise
                except Exception as exc:  # never a silent death: hold, then land
                    log.exception("setpoint step failed")
                    self._loop_failed("loop_died", f"setpoint loop: {type(exc).__name__}: {exc}")
                    return
                now = self.clock.now_s()
                slot = self._next_slot(now, slot)
                if slot[0] < now - 2 * self.period_s:  # fell far behind: restart the grid
                    slot = self._next_slot(now - self.period_s, None)
                next_t = slot[0]
                self._schedule(next_t)
                self.clock.sleep_until(next_t)
        except (ClockClosed, ClockStalled) as exc:
            self._lost("clock_stopped", f"clock stopped: {exc}")
        except BackendError as exc:
            self._lost("link_failed", f"autopilot link failed: {exc}")
        except Exception as exc:  # pacing or bookkeeping between steps
            log.exception("setpoint loop failed")
            self._loop_failed("loop_died", f"setpoint loop: {type(exc).__name__}: {exc}")
        finally:
            self._schedule(None)

    def _slot_step(self) -> bool:
        """The loop's setpoint of this tick (caller holds the step lock), then, if a move
        was taken while it was owed, that move's first setpoint (see
        :meth:`_set_move_after_owed_slot`). False when the loop must end."""
        previous, self._slot_move = self._slot_move, None
        ok = self._step(move=previous)
        self._slot_served_due_s = self.setpoint_due_s
        if ok and self._first_after_slot:
            self._first_after_slot = False
            ok = self._step(scheduled=False)
        return ok

    def _schedule(self, due_s: float | None) -> None:
        """The loop's next setpoint is due at ``due_s`` (None: the loop has stopped)."""
        self.setpoint_due_s = due_s
        if self.on_schedule is not None:
            self.on_schedule()

    def _hold_now(self) -> None:
        """One zero-velocity setpoint: the hold before a landing (best effort)."""
        try:
            self.backend.set_velocity((0.0, 0.0, 0.0), self.yaw_ned_rad)
        except Exception as exc:
            log.error("hold setpoint: %s", exc)

    def _lost(self, kind: str, reason: str) -> None:
        """The clock or the autopilot link is gone: nothing this side sends arrives, so no
        landing is attempted (the autopilot's own offboard-loss failsafe lands the vehicle);
        the end is an ``emergency`` with its failsafe entry, never a silent abort."""
        if self._abort is None:
            self.safety.record_failsafe(self.clock_now_or_last(), kind, reason, dedupe=False)
            with contextlib.suppress(Exception):  # publishing may need what just failed
                self._publish_failsafes(len(self.safety.failsafes) - 1)
        self._abort_and_land(reason, land=False)

    def _loop_failed(self, kind: str, reason: str, detail: str | None = None) -> None:
        if self._abort is not None:
            return
        self.safety.record_failsafe(self.clock_now_or_last(), kind, detail or reason, dedupe=False)
        self._publish_failsafes(len(self.safety.failsafes) - 1)
        self._hold_now()
        self._abort_and_land(reason)

    def _watchdog(self) -> None:
        """Lands when the setpoint loop stops ticking (see the module notes)."""
        while not self._stop_loop.wait(0.1):
            try:
                loop = self._loop_thread
                if loop is not None and not loop.is_alive() and not self._stop_loop.is_set():
                    self._loop_failed("loop_stalled", "the setpoint loop thread ended")
                    return
                late_clock = self.clock.now_s() - self._tick_clock_s
                late_wall = time.monotonic() - self._tick_wall_s
                if late_clock > self.watchdog_s and late_wall > self.watchdog_s:
                    self._loop_failed(
                        "loop_stalled",
                        f"no setpoint for {late_clock:.2f} s of clock time ({late_wall:.2f} s wall)",
                    )
                    return
            except (ClockClosed, ClockStalled):
                return  # the loop reports those itself
            except Exception:  # the watchdog itself must not die silently either
                log.exception("flight watchdog")

    def _check_plausibility(self, t: float, pose: MocapPose | None, telem: Any) -> bool:
        """False (and a mocap_fault landing started) when the pose stream is implausible."""
        if pose is None:
            return True
        key = (pose.seq, pose.t_s)
        if key == self._checked_pose_key:
            return True
        self._checked_pose_key = key
        fault: PoseFault | None = self._plausibility.check_pose(pose)
        if (
            fault is None
            and telem.pos_ned_m is not None
            and self._offboard_confirmed
            and self.safety.state in (State.FLYING, State.HOLDING)
        ):
            fault = self._plausibility.check_estimate(t, pose, ned_to_enu(telem.pos_ned_m))
        if fault is None:
            return True
        self.mocap_fault(f"{fault.kind}: {fault.detail}")
        return False

    def mocap_fault(self, detail: str) -> None:
        """Motion capture can no longer be trusted (implausible, or a second publisher):
        hold, then land, named ``mocap_fault``. Callable from any thread."""
        self.abort("mocap_fault", f"motion capture fault: {detail}", detail)

    def abort(self, kind: str, reason: str, detail: str | None = None) -> None:
        """Land now because something outside the loop failed (a child process died, ...),
        with a failsafe entry ``kind``. Callable from any thread; idempotent. Before take-off
        it only stops the flight from starting."""
        if self.safety.state in (State.DISARMED, State.ARMING) and self._loop_thread is None:
            with self._cond:
                if self._abort is None:
                    self._abort = reason
                    self._cond.notify_all()
            self.safety.record_failsafe(
                self.clock_now_or_last(), kind, detail or reason, dedupe=False
            )
            return
        self._loop_failed(kind, reason, detail)

    def _latency_scale(self, t: float, telem: Any) -> float | None:
        """Speed factor for the measured latency; None when the vehicle must hold."""
        rtt = getattr(telem, "rtt_s", None)
        lim = self.latency_limits
        one_way = None if rtt is None else rtt / 2.0
        if one_way is None or one_way <= lim.slow_above_s:
            self._latency_hold_since = None
            return 1.0
        if one_way > lim.hold_above_s:
            if self._latency_hold_since is None:
                self._latency_hold_since = t
                self.safety.record_failsafe(
                    t, "latency_hold",
                    f"latency {one_way * 1000:.0f} ms > {lim.hold_above_s * 1000:.0f} ms; holding",
                )  # fmt: skip
            return None
        self._latency_hold_since = None
        scale = max(lim.min_speed_scale, lim.slow_above_s / one_way)
        self.safety.record_failsafe(
            t, "latency",
            f"latency {one_way * 1000:.0f} ms > {lim.slow_above_s * 1000:.0f} ms; speed x{scale:.2f}",
        )  # fmt: skip
        return scale

    def _step(self, scheduled: bool = True, move: _Move | None = None) -> bool:
        """One setpoint. False when the loop must end (abort). ``scheduled``: sent on the
        loop's tick (setpoint_on_pose makes every setpoint count as one); ``move``: fly
        this one rather than the move under way (the slot owed before a new move)."""
        t = self.clock.now_s()
        step_wall = time.monotonic()
        pose, pose_clock, pose_wall = self._pose_sample()
        telem = self.backend.telemetry()
        heard = [
            x
            for x in (telem.last_heartbeat_s, getattr(telem, "last_message_s", None))
            if x is not None
        ]
        link_age = None if not heard else max(0.0, t - max(heard))
        mocap_age = self._mocap_age(t, pose, pose_clock)
        if move is None:
            with self._cond:
                move = self._move
        planner_age = (
            t - self._planner_t_s if move is not None and move.reached is not None else None
        )
        n_fs = len(self.safety.failsafes)
        verdict = self.safety.assess(
            t, mocap_age, link_age, planner_age, None if pose is None else pose.pos_enu_m,
            offboard=telem.offboard or not self._offboard_confirmed,
        )  # fmt: skip
        self._publish_failsafes(n_fs)
        if verdict.action == Action.LAND:
            self._abort_and_land(verdict.reason)
            return False
        if verdict.action == Action.REPORT:
            self._abort_and_land(f"link to the autopilot lost: {verdict.reason}", land=False)
            return False
        if self._offboard_confirmed and self.safety.state in AIRBORNE and not telem.armed:
            why = f"the autopilot reports disarmed in flight (mode {telem.mode})"
            self.safety.record_failsafe(t, "disarmed_in_flight", why)
            self._publish_failsafes(n_fs)
            self._abort_and_land(why, land=False)
            return False
        if not self._check_plausibility(t, pose, telem):
            return False
        scale = self._latency_scale(t, telem)
        held = None if self._latency_hold_since is None else t - self._latency_hold_since
        if scale is None and held is not None and held > self.latency_limits.land_after_s:
            self._loop_failed(
                "latency_land", f"latency too high for {self.latency_limits.land_after_s} s"
            )
            return False
        assert move is not None
        if verdict.action == Action.ZERO_VELOCITY or pose is None:
            vel_enu = np.array([0.0, 0.0, 0.0])
            mode = "zero"
        else:
            p = np.asarray(pose.pos_enu_m, dtype=float)
            self._update_velocity(pose)
            vel_enu = move.field.velocity_enu_mps(p, self.altitude_m)
            mode = "hold" if move.current == move.target else "move"
            if scale is None:  # latency above the hold limit: hold the cell we are in
                here = self.grid.cell_at_enu_m(p[0], p[1]) or move.current
                r = self._rect(here)
                vel_enu = CellTransitionField(r, r, self.field_params).velocity_enu_mps(
                    p, self.altitude_m
                )
                mode = "latency_hold"
            elif scale < 1.0:
                vel_enu = vel_enu * scale
                mode = f"{mode}_slow"
            self.speed_scale = 0.0 if scale is None else scale
            if not self.safety.guard_setpoint(p, vel_enu):
                here = self.grid.cell_at_enu_m(p[0], p[1]) or move.current
                r = self._rect(here)
                vel_enu = CellTransitionField(r, r, self.field_params).velocity_enu_mps(
                    p, self.altitude_m
                )
                mode = "geocage_hold"
                self.safety.record_failsafe(
                    t, "geocage", f"setpoint would leave the geocage; holding in {list(here)}"
                )
                self._publish_failsafes(n_fs)
            exc = excursion_m(p, move.rects)
            self._rec.max_excursion_m = max(self._rec.max_excursion_m, exc)
            v = self._velocity.velocity_enu_mps()
            speed = math.inf if v is None else math.hypot(v[0], v[1])
            if (
                move.arrival is not None
                and move.reached is None
                and move is self._move  # not the slot of a move already replaced
                and move.arrival.update(t, p, speed)
            ):
                with self._cond:
                    move.reached = CellReached(move.target, t)
                    self._move = _Move(
                        move.target, move.target, CellTransitionField(move.rects[-1], move.rects[-1], self.field_params),
                        None, (move.rects[-1],), t, reached=move.reached, seq=move.seq,
                    )  # fmt: skip
                    self._cond.notify_all()
        vel_ned = enu_to_ned(vel_enu.tolist())
        self.backend.set_velocity(vel_ned, self.yaw_ned_rad)
        sent_wall = time.monotonic()
        self._last_sent_s = t
        if scheduled or self.setpoint_on_pose:
            self._rec.send_t_s.append(t)
        self._rec.compute_ms.append((sent_wall - step_wall) * 1000.0)
        if pose is not None and pose_wall is not None:
            self._rec.latency_ms.append((sent_wall - pose_wall) * 1000.0)
        if self._pub_setpoint is not None:
            doc = {
                "t_s": round(t, 4), "vel_ned_mps": [round(c, 4) for c in vel_ned], "yaw_ned_rad": round(self.yaw_ned_rad, 4),
                "cell": list(move.current), "target": list(move.target), "mode": mode,
                "mocap_t_s": None if pose is None else round(pose.t_s, 4), "state": self.safety.state.value,
                "speed_scale": round(self.speed_scale, 3),
            }  # fmt: skip
            self._pub_setpoint.put(json_bytes(doc))
        return True

    def _mocap_age(
        self, t: float, pose: MocapPose | None, arrival_clock_s: float | None
    ) -> float | None:
        """Seconds since the latest pose, or None without one. With a shared clock the
        smaller of arrival age and capture age counts: a burst of clock ticks handled before
        a pose callback in this process must not look like a motion-capture gap."""
        if pose is None:
            return None
        ages = [t - arrival_clock_s] if arrival_clock_s is not None else []
        if arrival_clock_s is None or self.pose_times_on_clock:
            ages.append(t - pose.t_s)
        return max(0.0, min(ages))

    def _pose_sample(self) -> tuple[MocapPose | None, float | None, float | None]:
        """(pose, arrival clock time, arrival wall time if this pose is new). For a source
        with only ``latest()`` the arrival is when this loop first saw the pose: poses from
        another process carry that process's clock, which ours need not match."""
        fn = getattr(self.pose_source, "latest_sample", None)
        if fn is None:
            pose, clock_s, wall_s = self._pose(), None, None
        else:
            pose, clock_s, wall_s = fn()
        if pose is None:
            return None, None, None
        key = (pose.seq, pose.t_s)
        fresh = key != self._last_pose_key  # latency counts only the first setpoint from a pose
        self._last_pose_key = key
        if clock_s is None:
            if fresh:
                self._first_seen_s = self.clock.now_s()
            clock_s = self._first_seen_s
        return pose, clock_s, (wall_s if fresh and fn is not None else None)

    def _update_velocity(self, pose: MocapPose) -> None:
        self._velocity.add(pose)

    # ------------------------------------------------------------------ abort and land
    def _abort_and_land(self, reason: str, land: bool = True) -> None:
        with self._cond:
            if self._abort is not None:
                return
            self._abort = reason
            self._cond.notify_all()
        self._stop_loop.set()
        log.error("flight aborted: %s", reason)
        t = self.clock.now_s()
        if not land:
            if self.safety.state != State.EMERGENCY and self.safety.state in (
                State.TAKING_OFF,
                State.FLYING,
                State.HOLDING,
            ):
                self.safety.transition(State.EMERGENCY, t, reason)
            self._landed.set()
            return
        if self.safety.state in (State.TAKING_OFF, State.FLYING, State.HOLDING, State.EMERGENCY):
            self.safety.transition(State.LANDING, t, f"abort: {reason}")
        self._landing_thread = threading.Thread(
            target=self._do_land, name="flight-land", daemon=True
        )
        self._landing_thread.start()

    def _do_land(self) -> None:
        with self._land_lock:
            if self._landed.is_set():
                return
            try:
                self.backend.land()
                telem = self.backend.telemetry()
                h = None if telem.pos_ned_m is None else -telem.pos_ned_m[2]
                if not telem.armed and h is not None and h > DISARM_FALL_HEIGHT_M:
                    self.safety.record_failsafe(
                        self.clock.now_s(), "disarmed_in_flight",
                        f"disarmed at {h:.2f} m during the landing (the vehicle fell)",
                    )  # fmt: skip
                if self.safety.state == State.LANDING:
                    self.safety.transition(State.LANDED, self.clock.now_s(), "on the ground")
                self.backend.disarm()
                if self.safety.state == State.LANDED:
                    self.safety.transition(State.DISARMED, self.clock.now_s(), "disarmed")
            except Exception as exc:  # BackendError, a stopped clock, anything: reported
                log.error("landing: %s", exc)
                self.safety.record_failsafe(
                    self.clock_now_or_last(), "land_failed", f"{type(exc).__name__}: {exc}"
                )
            finally:
                self._landed.set()
                if self._forwarder is not None:
                    self._forwarder.stop()

    def land(self) -> None:
        """Land where we are and disarm; idempotent, also after an abort. After a link loss
        (``emergency``) it tries once more, in case the link has come back."""
        with self._cond:
            if self._abort is None:
                self._abort = "landing on request"
                self._cond.notify_all()
        self._stop_loop.set()
        if self.lockstep:
            # the loop sleeps until a tick that comes only once this script sleeps: make sure
            # no setpoint is being sent (none follows, _stop_loop is set) and wait on the clock
            with self._step_lock:
                pass
            while self._landing_thread is not None and self._landing_thread.is_alive():
                self.clock.sleep(0.02)
        else:
            if self._loop_thread is not None:
                self._loop_thread.join(timeout=5.0)
            if self._landing_thread is not None:
                self._landing_thread.join()
        state = self.safety.state
        if state == State.EMERGENCY and self._fell():
            t = self.clock.now_s()
            self.safety.transition(State.LANDED, t, "down after a disarm in flight (it fell)")
            self.safety.transition(State.DISARMED, t, "disarmed by the autopilot in flight")
            self._landed.set()
            if self._forwarder is not None:
                self._forwarder.stop()
            return
        if state in (State.TAKING_OFF, State.FLYING, State.HOLDING, State.EMERGENCY):
            reason = (
                "landing on request" if state != State.EMERGENCY else "landing after the emergency"
            )
            self.safety.transition(State.LANDING, self.clock.now_s(), reason)
            self._landed.clear()
            self._do_land()
        else:
            self._landed.set()
            if self._forwarder is not None:
                self._forwarder.stop()

    def _fell(self) -> bool:
        """A disarm in flight was recorded and the autopilot still reports disarmed."""
        if not any(f["kind"] == "disarmed_in_flight" for f in self.safety.failsafes):
            return False
        try:
            return not self.backend.telemetry().armed
        except Exception:
            return False

    def clock_now_or_last(self) -> float:
        """The clock's time, or the last time it gave when it no longer can (closed): a
        failsafe's time is published as JSON, where NaN is not a number the planner takes
        (rhtl.messages.json_object refuses it, and with it the whole state message)."""
        try:
            t = self.clock.now_s()
        except Exception:
            return self._clock_last_s
        self._clock_last_s = t
        return t

    # ------------------------------------------------------------------ stats
    @property
    def stats(self) -> FlightStats:
        ts = np.array(self._rec.send_t_s)
        periods_ms = np.diff(ts) * 1000.0 if len(ts) > 1 else np.array([0.0])
        lat = np.array(self._rec.latency_ms) if self._rec.latency_ms else None
        span = float(ts[-1] - ts[0]) if len(ts) > 1 else 0.0
        return FlightStats(
            setpoints_sent=len(ts),
            setpoint_hz=(len(ts) - 1) / span if span > 0 else 0.0,
            setpoint_period_ms_p50=float(np.percentile(periods_ms, 50)),
            setpoint_period_ms_p99=float(np.percentile(periods_ms, 99)),
            setpoint_jitter_ms=float(np.std(periods_ms)),
            mocap_to_setpoint_ms_p50=None if lat is None else float(np.percentile(lat, 50)),
            mocap_to_setpoint_ms_p99=None if lat is None else float(np.percentile(lat, 99)),
            setpoint_compute_ms_p99=_pct(self._rec.compute_ms, 99),
            decision_to_setpoint_ms_p50=_pct(self._rec.decision_ms, 50),
            decision_to_setpoint_ms_p99=_pct(self._rec.decision_ms, 99),
            max_excursion_m=self._rec.max_excursion_m,
            failsafes=tuple(self.safety.failsafes),
            transitions=tuple(t.to_json_dict() for t in self.safety.transitions),
            link=self.link_stats,
        )

    @property
    def link_stats(self) -> dict[str, Any] | None:
        """The MAVLink link's counters (received, ignored, TIMESYNC round trip and loss)."""
        port = getattr(self.backend, "port", None)
        fn = getattr(port, "link_stats", None)
        return None if fn is None else dict(fn())

    @property
    def state(self) -> State:
        return self.safety.state

    @property
    def cell(self) -> Cell | None:
        return self._cell
