"""What the flight interface needs to know about one autopilot firmware, behind one interface.

The backends (:mod:`onboard.mavlink_backend`, :mod:`onboard.mavsdk_backend`), the start
sequence (:mod:`onboard.start_sequence`) and ``rhtl preflight`` (:mod:`onboard.preflight`)
never test the firmware's name: they ask its :class:`AutopilotDialect`
(:class:`onboard.px4_dialect.Px4Dialect`, :class:`onboard.ardupilot_dialect.ArduPilotDialect`),
chosen once from the ``autopilot`` field of the first heartbeat
(:func:`onboard.dialects.dialect_for`, the registry, so this base imports no dialect). The
SITL has the same split on the other side of the link (:mod:`sitl.dialect`).

A dialect says: its modes and how to ask for one; the ODOMETRY its receiver accepts and
fuses; which messages to request and at what rate; how its estimator reports a valid local
and global position; how it takes off and lands; and which parameters a mocap-only vehicle
needs (:class:`ParamRule`, used by ``rhtl preflight`` and rendered into the lab parameter
files of :mod:`onboard.param_sets`).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, ClassVar, Protocol

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from onboard.backend import VisionPose
from rhtl.frames import quat_to_matrix

# ESTIMATOR_STATUS_FLAGS (PX4) and EKF_STATUS_FLAGS (ArduPilot) share these bits
EST_ATTITUDE, EST_VEL_HORIZ, EST_VEL_VERT, EST_POS_HORIZ_REL = 1, 2, 4, 8
EST_POS_HORIZ_ABS, EST_POS_VERT_ABS, EST_CONST_POS_MODE = 16, 32, 128
EKF_UNINITIALIZED = 1024  # ArduPilot only
LOCAL_READY = EST_ATTITUDE | EST_VEL_HORIZ | EST_VEL_VERT | EST_POS_HORIZ_REL | EST_POS_VERT_ABS
FLAG_NAMES = {
    EST_ATTITUDE: "attitude", EST_VEL_HORIZ: "horizontal velocity",
    EST_VEL_VERT: "vertical velocity", EST_POS_HORIZ_REL: "local horizontal position",
    EST_POS_VERT_ABS: "vertical position",
}  # fmt: skip


@dataclass(frozen=True)
class LabContext:
    """What the parameter rules depend on: the mission altitude, the room's ceiling, the
    system id rhtl flies with, the motion-capture latency."""

    altitude_m: float = 1.2
    ceiling_m: float = 3.0
    gcs_sysid: int = 254
    mocap_latency_ms: float = 10.0

    @property
    def max_climb_m(self) -> float:
        """Highest safe height: half a metre under the ceiling."""
        return self.ceiling_m - 0.5


@dataclass(frozen=True)
class ParamRule:
    """One parameter a mocap-only mission flight depends on."""

    name: str
    recommended: float
    expected: str  # the acceptable values, as a reader would write them
    why: str
    accept: Callable[[float], bool]
    is_int: bool = True
    reboot: bool = False
    aliases: tuple[str, ...] = ()  # the same setting under another firmware version's name

    def ok(self, value: float | None) -> bool:
        return value is not None and math.isfinite(value) and self.accept(value)


def equals(v: float) -> Callable[[float], bool]:
    return lambda x: abs(x - v) < 1e-6


def one_of(*vs: float) -> Callable[[float], bool]:
    return lambda x: any(abs(x - v) < 1e-6 for v in vs)


def between(lo: float, hi: float) -> Callable[[float], bool]:
    return lambda x: lo <= x <= hi


def estimator_missing(flags: int) -> list[str]:
    """What a local-position estimate lacks, from ESTIMATOR_STATUS / EKF_STATUS_REPORT flags
    (empty: ready)."""
    missing = [name for bit, name in FLAG_NAMES.items() if not flags & bit]
    if flags & EST_CONST_POS_MODE:
        missing.append("aiding (constant-position mode)")
    if flags & EKF_UNINITIALIZED:
        missing.append("initialisation")
    return missing


def odometry_fields(pose: VisionPose, frame_id: int, child_frame_id: int) -> dict[str, Any]:
    """ODOMETRY (331) fields for ``pose``: the pose in ``frame_id``, the velocity rotated into
    the body (``child_frame_id`` BODY_FRD), estimator VISION, diagonal covariances."""
    assert pose.vel_ned_mps is not None
    r_ned_frd = quat_to_matrix(pose.quat_ned_frd_wxyz)
    v_body = r_ned_frd.T @ np.asarray(pose.vel_ned_mps, dtype=float)
    pv, av, vv = pose.pos_std_m**2, 0.02**2, pose.vel_std_mps**2
    pose_cov = [0.0] * 21
    for i, var in zip((0, 6, 11, 15, 18, 20), (pv, pv, pv, av, av, av), strict=True):
        pose_cov[i] = var
    vel_cov = [0.0] * 21
    for i in (0, 6, 11):
        vel_cov[i] = vv
    for i in (15, 18, 20):
        vel_cov[i] = math.nan  # angular rates unknown
    x, y, z = (float(c) for c in pose.pos_ned_m)
    return {
        "time_usec": pose.t_usec, "frame_id": frame_id, "child_frame_id": child_frame_id,
        "x": x, "y": y, "z": z, "q": [float(c) for c in pose.quat_ned_frd_wxyz],
        "vx": float(v_body[0]), "vy": float(v_body[1]), "vz": float(v_body[2]),
        "rollspeed": math.nan, "pitchspeed": math.nan, "yawspeed": math.nan,
        "pose_covariance": pose_cov, "velocity_covariance": vel_cov,
        "reset_counter": pose.reset_counter, "estimator_type": mavlink.MAV_ESTIMATOR_TYPE_VISION,
        "quality": 100,
    }  # fmt: skip


class AutopilotDialect(Protocol):
    name: ClassVar[str]  # "px4" | "ardupilot"
    mav_autopilot: ClassVar[int]
    offboard_mode: ClassVar[str]  # the mode that follows our set points
    status_message: ClassVar[str]  # ESTIMATOR_STATUS or EKF_STATUS_REPORT
    streams_hz: ClassVar[dict[str, float]]  # what we request (0: stop); HEARTBEAT always comes
    required_streams: ClassVar[tuple[str, ...]]  # the flight cannot start without these
    int_bytewise: ClassVar[bool]  # INT32 parameters in PARAM_VALUE's float field as bytes

    def mode_name(self, custom_mode: int) -> str: ...

    def set_mode_params(self, mode: str) -> tuple[float, float, float]:
        """DO_SET_MODE param1..3 for ``mode``; raises KeyError for an unknown mode."""
        ...

    def modes(self) -> tuple[str, ...]: ...

    def odometry(self, pose: VisionPose) -> dict[str, Any]:
        """The ODOMETRY fields this firmware's receiver accepts and its estimator fuses."""
        ...

    def takeoff_param7(self, altitude_m: float, home_alt_amsl_m: float | None) -> float:
        """MAV_CMD_NAV_TAKEOFF param7 for a climb to ``altitude_m`` above home."""
        ...

    def arm_mode(self) -> str | None:
        """The mode to enter before arming (None: arm in the boot mode)."""
        ...

    def land_mode(self) -> str | None:
        """Land by entering this mode (None: MAV_CMD_NAV_LAND)."""
        ...

    def preflight_rules(self, ctx: LabContext) -> list[ParamRule]: ...
