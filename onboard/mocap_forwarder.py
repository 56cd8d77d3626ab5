"""Motion capture in from zenoh, velocity estimated, forwarded to the autopilot.

* :class:`MocapSubscriber` is the one pose source (:class:`rhtl.pose_stream.PoseStream`)
  subscribed to :func:`rhtl.keys.mocap_pose` on a session passed in: the latest
  :class:`rhtl.messages.MocapPose` (``latest()``) and the clock and wall times it arrived
  (``latest_sample()``: staleness and latency figures).
* :class:`VelocityEstimator` (pure) fits a straight line to the poses of the last
  ``window_s`` seconds of capture time: a least-squares slope is the velocity, far less
  noisy than a two-point difference and without a filter's phase lag beyond window/2.
* :class:`MocapForwarder` sends at ``rate_hz`` (30–50 Hz, what PX4 EKF2 and ArduPilot
  ExternalNav expect) of capture time. With a source that has listeners (the
  :class:`MocapSubscriber`) it is event-driven: a pose is forwarded from the subscriber's
  callback as it arrives, once ``1/rate_hz`` has passed since the last one sent, so it adds
  no latency and no waiting thread; other sources are polled on the injected clock. Each
  *new* pose is sent once, converted ENU/FLU → NED/FRD with :mod:`rhtl.frames`; the backend
  turns it into the ODOMETRY its autopilot's receiver fuses (:meth:`onboard.dialect.AutopilotDialect.odometry`:
  PX4 LOCAL_NED, ArduPilot LOCAL_FRD, ``estimator_type`` VISION), and skips the first pose,
  which has no velocity yet. A stale pose is not repeated: the autopilot's estimator must
  see the gap and fail safe on its own.
"""

from __future__ import annotations

import logging
import threading
from collections import deque
from typing import Any, Protocol

import numpy as np

from onboard.backend import FlightBackend, VisionPose
from rhtl import keys
from rhtl.clock import Clock, ClockClosed, ClockStalled
from rhtl.frames import enu_to_ned, quat_enu_flu_to_ned_frd
from rhtl.messages import MocapPose
from rhtl.pose_stream import PoseStream

log = logging.getLogger(__name__)


class PoseSource(Protocol):
    def latest(self) -> MocapPose | None: ...


class VelocityEstimator:
    """Least-squares velocity (ENU m/s) over the poses of the last ``window_s``."""

    def __init__(self, window_s: float = 0.06, max_samples: int = 32) -> None:
        self.window_s = window_s
        self._samples: deque[tuple[float, np.ndarray]] = deque(maxlen=max_samples)

    def add(self, pose: MocapPose) -> None:
        if self._samples and pose.t_s <= self._samples[-1][0]:
            return  # duplicate or out of order
        self._samples.append((pose.t_s, np.asarray(pose.pos_enu_m, dtype=float)))
        while self._samples and pose.t_s - self._samples[0][0] > self.window_s:
            self._samples.popleft()

    def velocity_enu_mps(self) -> np.ndarray | None:
        if len(self._samples) < 2:
            return None
        t = np.array([s[0] for s in self._samples])
        p = np.stack([s[1] for s in self._samples])
        tc = t - t.mean()
        denom = float(tc @ tc)
        if denom <= 0:
            return None
        return (tc @ (p - p.mean(axis=0))) / denom


class MocapSubscriber(PoseStream):
    """The pose stream (:class:`rhtl.pose_stream.PoseStream`) subscribed to ``vehicle``'s
    motion capture on ``session``, on ``clock``."""

    def __init__(self, session: Any, clock: Clock, vehicle: str = keys.DEFAULT_VEHICLE) -> None:
        super().__init__(clock)
        self.subscribe(session, vehicle)


def vision_pose_from_mocap(pose: MocapPose, vel_enu_mps: np.ndarray | None) -> VisionPose:
    """ENU/FLU motion capture as an NED/FRD external-vision estimate."""
    return VisionPose(
        t_usec=max(0, int(pose.t_s * 1e6)),
        pos_ned_m=enu_to_ned(pose.pos_enu_m),
        quat_ned_frd_wxyz=quat_enu_flu_to_ned_frd(pose.quat_enu_flu_wxyz),
        vel_ned_mps=None if vel_enu_mps is None else enu_to_ned(vel_enu_mps.tolist()),
    )


class MocapForwarder:
    """Forwards new poses to the autopilot at ``rate_hz`` of the clock, on its own thread."""

    def __init__(
        self, backend: FlightBackend, source: PoseSource, clock: Clock, rate_hz: float = 40.0
    ) -> None:
        if not 30.0 <= rate_hz <= 50.0:
            raise ValueError(f"mocap forwarding rate {rate_hz} Hz: expected 30..50 Hz")
        self.backend = backend
        self.source = source
        self.clock = clock
        self.period_s = 1.0 / rate_hz
        self.sent = 0
        self._estimator = VelocityEstimator()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._last_seq: tuple[int, float] | None = None
        self._listening = False
        self._last_sent_t_s = -1e9
        self._send_lock = threading.Lock()

    def _on_pose(self, pose: MocapPose) -> None:
        if self._stop.is_set():
            return
        with self._send_lock:
            self._estimator.add(pose)
            if pose.t_s - self._last_sent_t_s < 0.95 * self.period_s:
                return
            self._last_sent_t_s = pose.t_s
            try:
                self.backend.send_vision_pose(
                    vision_pose_from_mocap(pose, self._estimator.velocity_enu_mps())
                )
                self.sent += 1
            except Exception as exc:  # the link may be closing; never break the subscriber
                log.debug("mocap forward: %s", exc)

    def start(self) -> MocapForwarder:
        add_listener = getattr(self.source, "add_listener", None)
        if add_listener is not None:
            if not self._listening:
                self._listening = True
                add_listener(self._on_pose)
            return self
        if self._thread is None:
            self._thread = threading.Thread(target=self._run, name="mocap-forwarder", daemon=True)
            self._thread.start()
        return self

    def step(self) -> bool:
        """Forward the latest pose if it is new; True if one was sent."""
        pose = self.source.latest()
        if pose is None:
            return False
        key = (pose.seq, pose.t_s)
        if key == self._last_seq:
            return False
        self._last_seq = key
        self._estimator.add(pose)
        self.backend.send_vision_pose(
            vision_pose_from_mocap(pose, self._estimator.velocity_enu_mps())
        )
        self.sent += 1
        return True

    def _run(self) -> None:
        next_t = self.clock.now_s()
        try:
            while not self._stop.is_set():
                self.step()
                next_t += self.period_s
                now = self.clock.now_s()
                if next_t < now - self.period_s:  # fell behind: skip, do not burst
                    next_t = now
                self.clock.sleep_until(next_t)
        except (ClockClosed, ClockStalled) as exc:
            log.warning("mocap forwarder stopped: %s", exc)
        except Exception as exc:  # the link may be gone at shutdown; report, do not crash silently
            if not self._stop.is_set():
                log.error("mocap forwarder failed: %s", exc)

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
            self._thread = None
