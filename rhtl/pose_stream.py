"""The one motion-capture pose source: :class:`PoseStream`.

Fed from a zenoh subscriber (:meth:`PoseStream.subscribe` or :meth:`PoseStream.on_sample`) or
directly (:meth:`PoseStream.on_pose`), it keeps the latest :class:`rhtl.messages.MocapPose`
with the clock and wall times it arrived (:meth:`PoseStream.latest_sample`: staleness and the
mocap→setpoint latency), calls listeners on each pose (the event-driven forwarder and
setpoints), and, with ``keep`` > 0, the track (the runner's summary and figure).

``restamp_clock``: on a real flight a motion-capture bridge stamps poses with its own
process's clock, whose origin is not ours; the stream then re-stamps every pose with the
mission clock at arrival, so staleness (``now - t_s``) and the recording share one time base.

Used by the flight interface (``rhtl onboard``, :class:`onboard.mocap_forwarder.MocapSubscriber`
is this stream subscribed), ``rhtl preflight`` and the ground station's runner and recorder.
"""

from __future__ import annotations

import logging
import threading
import time
from collections import deque
from collections.abc import Callable
from typing import Any

from rhtl import keys
from rhtl.clock import Clock, ClockClosed, ClockStalled
from rhtl.messages import MocapPose, decode_sample
from rhtl.publisher_lock import PublisherLock

log = logging.getLogger(__name__)


class PoseStream:
    def __init__(
        self, clock: Clock | None = None, *, keep: int = 0, restamp_clock: Clock | None = None
    ) -> None:
        self.clock = clock
        self.restamp_clock = restamp_clock
        self.track: deque[MocapPose] = deque(maxlen=keep if keep > 0 else 1)
        self.count = 0
        self._keep = keep > 0
        self._cond = threading.Condition()
        self._latest: MocapPose | None = None
        self._wall_s = 0.0
        self._clock_s: float | None = None
        self._listeners: list[Callable[[MocapPose], None]] = []
        # after every listener has had a pose (--lockstep: onboard.lockstep_responder waits
        # until the pose a step names has been forwarded)
        self._handled_listeners: list[Callable[[MocapPose], None]] = []
        self._sub: Any = None
        # one publisher per stream (issue 14): others refused, the first of them reported
        self.publisher = PublisherLock("the motion-capture pose key")

    def subscribe(self, session: Any, vehicle: str = keys.DEFAULT_VEHICLE) -> PoseStream:
        """Feed this stream from :func:`rhtl.keys.mocap_pose` on ``session``."""
        self._sub = session.declare_subscriber(keys.mocap_pose(vehicle), self.on_sample)
        return self

    def add_listener(self, fn: Callable[[MocapPose], None]) -> None:
        self._listeners.append(fn)

    def add_handled_listener(self, fn: Callable[[MocapPose], None]) -> None:
        """``fn(pose)`` once every :meth:`add_listener` listener has handled ``pose``."""
        self._handled_listeners.append(fn)

    def on_sample(self, sample: Any) -> None:
        """A pose from zenoh: decoded, and admitted only from the publisher locked on to
        (:class:`rhtl.publisher_lock.PublisherLock`)."""
        pose = decode_sample(sample, MocapPose.from_bytes, "mocap pose", log)
        if pose is not None and self.publisher.admit(sample):
            self.on_pose(pose)

    def on_pose(self, pose: MocapPose) -> None:
        if self.restamp_clock is not None:
            pose = MocapPose(
                self.restamp_clock.now_s(), pose.pos_enu_m, pose.quat_enu_flu_wxyz, pose.seq
            )
        clock_s: float | None = None
        if self.clock is not None:
            try:
                clock_s = self.clock.now_s()
            except (ClockClosed, ClockStalled):
                clock_s = None
        with self._cond:
            self._latest = pose
            if self._keep:
                self.track.append(pose)
            self._wall_s = time.monotonic()
            self._clock_s = clock_s
            self.count += 1
            self._cond.notify_all()
        for fn in self._listeners:
            fn(pose)
        for fn in self._handled_listeners:
            fn(pose)

    def latest(self) -> MocapPose | None:
        with self._cond:
            return self._latest

    def latest_sample(self) -> tuple[MocapPose | None, float | None, float]:
        """The latest pose, the clock time (None without a clock) and the
        ``time.monotonic()`` at which it arrived.

        Staleness is measured from the arrival clock time: if this process is starved of
        CPU its view of the clock stalls with its poses, so only a real gap in the motion
        capture (ticks arriving, poses not) counts as stale."""
        with self._cond:
            return self._latest, self._clock_s, self._wall_s

    def wait_first(self, timeout_wall_s: float) -> MocapPose | None:
        with self._cond:
            self._cond.wait_for(lambda: self._latest is not None, timeout_wall_s)
            return self._latest

    def close(self) -> None:
        if self._sub is not None:
            self._sub.undeclare()
            self._sub = None
