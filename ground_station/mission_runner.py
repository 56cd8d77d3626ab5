"""The online loop of ``rhtl run``: sense, decide, fly, one cell at a time (Alg. 3 online).

Design decisions:

* The runner is given its parts — the controller, the flight interface, the pose stream
  (motion capture, :class:`rhtl.pose_stream.PoseStream`), the observation buffer (vision) and the clock — and owns none of the
  plumbing, so tests drive it with fakes and ``rhtl run`` with the real processes.
* At every cell: the cell is the one motion capture puts the vehicle in once the flight
  interface reports arrival; the planner senses the **latest vision observation exposed at or
  after the arrival** (never one taken on the way in), restricted to the sensing window
  (cells the camera did not label are ``unknown``, which the planner treats as avoid).
  Static-request colours seen by the camera are not dynamic requests: they are reported to
  the planner as ``free`` (their cells are known from the mission).
* Each decision is recorded with the exact inputs it came from (arrival time, the pose and
  observation used, the sensed window), so :mod:`ground_station.cli_replay` can rebuild the
  same inputs from the recorded mocap and vision messages and re-run the planner.
* **Served requests** are the planner's call: a service request is served by being on its
  cell, and the controller itself takes it out of the window before forming φ_l, whether
  the camera still shows its colour (a slow projector) or not (the SITL clears it on entry;
  see :mod:`ground_station.planner.served_requests`). The runner passes the camera's window
  on unchanged and records ``Decision.serviced`` and ``Decision.deferred`` (service requests
  in sight that the decision left out, with the reason) as the planner reports them.
* An ``aborted`` decision taken with ``unknown`` cells in the window is retried on fresh
  observations for ``retry_unknown_s`` (the planner treats unknown as avoid, so a blurred
  frame can wall the vehicle in); each retry is a recorded decision like any other.
* A decision to stay in place hovers (the flight interface holds the cell) until a fresher
  observation arrives, then decides again. ``aborted``/``stuck`` or the end of the mission
  time lands the vehicle.
* :func:`sensed_window` and :func:`select_observation` are pure and shared with replay.
* **Lockstep** (``lockstep``, a :class:`LockstepAnswers`; ``rhtl run --sitl --lockstep``,
  protocol in :mod:`rhtl.lockstep`): nothing the loop does may depend on how fast this
  process runs. So the loop reads observations one by one in order and decides on the
  *first* one fitting (not the latest), answering every one it passes over; its times are
  those of the observations and arrivals, never its clock's reading (the SITL holds the
  world at the frame of a decision, so the two are equal, but a loaded process may read
  its clock a tick late); a hover waits ``hover_s`` of observation time instead of a clock
  sleep; and the mission time starts at the first whole second of simulated time at least
  ``LOCKSTEP_SETTLE_S`` after the take-off's arrival. The take-off itself (arming, climb,
  hand-over: MAVLink round trips) is not on the lockstep schedule, so it ends a few
  simulated ms apart on two machines; starting the mission on a whole second puts the
  camera, floor and setpoint schedules (whole-Hz rates, counted in steps) in the same phase
  there in every run.
"""

from __future__ import annotations

import contextlib
import dataclasses
import logging
import math
import threading
import time
from collections import deque
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, field
from typing import Any, Protocol

from ground_station.planner.controller import Decision
from ground_station.run_summary import Deferral, Served, Visit
from rhtl.clock import Clock
from rhtl.flight import Flight, FlightAborted, FlightError, OnboardLost
from rhtl.grid import Cell
from rhtl.messages import MessageError, MocapPose, Observation
from rhtl.mission import Mission
from rhtl.pose_stream import PoseStream

log = logging.getLogger(__name__)

LOCKSTEP_SETTLE_S = 0.5  # lockstep: hover at least this long after the take-off, then start


# ----------------------------------------------------------------------------- pure parts


def sensed_window(mission: Mission, cell: Cell, obs: Observation | None) -> dict[Cell, str]:
    """What the planner senses at ``cell`` from one observation: every window cell mapped to
    ``free``, a dynamic request, or ``unknown`` (not in the observation, or a label that is
    no request of this mission)."""
    labels = {c.cell: c.label for c in obs.cells} if obs is not None else {}
    dynamic = set(mission.dynamic_requests)
    static = set(mission.static_requests)
    out: dict[Cell, str] = {}
    for c in mission.grid.window(cell, mission.vehicle.sensing):
        lab = labels.get(c, "unknown")
        if lab in static:
            lab = "free"
        elif lab != "free" and lab not in dynamic:
            lab = "unknown"
        out[c] = lab
    return out


def observation_fits(obs: Observation, after_t_s: float, cell: Cell) -> bool:
    """An observation the planner may use at ``cell``: exposed at or after the arrival, taken
    from that cell, with cells in it (the vision process publishes empty observations, with
    no vehicle cell, for frames it could not place, e.g. without a motion-capture pose)."""
    return obs.t_s >= after_t_s and obs.vehicle_cell == cell and bool(obs.cells)


def select_observation(
    observations: Iterable[Observation], after_t_s: float, cell: Cell
) -> Observation | None:
    """The latest fitting observation (see :func:`observation_fits`)."""
    best: Observation | None = None
    for o in observations:
        if observation_fits(o, after_t_s, cell) and (best is None or o.t_s >= best.t_s):
            best = o
    return best


def sensed_to_json(sensed: Mapping[Cell, str]) -> list[list[Any]]:
    return [[c[0], c[1], lab] for c, lab in sorted(sensed.items())]


def decision_to_json(d: Decision) -> dict[str, Any]:
    """The comparable part of a controller decision (what replay must reproduce)."""
    return {
        "cell": [int(d.cell[0]), int(d.cell[1])],
        "next_cell": [int(d.next_cell[0]), int(d.next_cell[1])],
        "target_cell": [int(d.target_cell[0]), int(d.target_cell[1])],
        "d_star": float(d.d_star),
        "status": d.status,
        "reason": d.reason,
        "serviced": list(d.serviced),
        "deferred": [x.to_json() for x in d.deferred],
        "local_plan": [[int(c[0]), int(c[1])] for c in d.local_plan],
    }


# ----------------------------------------------------------------------------- parts


class Controller(Protocol):
    def decide(self, cell: Cell, sensed: Mapping[Cell, str]) -> Decision: ...


class LockstepAnswers(Protocol):
    """The planner's side of ``--lockstep`` (:class:`ground_station.lockstep_planner.PlannerLockstep`)."""

    def frame_handled(self, frame_seq: int) -> None: ...

    def finish(self) -> None: ...


class ObservationBuffer:
    """The recent vision observations; feed with :meth:`on_observation`.

    ``restamp_clock``: on a real flight the camera stamps frames (and so the vision process
    its observations) on the vehicle's clock; the buffer then re-stamps each observation with
    the mission clock at arrival, so "sensed after arriving at the cell" compares times of
    one clock (conservative by the frame-to-observation latency)."""

    def __init__(self, keep: int = 64, restamp_clock: Clock | None = None) -> None:
        self._items: deque[Observation] = deque(maxlen=keep)
        self._cond = threading.Condition()
        self.count = 0
        self.restamp_clock = restamp_clock
        self._listeners: list[Callable[[Observation], None]] = []

    def add_listener(self, fn: Callable[[Observation], None]) -> None:
        self._listeners.append(fn)

    def on_observation(self, obs: Observation) -> None:
        if self.restamp_clock is not None:
            obs = dataclasses.replace(obs, t_s=self.restamp_clock.now_s())
        with self._cond:
            self._items.append(obs)
            self.count += 1
            self._cond.notify_all()
        for fn in self._listeners:
            fn(obs)

    def on_sample(self, sample: Any) -> None:
        try:
            self.on_observation(Observation.from_bytes(sample.payload.to_bytes()))
        except MessageError as exc:
            log.debug("bad observation: %s", exc)

    def wait_fitting(
        self,
        after_t_s: float,
        cell: Cell,
        clock: Clock,
        timeout_s: float,
        stall_wall_s: float = 10.0,
    ) -> Observation | None:
        """The latest observation fitting ``(after_t_s, cell)``, waiting up to ``timeout_s`` of
        mission time (and never more than ``stall_wall_s`` of wall time) for one."""
        deadline = clock.now_s() + timeout_s
        wall_deadline = time.monotonic() + stall_wall_s
        with self._cond:
            while True:
                obs = select_observation(self._items, after_t_s, cell)
                if obs is not None:
                    return obs
                if clock.now_s() >= deadline or time.monotonic() >= wall_deadline:
                    return None
                self._cond.wait(0.05)

    def wait_next(
        self, cursor: int, clock: Clock, timeout_s: float, stall_wall_s: float = 10.0
    ) -> tuple[Observation, int] | None:
        """The observation received after the first ``cursor`` ones, and the cursor past it
        (in the order received: the vision process's order), waiting up to ``timeout_s`` of
        mission time and ``stall_wall_s`` of wall time. One that has left the buffer is
        skipped (counted from the oldest kept)."""
        deadline = clock.now_s() + timeout_s
        wall_deadline = time.monotonic() + stall_wall_s
        with self._cond:
            while self.count <= cursor:
                if clock.now_s() >= deadline or time.monotonic() >= wall_deadline:
                    return None
                self._cond.wait(0.05)
            oldest = self.count - len(self._items)
            i = max(cursor, oldest)
            return self._items[i - oldest], i + 1

    def wait_first(self, timeout_wall_s: float) -> bool:
        with self._cond:
            return self._cond.wait_for(lambda: self.count > 0, timeout_wall_s)


# ----------------------------------------------------------------------------- the loop


@dataclass
class RunResult:
    status: str = "ok"  # ok (mission time over), aborted, stuck, failed, interrupted
    reason: str = ""
    end: str = ""  # finer name of an abnormal end (ground_station.run_outcome)
    failsafes: list[dict[str, Any]] = field(default_factory=list)  # this side's (a child died)
    served: list[Served] = field(default_factory=list)
    deferred: list[Deferral] = field(default_factory=list)
    visited: list[Visit] = field(default_factory=list)
    planner_ms: list[float] = field(default_factory=list)  # wall time of each decision
    planner_cpu_ms: list[float] = field(default_factory=list)  # its thread's CPU time
    decisions: list[dict[str, Any]] = field(default_factory=list)
    t_takeoff_s: float | None = None
    t_end_s: float | None = None


class MissionRunner:
    """Flies a mission: take off, decide at every cell, land after ``duration_s``."""

    def __init__(
        self,
        mission: Mission,
        controller: Controller,
        flight: Flight,
        poses: PoseStream,
        observations: ObservationBuffer,
        clock: Clock,
        *,
        duration_s: float,
        observation_timeout_s: float = 5.0,
        hover_s: float = 0.2,
        retry_unknown_s: float = 2.0,
        on_decision: Callable[[dict[str, Any]], None] | None = None,
        progress: Callable[[str], None] | None = None,
        land_guard: Callable[[], Any] | None = None,
        lockstep: LockstepAnswers | None = None,
    ) -> None:
        self.mission = mission
        self.controller = controller
        self.flight = flight
        self.poses = poses
        self.observations = observations
        self.clock = clock
        self.duration_s = duration_s
        self.observation_timeout_s = observation_timeout_s
        self.hover_s = hover_s
        self.retry_unknown_s = retry_unknown_s
        self.on_decision = on_decision
        self.progress = progress
        self.land_guard = land_guard
        self.lockstep = lockstep
        self.result = RunResult()
        self._cursor = 0  # lockstep: observations read so far
        self._mission_t = 0.0  # lockstep: the latest arrival or observation decided on
        self._takeoff_arrival_s = 0.0

    def _mocap_cell(self, fallback: Cell) -> tuple[Cell, MocapPose | None]:
        pose = self.poses.latest()
        if pose is None:
            return fallback, None
        cell = self.mission.grid.cell_at_enu_m(pose.pos_enu_m[0], pose.pos_enu_m[1])
        if cell is None:
            return fallback, pose
        return cell, pose

    def run(self) -> RunResult:
        """Fly until the mission time is over or the planner stops; always tries to land."""
        res = self.result
        try:
            try:
                self._takeoff_arrival_s = self.flight.take_off().t_s
            except FlightError as exc:  # refused arming, take-off, offboard; onboard lost
                res.status, res.reason = "failed", f"take-off: {exc}"
                log.error(res.reason)
                return res
            res.t_takeoff_s = (
                self.clock.now_s() if self.lockstep is None else self._takeoff_arrival_s
            )
            try:
                self._loop()
            except OnboardLost as exc:  # the planner cannot fly what it decides: stop
                res.status, res.reason = "failed", f"flight interface lost: {exc}"
                log.error(res.reason)
            except FlightAborted as exc:  # a failsafe while hovering
                res.status, res.reason = "aborted", f"flight: {exc}"
                log.error(res.reason)
        except KeyboardInterrupt:
            res.status, res.reason = "interrupted", "interrupted by the user"
            raise
        finally:
            # lockstep: the mission time the loop had reached, not when this thread looked
            flown = self.lockstep is not None and res.t_takeoff_s is not None
            res.t_end_s = self._mission_t if flown else self.clock.now_s()
            # lockstep: the world is still held for this loop (at the frame after the last
            # arrival or observation) while the land command goes out, and moves on once the
            # onboard process has taken it (no longer awaiting a command); releasing it first
            # let the landing start a wall-time-dependent tick later (CI: 3140 vs 3141
            # setpoints in two otherwise equal runs)
            try:
                self._land()
            finally:
                if self.lockstep is not None:
                    self.lockstep.finish()  # the world runs on without this loop from here
        return res

    def _land(self) -> None:
        guard = self.land_guard() if self.land_guard is not None else contextlib.nullcontext()
        try:
            with guard:
                self.flight.land()
        except Exception as exc:  # landing is best effort on the way out; report, never mask
            log.error("landing failed: %s", exc)
            if self.result.status == "ok":
                self.result.status, self.result.reason = "failed", f"landing failed: {exc}"

    def _observation(self, after_t_s: float, cell: Cell) -> Observation | None:
        """The observation to decide on at ``cell``: the latest fitting one; under lockstep
        the first fitting one in the order received, every one passed over answered."""
        if self.lockstep is None:
            return self.observations.wait_fitting(
                after_t_s, cell, self.clock, self.observation_timeout_s
            )
        deadline_t_s = after_t_s + self.observation_timeout_s
        while True:
            got = self.observations.wait_next(self._cursor, self.clock, self.observation_timeout_s)
            if got is None:
                return None
            obs, self._cursor = got
            if observation_fits(obs, after_t_s, cell):
                return obs
            self.lockstep.frame_handled(obs.frame_seq)
            if obs.t_s > deadline_t_s:
                return None

    def _loop(self) -> None:
        res = self.result
        assert res.t_takeoff_s is not None
        hold_until = -math.inf  # lockstep: a hover's end, in observation time
        if self.lockstep is None:
            t_end = res.t_takeoff_s + self.duration_s
            arrival_t = self.clock.now_s()
        else:
            arrival_t = self._takeoff_arrival_s
            hold_until = math.ceil(arrival_t + LOCKSTEP_SETTLE_S)
            t_end = hold_until + self.duration_s
        cell, pose = self._mocap_cell(self.mission.vehicle.start)
        res.visited.append(Visit(cell, arrival_t))
        used_obs_t = -1.0
        retry_until: float | None = None
        step = 0
        self._mission_t = arrival_t
        while (self.clock.now_s() if self.lockstep is None else self._mission_t) < t_end:
            after = max(arrival_t, used_obs_t + 1e-9, hold_until)
            obs = self._observation(after, cell)
            if obs is None:
                res.status = "aborted"
                res.reason = f"no vision observation at cell {list(cell)} within {self.observation_timeout_s} s"
                log.error(res.reason)
                return
            used_obs_t = self._mission_t = obs.t_s
            sensed = sensed_window(self.mission, cell, obs)
            t0, c0 = time.perf_counter(), time.thread_time()
            decision = self.controller.decide(cell, sensed)
            plan_ms = (time.perf_counter() - t0) * 1e3
            res.planner_ms.append(plan_ms)
            res.planner_cpu_ms.append((time.thread_time() - c0) * 1e3)
            now = self.clock.now_s() if self.lockstep is None else obs.t_s
            doc = {
                "step": step,
                "t_s": now,
                **decision_to_json(decision),
                "plan_ms": round(plan_ms, 4),
                "arrival_t_s": arrival_t,
                "pose_t_s": None if pose is None else pose.t_s,
                "observation_t_s": obs.t_s,
                "observation_seq": obs.frame_seq,
                "sensed": sensed_to_json(sensed),
            }
            doc["input_cell"] = [cell[0], cell[1]]
            res.decisions.append(doc)
            if self.on_decision is not None:
                self.on_decision(doc)
            res.served.extend(Served(request, cell, now) for request in decision.serviced)
            res.deferred.extend(Deferral(x.request, x.cell, x.why, now) for x in decision.deferred)
            self._report(step, doc, now - res.t_takeoff_s)
            step += 1
            if doc["status"] == "aborted" and "unknown" in sensed.values():
                # the world did not change, only what the camera could tell: look again
                if retry_until is None:
                    retry_until = now + self.retry_unknown_s
                if now < retry_until:
                    log.info(
                        "no feasible plan at %s with unknown cells in view; sensing again", cell
                    )
                    hold_until = self._hover(now, obs)
                    continue
            retry_until = None
            if doc["status"] != "ok":
                res.status, res.reason = doc["status"], doc["reason"]
                log.warning("planner %s at %s: %s", doc["status"], cell, doc["reason"])
                return
            nxt = doc["next_cell"]
            if nxt is None or tuple(nxt) == cell:
                # hover (the flight interface holds the cell); decide again on a fresh observation
                hold_until = self._hover(now, obs)
                continue
            try:
                target = doc["target_cell"]
                reached = self.flight.fly_to(
                    (nxt[0], nxt[1]), target=None if target is None else (target[0], target[1])
                )
            except FlightAborted as exc:  # a failsafe has started a landing
                res.status, res.reason = "aborted", f"flight: {exc}"
                log.error("flight aborted on the way to %s: %s", nxt, exc)
                return
            arrival_t = self._mission_t = reached.t_s
            commanded = (nxt[0], nxt[1])
            cell, pose = self._mocap_cell(commanded)
            if cell != commanded:
                log.warning(
                    "flight reported %s reached but motion capture puts the vehicle in %s",
                    commanded,
                    cell,
                )
            res.visited.append(Visit(cell, arrival_t))

    def _hover(self, now: float, obs: Observation) -> float:
        """Hover ``hover_s`` (the vehicle holds its cell on its own); returns the earliest
        observation time to decide on next. Under lockstep the wait is in observation time:
        the frame decided on is answered and the loop reads on."""
        if self.lockstep is None:
            self.flight.hold(self.hover_s)
            return -math.inf
        self.lockstep.frame_handled(obs.frame_seq)
        return now + self.hover_s

    def _report(self, step: int, doc: dict[str, Any], t_rel_s: float) -> None:
        if self.progress is None:
            return
        served = ",".join(s.request for s in self.result.served[-6:])
        target = doc["target_cell"]
        self.progress(
            f"[{t_rel_s:7.1f} s] step {step:4d} cell {tuple(doc['input_cell'])} -> "
            f"{tuple(doc['next_cell']) if doc['next_cell'] else '-'}  target "
            f"{tuple(target) if target else '-'}  served {len(self.result.served)} ({served})"
            + "".join(f"  deferred {x['request']} at {x['cell']}" for x in doc["deferred"])
            + ("" if doc["status"] == "ok" else f"  {doc['status'].upper()}: {doc['reason']}")
        )
