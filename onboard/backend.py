"""The small interface every autopilot backend implements, and its frozen telemetry.

A backend hides *how* we talk to the autopilot (pymavlink by default, MAVSDK 4 as an
alternative) behind the few verbs the flight interface needs: connect, wait until ready
(the start sequence of :mod:`onboard.start_sequence`: streams requested, the autopilot's
estimator reporting a local position, EKF origin and home set), arm, take off, start
offboard control (PX4 OFFBOARD or ArduPilot GUIDED, confirmed from the heartbeat), stream
velocity setpoints, forward motion-capture poses, land and disarm, and a telemetry snapshot.
What differs between PX4 and ArduPilot is the backends' :class:`onboard.dialect.AutopilotDialect`.

Design decisions:

* Setpoints and poses are in NED (MAVLink's LOCAL_NED) and named so; conversion from the
  planner's ENU happens in the flight interface with :mod:`rhtl.frames`.
* Every wait inside a backend takes its time from the injected :class:`rhtl.clock.Clock`
  (``timeout_s`` is clock seconds, so a SITL at ``--speed 4`` times out 4x sooner in wall
  time, as it should).
* A refusal by the autopilot raises :class:`BackendError` with the command and the result
  name, never a silent failure.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Protocol

from onboard.errors import OnboardError
from rhtl.clock import Clock

Vec3 = tuple[float, float, float]
Quat = tuple[float, float, float, float]


class BackendError(OnboardError, RuntimeError):
    """The autopilot refused a command, or a wait timed out. ``str()`` is one line."""


@dataclass(frozen=True)
class HealthRequirement:
    """What :meth:`FlightBackend.wait_ready` waits for besides a heartbeat. Not "every
    SYS_STATUS sensor healthy": indoors a GNSS receiver without a fix and a disturbed compass
    are unhealthy on a vehicle that flies perfectly well on motion capture."""

    local_position: bool = True  # the autopilot's estimator flags a local position
    origin: bool = True  # an EKF origin and a home are set (a global position follows)


@dataclass(frozen=True)
class Telemetry:
    """A snapshot of what the backend knows, at clock time ``t_s``."""

    t_s: float
    connected: bool  # a heartbeat within the last 3 s of clock time
    autopilot: str = "unknown"  # "px4" | "ardupilot" | "unknown"
    armed: bool = False
    mode: str = "UNKNOWN"  # e.g. "OFFBOARD", "AUTO.LOITER", "GUIDED", "LAND"
    offboard: bool = False  # in the mode that follows our setpoints (OFFBOARD / GUIDED)
    landed: bool | None = None  # from EXTENDED_SYS_STATE when available
    pos_ned_m: Vec3 | None = None
    vel_ned_mps: Vec3 | None = None
    sensors_healthy: bool | None = None  # SYS_STATUS, for the record (not a start gate)
    last_heartbeat_s: float | None = None
    status_texts: tuple[str, ...] = field(default_factory=tuple)  # the most recent few
    last_message_s: float | None = None  # any valid message from the autopilot (link health)
    rtt_s: float | None = None  # TIMESYNC round trip, when measured


@dataclass(frozen=True)
class VisionPose:
    """An external-vision (motion-capture) estimate to forward to the autopilot.

    ``pos_ned_m`` in LOCAL NED; ``quat_ned_frd_wxyz`` rotates body FRD into NED, order
    (w, x, y, z); ``vel_ned_mps`` may be None when no estimate exists yet."""

    t_usec: int
    pos_ned_m: Vec3
    quat_ned_frd_wxyz: Quat
    vel_ned_mps: Vec3 | None = None
    pos_std_m: float = 0.01
    vel_std_mps: float = 0.05
    reset_counter: int = 0


DEFAULT_HEALTH = HealthRequirement()


class FlightBackend(Protocol):
    """What the flight interface needs from an autopilot link."""

    def connect(self, timeout_s: float = 10.0) -> None:
        """Open the link and wait for the autopilot's first heartbeat."""

    def wait_ready(
        self, health: HealthRequirement = DEFAULT_HEALTH, timeout_s: float = 20.0
    ) -> Telemetry:
        """Wait for heartbeat and health; raise :class:`BackendError` on timeout."""

    def arm(self, timeout_s: float = 5.0) -> None: ...

    def take_off(self, altitude_m: float, timeout_s: float = 20.0) -> None:
        """Take off to ``altitude_m`` above the ground and return once near it."""

    def set_velocity(self, vel_ned_mps: Vec3, yaw_ned_rad: float) -> None:
        """Send one velocity (+ fixed yaw) setpoint in LOCAL NED; never blocks."""

    def start_offboard(self, timeout_s: float = 5.0) -> None:
        """Enter the mode that follows setpoints (PX4 OFFBOARD, ArduPilot GUIDED), confirmed
        from the heartbeat. Setpoints must already be streaming."""

    def set_mode(self, mode: str, timeout_s: float = 5.0) -> None:
        """Enter a named mode of the autopilot's dialect, confirmed from the heartbeat."""

    def land(self, timeout_s: float = 30.0) -> None:
        """Land where we are and return once on the ground (or disarmed)."""

    def disarm(self, timeout_s: float = 5.0) -> None: ...

    def telemetry(self) -> Telemetry: ...

    def send_vision_pose(self, pose: VisionPose) -> None:
        """Forward an external-vision estimate as ODOMETRY in the frames the autopilot's
        dialect accepts (a pose without a velocity yet is not sent)."""

    def close(self) -> None: ...


def disarm_after_landing(
    disarm: Callable[[], None], clock: Clock, timeout_s: float = 5.0, period_s: float = 0.5
) -> None:
    """Disarm once landed, retrying while the autopilot refuses: its land detector may lag
    ours (or MAVSDK's landed flag), and PX4 denies a disarm until it has seen the touchdown
    (it usually disarms by itself soon after). Raises the last :class:`BackendError`."""
    deadline = clock.now_s() + timeout_s
    while True:
        try:
            disarm()
            return
        except BackendError:
            if clock.now_s() > deadline:
                raise
            clock.sleep(period_s)
