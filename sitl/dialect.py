"""What the MAVLink server needs from an autopilot flavour, and the pieces both share.

A flavour (:class:`sitl.px4_dialect.Px4Dialect`, :class:`sitl.ardupilot_dialect.ArduPilotDialect`)
owns everything the two firmwares do differently: mode names and custom-mode encoding,
command semantics and result codes, arming and mode requirements, which vision messages its
receiver and estimator accept, the EKF origin and home, failsafes and their parameters,
default streams and message-interval rules, SYS_STATUS and estimator-status bits, and which
unsigned messages its signing accepts. The server owns what is the same for both (telemetry
encoding, PARAM/TIMESYNC plumbing, the links).

Frames: MAVLink LOCAL_NED positions are in the estimator's local frame
(:meth:`sitl.estimator.Estimator.local_ned_m`): the vision frame when the position comes
from vision, the first-fix point when it comes from GNSS.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

from rhtl.frames import ned_to_enu, yaw_enu_to_ned, yaw_ned_to_enu
from sitl.controller import FlightTarget
from sitl.estimator import Estimator, GeodeticOrigin
from sitl.params import ParamTable

# POSITION_TARGET_TYPEMASK bits (set = ignore)
IGNORE_PX, IGNORE_PY, IGNORE_PZ = 1, 2, 4
IGNORE_VX, IGNORE_VY, IGNORE_VZ = 8, 16, 32
IGNORE_AX, IGNORE_AY, IGNORE_AZ = 64, 128, 256
FORCE_SETPOINT = 512
IGNORE_YAW, IGNORE_YAW_RATE = 1024, 2048

Result = tuple[int, str | None]  # (MAV_RESULT, optional STATUSTEXT)
MAV_TYPE_GCS = 6


def setpoint_to_target(
    msg: Any,
    world_from_ned: Callable[[tuple[float, float, float]], tuple[float, float, float]],
    yaw_enu_rad: float,
    pos_enu_m: np.ndarray,
    body: bool,
    offset: bool,
) -> FlightTarget:
    """A SET_POSITION_TARGET_LOCAL_NED as a :class:`FlightTarget` in the ENU world.

    ``body``: the vectors are in the heading frame (BODY_NED: x forward, y right, z down,
    rotated by the vehicle's yaw only); ``offset``: positions are relative to the current
    position instead of the local origin. Ignored components become NaN."""
    mask = int(msg.type_mask)
    nan = math.nan

    def vec(
        vals: tuple[float, float, float], bits: tuple[int, int, int]
    ) -> tuple[float, float, float]:
        return tuple(nan if mask & b else float(v) for v, b in zip(vals, bits, strict=True))  # type: ignore[return-value]

    p = vec((msg.x, msg.y, msg.z), (IGNORE_PX, IGNORE_PY, IGNORE_PZ))
    v = vec((msg.vx, msg.vy, msg.vz), (IGNORE_VX, IGNORE_VY, IGNORE_VZ))
    a = (
        (nan, nan, nan)
        if mask & FORCE_SETPOINT
        else vec((msg.afx, msg.afy, msg.afz), (IGNORE_AX, IGNORE_AY, IGNORE_AZ))
    )
    if body:
        yaw_ned = yaw_enu_to_ned(yaw_enu_rad)
        c, s = math.cos(yaw_ned), math.sin(yaw_ned)

        def rot(u: tuple[float, float, float]) -> tuple[float, float, float]:
            return (c * u[0] - s * u[1], s * u[0] + c * u[1], u[2])

        p, v, a = rot(p), rot(v), rot(a)
    v_enu = ned_to_enu(v)
    a_enu = ned_to_enu(a)
    if offset or body:
        d = ned_to_enu(p)
        p_enu = tuple(float(pos_enu_m[i]) + d[i] for i in range(3))
    else:
        p_enu = world_from_ned(p)
    yaw = nan if mask & IGNORE_YAW else yaw_ned_to_enu(float(msg.yaw))
    # a NED yaw rate is about down (clockwise seen from above), an ENU one about up
    yaw_rate = 0.0 if mask & IGNORE_YAW_RATE else -float(msg.yaw_rate)
    return FlightTarget(
        pos_enu_m=p_enu,  # type: ignore[arg-type]
        vel_enu_mps=v_enu,
        accel_ff_enu_mps2=a_enu,
        yaw_enu_rad=yaw,
        yaw_rate_radps=yaw_rate,
    )


def param_int(value: float, default: int = 0) -> int:
    """A command parameter carried as a float, as an int (NaN or infinite: ``default``)."""
    return round(value) if math.isfinite(value) else default


def target_has_motion(target: FlightTarget) -> bool:
    return not all(
        math.isnan(x) for x in (*target.pos_enu_m, *target.vel_enu_mps, *target.accel_ff_enu_mps2)
    )


# ----------------------------------------------------------------------------- peers, home


@dataclass
class Peer:
    sysid: int
    compid: int
    mav_type: int
    last_heartbeat_s: float


class Peers:
    """Who has sent heartbeats, by (system, component): the data-link and GCS failsafes
    decide from this which ground stations are alive."""

    def __init__(self) -> None:
        self.by_id: dict[tuple[int, int], Peer] = {}

    def heartbeat(self, sysid: int, compid: int, mav_type: int, now_s: float) -> None:
        self.by_id[(sysid, compid)] = Peer(sysid, compid, mav_type, now_s)

    def last_heartbeat_s(self, pred: Callable[[Peer], bool]) -> float | None:
        times = [p.last_heartbeat_s for p in self.by_id.values() if pred(p)]
        return max(times) if times else None


@dataclass(frozen=True)
class Home:
    """The home position: where RTL returns to, and what HOME_POSITION reports."""

    pos_enu_m: tuple[float, float, float]
    geo: GeodeticOrigin  # latitude, longitude and altitude AMSL of that point


def home_here(estimator: Estimator, pos_enu_m: np.ndarray) -> Home | None:
    """A home at ``pos_enu_m``, which needs the estimator's origin (a global position)."""
    g = estimator.geodetic(pos_enu_m)
    if g is None:
        return None
    p = (float(pos_enu_m[0]), float(pos_enu_m[1]), float(pos_enu_m[2]))
    return Home(p, GeodeticOrigin(*g))


# ----------------------------------------------------------------------------- the interface


class AutopilotDialect(Protocol):
    name: str  # "px4" | "ardupilot"
    mav_autopilot: int  # MAV_AUTOPILOT_*
    params: ParamTable
    home: Home | None
    announce: list[str]  # messages to send once now (the server drains it)

    @property
    def sysid(self) -> int:
        """This vehicle's MAVLink system id (MAV_SYS_ID / SYSID_THISMAV, active value)."""
        ...

    def boot(self, now_s: float) -> None:
        """Power-on (and MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN): stored parameters become
        active, the estimator and home are reset, the boot mode is entered."""

    def heartbeat_modes(self) -> tuple[int, int]:
        """(base_mode, custom_mode) for HEARTBEAT."""
        ...

    def mode_name(self) -> str: ...

    def handle_command(
        self, command: int, params: tuple[float, ...], now_s: float
    ) -> Result | None:
        """Handle a flight command; None if this flavour does not know it."""
        ...

    def handle_set_mode(self, base_mode: int, custom_mode: int, now_s: float) -> Result: ...

    def handle_setpoint(self, msg: Any, now_s: float) -> str | None:
        """A SET_POSITION_TARGET_LOCAL_NED; returns a STATUSTEXT to send, if any."""
        ...

    def handle_vision(self, msg: Any, now_s: float) -> str | None:
        """ODOMETRY / VISION_POSITION_ESTIMATE / ATT_POS_MOCAP / VISION_SPEED_ESTIMATE as
        the firmware's receiver and estimator treat it; returns a STATUSTEXT, if any."""
        ...

    def handle_set_gps_global_origin(self, msg: Any, now_s: float) -> bool:
        """SET_GPS_GLOBAL_ORIGIN; True when GPS_GLOBAL_ORIGIN is to be sent back."""
        ...

    def update(self, now_s: float) -> list[str]:
        """Timeouts, failsafes and mode bookkeeping; returns STATUSTEXT lines to send."""
        ...

    def default_rates_hz(self, link_index: int) -> dict[str, float]:
        """The streams this firmware sends on a link before anyone asks."""
        ...

    def interval_request(
        self, name: str | None, interval_us: float, param3: float, link_index: int
    ) -> tuple[int, float | None]:
        """MAV_CMD_SET_MESSAGE_INTERVAL → (MAV_RESULT, new rate in Hz or None)."""
        ...

    def data_stream_groups(self) -> dict[int, tuple[str, ...]]:
        """REQUEST_DATA_STREAM groups (ArduPilot); empty if the firmware ignores them."""
        ...

    def accepts_unsigned(self, link_index: int, msg_id: int) -> bool:
        """Once a signing key is installed, which unsigned messages are still accepted."""
        ...

    def setup_signing(self, signed: bool, key_installed: bool, disable: bool) -> Result:
        """May a SETUP_SIGNING (signed or not) install or clear the key now?"""
        ...

    def sys_status_bits(self) -> tuple[int, int, int]:
        """SYS_STATUS onboard_control_sensors (present, enabled, health)."""
        ...

    def estimator_flags(self) -> int:
        """ESTIMATOR_STATUS / EKF_STATUS_REPORT flags."""
        ...

    def commands_for_us(self, target_system: int, target_component: int) -> Result | None:
        """None if a command so addressed is ours; else the ACK to send (or (-1, None) to
        ignore it silently)."""
        ...
