"""The injected clock: every timeout and control loop takes its time from one of these.

* :class:`WallClock` follows ``time.monotonic`` (real flights, one process).
* :class:`EpochClock` follows ``time.time`` (UTC seconds): the shared time base of the
  processes that stamp sensor data on a real flight (mocap bridge, camera publisher), on one
  machine or several synchronised by NTP/PTP.
* :class:`FollowerClock` follows the SITL's simulated clock as published on zenoh
  (:func:`rhtl.keys.sim_clock`), so every process runs at the simulator's speed; it
  advances on ticks only and wakes every waiter at each one.
* :class:`ExtrapolatingFollowerClock` follows the same ticks but extrapolates between
  them with the wall clock (at most ``max_lead_s`` ahead of the last tick) and wakes
  nobody on a tick: the clock for processes with several timed threads (the flight
  interface), which would otherwise spend their time handing the GIL around at every tick.
  :func:`rhtl.clock_source.follow_sim_clock` subscribes one to the SITL.
* :class:`ManualClock` is moved by hand (tests) or jumps to every deadline at once
  (``auto_advance=True``) so loops under test never sleep.

``sleep_until`` returns once ``now_s() >= t_s``. A :class:`FollowerClock` whose source
stops ticking raises :class:`ClockStalled` after a wall-time grace period instead of
blocking forever, and any clock raises :class:`ClockClosed` once closed.
"""

from __future__ import annotations

import logging
import threading
import time
from typing import Protocol

from rhtl.errors import RhtlError

log = logging.getLogger(__name__)


class ClockClosed(RhtlError, RuntimeError):
    """The clock was closed while someone waited on it."""


class ClockStalled(RhtlError, TimeoutError):
    """The followed clock source stopped ticking."""


class Clock(Protocol):
    def now_s(self) -> float: ...

    def sleep_until(self, t_s: float) -> None: ...

    def sleep(self, dt_s: float) -> None: ...


class WallClock:
    """Monotonic wall time in seconds since construction."""

    MAX_WAIT_S = float("inf")  # longest single wait inside sleep_until

    def __init__(self) -> None:
        self._t0 = time.monotonic()
        self._closed = threading.Event()

    def now_s(self) -> float:
        return time.monotonic() - self._t0

    def sleep_until(self, t_s: float) -> None:
        while True:
            if self._closed.is_set():
                raise ClockClosed(f"{type(self).__name__} closed")
            dt = t_s - self.now_s()
            if dt <= 0:
                return
            self._closed.wait(min(dt, self.MAX_WAIT_S))

    def sleep(self, dt_s: float) -> None:
        self.sleep_until(self.now_s() + dt_s)

    def close(self) -> None:
        self._closed.set()


class EpochClock(WallClock):
    """UTC epoch seconds (``time.time``). Sleeps wait in chunks of at most 0.5 s, so a step
    of the system clock (NTP) delays a wake-up by at most that much."""

    MAX_WAIT_S = 0.5

    def now_s(self) -> float:
        return time.time()


MAX_TICK_JUMP_S = 5.0


def tick_refused(last_t_s: float | None, t_s: float, max_jump_s: float = MAX_TICK_JUMP_S) -> str:
    """Why a remote clock tick must not move a follower ("" if it may): a time that goes
    backwards, or forward by more than ``max_jump_s`` of simulated time since the last
    accepted tick (a SITL publishes a tick every physics step; zenoh's ingress downsampling
    leaves one at least every 1/CLOCK_MAX_WALL_HZ wall seconds, far below the bound at any
    real-time factor rhtl runs at). The first tick is bounded by the decoder only."""
    if last_t_s is None:
        return ""
    if t_s < last_t_s:
        return f"clock tick {t_s:.3f} s goes back from {last_t_s:.3f} s"
    if t_s - last_t_s > max_jump_s:
        return f"clock tick {t_s:.3f} s jumps {t_s - last_t_s:.3f} s ahead (bound {max_jump_s} s)"
    return ""


class _ConditionClock:
    def __init__(self, t0_s: float = 0.0) -> None:
        self._t = t0_s
        self._cond = threading.Condition()
        self._closed = False

    def now_s(self) -> float:
        with self._cond:
            return self._t

    def _set(self, t_s: float) -> None:
        with self._cond:
            if t_s > self._t:
                self._t = t_s
                self._cond.notify_all()

    def sleep_until(self, t_s: float) -> None:
        raise NotImplementedError

    def sleep(self, dt_s: float) -> None:
        self.sleep_until(self.now_s() + dt_s)

    def close(self) -> None:
        with self._cond:
            self._closed = True
            self._cond.notify_all()


class ManualClock(_ConditionClock):
    """A clock moved by :meth:`advance`/:meth:`set`. With ``auto_advance`` a
    ``sleep_until`` jumps the clock to its deadline (single-threaded tests)."""

    def __init__(self, t0_s: float = 0.0, auto_advance: bool = False) -> None:
        super().__init__(t0_s)
        self.auto_advance = auto_advance

    def advance(self, dt_s: float) -> None:
        self._set(self.now_s() + dt_s)

    def set(self, t_s: float) -> None:
        self._set(t_s)

    def sleep_until(self, t_s: float) -> None:
        with self._cond:
            if self.auto_advance and t_s > self._t:
                self._t = t_s
                self._cond.notify_all()
            while self._t < t_s:
                if self._closed:
                    raise ClockClosed("manual clock closed")
                self._cond.wait()


class FollowerClock(_ConditionClock):
    """Follows ticks of a remote clock; feed it with :meth:`update` (e.g. from a zenoh
    subscriber callback). Waiting raises :class:`ClockStalled` when no tick arrives for
    ``stall_wall_s`` seconds of wall time."""

    def __init__(self, stall_wall_s: float = 5.0) -> None:
        super().__init__(0.0)
        self.stall_wall_s = stall_wall_s
        self.speed = 1.0
        self._started = threading.Event()
        self._last_tick_wall = time.monotonic()
        self.ticks_refused = 0

    def update(self, t_s: float, speed: float = 1.0) -> bool:
        """Take a tick; False (counted, logged) if it was refused as a jump."""
        why = tick_refused(self._t if self._started.is_set() else None, t_s)
        if why and t_s != self._t:
            self.ticks_refused += 1
            if self.ticks_refused in (1, 10, 100) or self.ticks_refused % 1000 == 0:
                log.warning("%s: refused (%d so far)", why, self.ticks_refused)
            return False
        self.speed = speed
        self._last_tick_wall = time.monotonic()
        self._started.set()
        self._set(t_s)
        return True

    def wait_started(self, timeout_wall_s: float) -> bool:
        """Wait (wall time) for the first tick; True if it came."""
        return self._started.wait(timeout_wall_s)

    def sleep_until(self, t_s: float) -> None:
        with self._cond:
            while self._t < t_s:
                if self._closed:
                    raise ClockClosed("follower clock closed")
                self._cond.wait(0.25)
                if self._t < t_s and time.monotonic() - self._last_tick_wall > self.stall_wall_s:
                    raise ClockStalled(f"no clock tick for {self.stall_wall_s:.1f} s of wall time")


# ----------------------------------------------------------------------------- extrapolating follower
# A follower of the SITL's clock that does not wake every waiter on every tick.
#
# :class:`rhtl.clock.FollowerClock` advances only on ticks and wakes every sleeping thread
# at each one. In ``rhtl run`` at ``--speed 5`` the SITL publishes 1250 ticks a wall second and
# half a dozen threads sleep on the clock (setpoint loop, heartbeat, mocap forwarding, the
# mission loop), so the process spends its time handing the GIL from one woken thread to the
# next, and the threads that matter (setpoints, mocap) are served late: failsafes trip.
#
# Design decisions:
#
# * Between ticks the clock **extrapolates** with the wall clock and the real-time factor the
#   ticks carry, but never more than ``max_lead_s`` of simulated time past the last tick (so a
#   stalled simulator freezes the clock within a physics step or so, and time never runs
#   ahead of the world by more than that). ``now_s`` never goes backwards.
# * A sleeper waits on the wall clock for the time its deadline is expected to take, then
#   re-checks; ticks do not notify anyone. Ticks can therefore be downsampled (zenoh does it on
#   ingress) without making sleeps coarse.
# * Same interface and failure modes as :class:`~rhtl.clock.FollowerClock`: ``update``,
#   ``wait_started``, :class:`~rhtl.clock.ClockStalled` after ``stall_wall_s`` without a tick,
#   :class:`~rhtl.clock.ClockClosed` once closed. A tick with speed 0 (``--speed max``) cannot
#   be extrapolated: the clock then advances on ticks only, with short polling waits.


class ExtrapolatingFollowerClock:
    """Follows remote clock ticks, extrapolating between them (see the notes above)."""

    def __init__(
        self, stall_wall_s: float = 5.0, max_lead_s: float = 0.02, poll_wall_s: float = 0.002
    ) -> None:
        self.stall_wall_s = stall_wall_s
        self.max_lead_s = max_lead_s
        self.poll_wall_s = poll_wall_s
        self.speed = 1.0
        self._lock = threading.Lock()
        self._tick_t = 0.0
        self._tick_wall = time.monotonic()
        self._returned = 0.0
        self._started = threading.Event()
        self._closed = threading.Event()
        self.ticks_refused = 0

    def update(self, t_s: float, speed: float = 1.0) -> bool:
        """Take a tick; False (counted, logged) if it was refused as a jump."""
        with self._lock:
            why = tick_refused(self._tick_t if self._started.is_set() else None, t_s)
            if why and t_s != self._tick_t:
                self.ticks_refused += 1
                if self.ticks_refused in (1, 10, 100) or self.ticks_refused % 1000 == 0:
                    log.warning("%s: refused (%d so far)", why, self.ticks_refused)
                return False
            if t_s >= self._tick_t:
                self._tick_t = t_s
                self._tick_wall = time.monotonic()
                self.speed = speed
        self._started.set()
        return True

    def wait_started(self, timeout_wall_s: float) -> bool:
        return self._started.wait(timeout_wall_s)

    def now_s(self) -> float:
        with self._lock:
            t = self._tick_t
            if self.speed > 0:
                lead = (time.monotonic() - self._tick_wall) * self.speed
                t += min(max(lead, 0.0), self.max_lead_s)
            if t > self._returned:
                self._returned = t
            return self._returned

    def sleep_until(self, t_s: float) -> None:
        while True:
            if self._closed.is_set():
                raise ClockClosed("follower clock closed")
            now = self.now_s()
            if now >= t_s:
                return
            with self._lock:
                speed, since_tick = self.speed, time.monotonic() - self._tick_wall
            if since_tick > self.stall_wall_s:
                raise ClockStalled(f"no clock tick for {self.stall_wall_s:.1f} s of wall time")
            capped = speed <= 0 or since_tick * speed >= self.max_lead_s
            # at the extrapolation limit only a tick moves the clock: poll, do not spin
            wait = self.poll_wall_s if capped else (t_s - now) / speed
            self._closed.wait(min(max(wait, 0.0002), 0.25))

    def sleep(self, dt_s: float) -> None:
        self.sleep_until(self.now_s() + dt_s)

    def close(self) -> None:
        self._closed.set()
