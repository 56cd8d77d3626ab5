"""A flight backend with no autopilot behind it: a point that does what it is told.

:class:`NullBackend` implements :class:`onboard.backend.FlightBackend` without a link: every
command succeeds at once, ``take_off`` puts the point at the requested height, and each
velocity setpoint moves the point at that velocity (NED) until the next one, on the
injected clock. Its :meth:`NullBackend.poses` is the matching motion capture (a pose source
with ``latest``), so a :class:`onboard.flight_interface.FlightInterface`, ``rhtl onboard``'s
server and the planner's client can be exercised end to end in milliseconds — the
backend every fast test and the conformance test (``tests/onboard/test_backend_conformance.py``)
start from. It refuses what a real autopilot refuses: setpoints or offboard before arming
and take-off, arming twice is fine, and ``link_up = False`` makes every verb raise
:class:`onboard.backend.BackendError` and the telemetry lose its heartbeat.
"""

from __future__ import annotations

import threading

from onboard.backend import DEFAULT_HEALTH, BackendError, HealthRequirement, Telemetry, VisionPose
from rhtl.clock import Clock
from rhtl.frames import ned_to_enu
from rhtl.messages import MocapPose

Vec3 = tuple[float, float, float]


class NullBackend:
    def __init__(self, clock: Clock, start_enu_m: Vec3 = (0.0, 0.0, 0.0)) -> None:
        self.clock = clock
        self.link_up = True
        self.connected = False
        self.armed = False
        self.offboard = False
        self.mode = "STANDBY"
        self.setpoints = 0
        self.vision_poses = 0
        self._lock = threading.Lock()
        self._pos_enu = list(start_enu_m)
        self._vel_enu: Vec3 = (0.0, 0.0, 0.0)
        self._t_s = clock.now_s()
        self._seq = 0

    # ------------------------------------------------------------------ the point
    def _advance(self) -> None:
        now = self.clock.now_s()
        dt = max(0.0, now - self._t_s)
        self._t_s = now
        if self.armed:
            for i in range(3):
                self._pos_enu[i] += self._vel_enu[i] * dt
            self._pos_enu[2] = max(0.0, self._pos_enu[2])

    def pose(self) -> MocapPose:
        with self._lock:
            self._advance()
            self._seq += 1
            p = (self._pos_enu[0], self._pos_enu[1], self._pos_enu[2])
            return MocapPose(self._t_s, p, (1.0, 0.0, 0.0, 0.0), self._seq)

    def poses(self) -> NullPoses:
        return NullPoses(self)

    def _up(self, what: str) -> None:
        if not self.link_up:
            raise BackendError(f"{what}: no link (null backend with the link down)")

    # ------------------------------------------------------------------ FlightBackend
    def connect(self, timeout_s: float = 10.0) -> None:
        self._up("connect")
        self.connected = True

    def wait_ready(
        self, health: HealthRequirement = DEFAULT_HEALTH, timeout_s: float = 20.0
    ) -> Telemetry:
        self._up("wait_ready")
        if not self.connected:
            raise BackendError("wait_ready before connect")
        return self.telemetry()

    def arm(self, timeout_s: float = 5.0) -> None:
        self._up("arm")
        with self._lock:
            self._advance()
            self.armed = True

    def take_off(self, altitude_m: float, timeout_s: float = 20.0) -> None:
        self._up("take_off")
        if not self.armed:
            raise BackendError("take_off: not armed")
        with self._lock:
            self._advance()
            self._pos_enu[2] = altitude_m
            self.mode = "TAKEOFF"

    def set_velocity(self, vel_ned_mps: Vec3, yaw_ned_rad: float) -> None:
        self._up("set_velocity")
        if not self.armed:
            raise BackendError("set_velocity: not armed")
        e = ned_to_enu(list(vel_ned_mps))
        with self._lock:
            self._advance()
            self._vel_enu = (float(e[0]), float(e[1]), float(e[2]))
            self.setpoints += 1

    def start_offboard(self, timeout_s: float = 5.0) -> None:
        self._up("start_offboard")
        if not self.armed or self.setpoints == 0:
            raise BackendError("start_offboard: arm and stream setpoints first")
        self.offboard, self.mode = True, "OFFBOARD"

    def set_mode(self, mode: str, timeout_s: float = 5.0) -> None:
        self._up("set_mode")
        self.mode = mode
        self.offboard = mode == "OFFBOARD"

    def land(self, timeout_s: float = 30.0) -> None:
        self._up("land")
        with self._lock:
            self._advance()
            self._pos_enu[2] = 0.0
            self._vel_enu = (0.0, 0.0, 0.0)
            self.offboard, self.mode = False, "LAND"

    def disarm(self, timeout_s: float = 5.0) -> None:
        self._up("disarm")
        with self._lock:
            self._advance()
            self.armed = False

    def telemetry(self) -> Telemetry:
        now = self.clock.now_s()
        with self._lock:
            n = (self._pos_enu[1], self._pos_enu[0], -self._pos_enu[2])
            return Telemetry(
                t_s=now, connected=self.connected and self.link_up, autopilot="null",
                armed=self.armed, mode=self.mode, offboard=self.offboard,
                landed=self._pos_enu[2] <= 0.0, pos_ned_m=n,
                last_heartbeat_s=now if self.link_up and self.connected else None,
            )  # fmt: skip

    def send_vision_pose(self, pose: VisionPose) -> None:
        self._up("send_vision_pose")
        self.vision_poses += 1

    def close(self) -> None:
        self.connected = False


class NullPoses:
    """Motion capture of a :class:`NullBackend`'s point, taken when asked."""

    def __init__(self, backend: NullBackend) -> None:
        self.backend = backend

    def latest(self) -> MocapPose | None:
        return self.backend.pose()
