"""What the MAVLink server needs from an autopilot flavour, and the pieces both share.

A flavour (:class:`sitl.px4_dialect.Px4Dialect`, :class:`sitl.ardupilot_dialect.ArduPilotDialect`)
owns its mode names and custom-mode encoding, its command semantics and result codes, its
set-point rules and timeouts, and its parameter names. The server owns everything that is
the same for both (telemetry, PARAM/TIMESYNC/message-interval plumbing, signing).

Frames: MAVLink LOCAL_NED positions are relative to the EKF origin, which is the vehicle's
start position on the floor; ``LocalFrame`` converts between that and the simulator's ENU
world (the motion-capture / grid frame) with :mod:`rhtl.frames`.
"""

from __future__ import annotations

import math
import struct
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from rhtl.frames import enu_to_ned, ned_to_enu, yaw_enu_to_ned, yaw_ned_to_enu
from sitl.controller import FlightTarget

# POSITION_TARGET_TYPEMASK bits (set = ignore)
IGNORE_PX, IGNORE_PY, IGNORE_PZ = 1, 2, 4
IGNORE_VX, IGNORE_VY, IGNORE_VZ = 8, 16, 32
IGNORE_AX, IGNORE_AY, IGNORE_AZ = 64, 128, 256
FORCE_SETPOINT = 512
IGNORE_YAW, IGNORE_YAW_RATE = 1024, 2048

Result = tuple[int, str | None]  # (MAV_RESULT, optional STATUSTEXT)


@dataclass(frozen=True)
class LocalFrame:
    """The EKF origin: the start position in ENU world coordinates."""

    origin_enu_m: tuple[float, float, float]

    def ned_from_world(self, pos_enu_m: np.ndarray) -> tuple[float, float, float]:
        return enu_to_ned(np.asarray(pos_enu_m) - np.asarray(self.origin_enu_m))

    def world_from_ned(self, pos_ned_m: tuple[float, float, float]) -> tuple[float, float, float]:
        e = ned_to_enu(pos_ned_m)
        o = self.origin_enu_m
        return (e[0] + o[0], e[1] + o[1], e[2] + o[2])


def setpoint_to_target(
    msg: Any,
    frame: LocalFrame,
    yaw_enu_rad: float,
    pos_enu_m: np.ndarray,
    body: bool,
    offset: bool,
) -> FlightTarget:
    """A SET_POSITION_TARGET_LOCAL_NED as a :class:`FlightTarget` in the ENU world.

    ``body``: the vectors are in the heading frame (BODY_NED: x forward, y right, z down,
    rotated by the vehicle's yaw only); ``offset``: positions are relative to the current
    position instead of the EKF origin. Ignored components become NaN."""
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
        p_enu = frame.world_from_ned(p)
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


# ----------------------------------------------------------------------------- parameters


@dataclass
class Param:
    name: str
    value: float
    is_int: bool = False
    on_set: Callable[[float], None] | None = None
    minimum: float = -math.inf
    maximum: float = math.inf


class ParamTable:
    """A small ordered parameter set. ``int_bytewise``: INT32 values travel as their bytes in
    the float field (PX4); otherwise they are cast to float (ArduPilot)."""

    def __init__(self, params: list[Param], int_bytewise: bool) -> None:
        self._params = {p.name: p for p in params}
        self._order = [p.name for p in params]
        self.int_bytewise = int_bytewise

    def __len__(self) -> int:
        return len(self._order)

    def names(self) -> list[str]:
        return list(self._order)

    def get(self, name: str) -> Param | None:
        return self._params.get(name)

    def index(self, name: str) -> int:
        return self._order.index(name)

    def by_index(self, i: int) -> Param | None:
        return self._params[self._order[i]] if 0 <= i < len(self._order) else None

    def value(self, name: str) -> float:
        return self._params[name].value

    def encode(self, p: Param) -> tuple[float, int]:
        """(param_value field, MAV_PARAM_TYPE)."""
        if not p.is_int:
            return float(p.value), mavlink.MAV_PARAM_TYPE_REAL32
        if self.int_bytewise:
            return struct.unpack("<f", struct.pack("<i", int(p.value)))[
                0
            ], mavlink.MAV_PARAM_TYPE_INT32
        return float(int(p.value)), mavlink.MAV_PARAM_TYPE_INT32

    def set_from_wire(self, name: str, raw: float, param_type: int) -> Param | None:
        p = self._params.get(name)
        if p is None:
            return None
        if (
            p.is_int
            and self.int_bytewise
            and param_type in (mavlink.MAV_PARAM_TYPE_INT32, mavlink.MAV_PARAM_TYPE_UINT32)
        ):
            value = float(struct.unpack("<i", struct.pack("<f", raw))[0])
        elif p.is_int:
            value = float(round(raw))
        else:
            value = float(raw)
        if not math.isfinite(value):
            return p
        p.value = min(max(value, p.minimum), p.maximum)
        if p.on_set is not None:
            p.on_set(p.value)
        return p


# ----------------------------------------------------------------------------- the interface


class AutopilotDialect(Protocol):
    name: str  # "px4" | "ardupilot"
    mav_autopilot: int  # MAV_AUTOPILOT_*
    params: ParamTable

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

    def handle_setpoint(self, msg: Any, now_s: float) -> None:
        """A SET_POSITION_TARGET_LOCAL_NED."""
        ...

    def update(self, now_s: float) -> list[str]:
        """Timeouts and mode bookkeeping; returns STATUSTEXT lines to send."""
        ...
