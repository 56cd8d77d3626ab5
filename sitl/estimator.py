"""The emulated navigation filter: which estimates exist, from which sources, and when.

The SITL's controller flies on the true state (its point is the protocol and the closed
loop, not estimator errors), but *whether* an estimate exists follows the firmware's rules,
because that is what decides arming, modes, failsafes and which messages are sent. The
dialects (:mod:`sitl.px4_dialect`, :mod:`sitl.ardupilot_dialect`) turn their active
parameters into an :class:`EstimatorConfig` and decide which vision messages are fused
(:meth:`Estimator.fuse_vision`); this module keeps the resulting state.

The world is indoors by default: a GNSS receiver is present but never gets a fix, and the
magnetometer is disturbed (steel, motors, wiring), so a heading from it is not aligned with
anything. ``gps_fix=True`` is the outdoor world of PX4's and ArduPilot's own SITLs: a 3D
fix from the start and a usable compass.

Rules (each from the function named):

* Tilt alignment one second after boot; height from the barometer from then on unless the
  vision height is selected (EKF2 ``controlHeightFusion`` / EKF3 ``selectHeightForFusion``
  fall back to the barometer when the selected reference is not available).
* Heading: from external vision when the configuration fuses vision yaw and vision arrives;
  from the magnetometer only outdoors. PX4 ``Ekf::controlEvYawFusion``: starting vision yaw
  in a NED pose frame sets ``yaw_align`` (the heading is north-referenced), in an FRD frame it
  clears it (the heading is arbitrary) — ``config.frd_pose_clears_yaw_align``.
* Horizontal position: from vision (``fuse_vision`` within ``ev_timeout_s``, and a heading)
  or from GNSS (a fix and GNSS position fusion selected). PX4 ``Ekf::controlEvPosFusion``
  uses a NED pose only once ``yaw_align`` is set and an FRD pose only while vision yaw is
  fused. The first vision fusion resets the position to the vision measurement, so the local
  frame *is* the vision frame (the offset is measured once, here). After the last aiding the
  estimate dead-reckons for ``no_aid_timeout_s`` and then becomes invalid (EKF2
  ``EKF2_NOAID_TOUT``).
* Origin: set by the first GNSS fix outdoors, otherwise only by SET_GPS_GLOBAL_ORIGIN
  (:meth:`set_origin`); EKF2 ``Ekf::setEkfGlobalOrigin`` keeps the local position when the
  origin is first set. Lost at reboot (it is not stored).
* Global position: origin set and a valid horizontal position; PX4's
  ``EKF2::PublishGlobalPosition`` also needs ``yaw_align`` (``config.global_needs_yaw_align``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from rhtl.frames import ned_to_enu

EARTH_RADIUS_M = 6378137.0
TILT_ALIGN_S = 1.0


@dataclass(frozen=True)
class GeodeticOrigin:
    """A point on Earth; the SITL's default is where the vehicle really is (Boston
    University), which a GNSS fix reports outdoors."""

    lat_deg: float = 42.350500
    lon_deg: float = -71.105400
    alt_amsl_m: float = 10.0

    def lat_lon_deg(self, north_m: float, east_m: float) -> tuple[float, float]:
        lat = self.lat_deg + math.degrees(north_m / EARTH_RADIUS_M)
        lon = self.lon_deg + math.degrees(
            east_m / (EARTH_RADIUS_M * math.cos(math.radians(self.lat_deg)))
        )
        return lat, lon

    def ned_m(self, lat_deg: float, lon_deg: float) -> tuple[float, float]:
        """(north, east) of a point relative to this one (flat Earth)."""
        north = math.radians(lat_deg - self.lat_deg) * EARTH_RADIUS_M
        east = (
            math.radians(lon_deg - self.lon_deg)
            * EARTH_RADIUS_M
            * math.cos(math.radians(self.lat_deg))
        )
        return north, east


@dataclass(frozen=True)
class EstimatorConfig:
    """What the navigation filter fuses, as the dialect's active parameters select it."""

    ev_pos: bool = False  # horizontal position from external vision
    ev_yaw: bool = False  # heading from external vision
    ev_hgt: bool = False  # height from external vision (else the barometer)
    gps_pos: bool = True  # horizontal position from GNSS when there is a fix
    mag_yaw: bool = True  # heading from the magnetometer
    ev_timeout_s: float = 0.4  # vision older than this no longer aids
    no_aid_timeout_s: float = 5.0  # dead reckoning after the last aiding
    frd_pose_clears_yaw_align: bool = False  # PX4: vision yaw in an FRD frame is not north
    global_needs_yaw_align: bool = False  # PX4: no global position without yaw_align


class Estimator:
    def __init__(
        self, gps_fix: bool, true_origin: GeodeticOrigin, start_enu_m: tuple[float, float, float]
    ) -> None:
        self.gps_fix = gps_fix
        self.true_origin = true_origin  # the geodetic position of the start point
        self.start_enu_m = np.asarray(start_enu_m, dtype=float)
        self.config = EstimatorConfig()
        self.reset(0.0)

    def reset(self, now_s: float) -> None:
        """Boot: nothing is known, the origin is gone."""
        self.boot_s = now_s
        self.origin: GeodeticOrigin | None = None
        self.vision_t_s: float | None = None
        self.vision_frame: str | None = None
        self.vision_count = 0
        self.yaw_align = False
        self.heading_valid = False
        self.aiding: str | None = None
        self.last_aid_s: float | None = None
        self.local_offset_enu_m: np.ndarray | None = None  # local NED origin in the world
        self._now_s = now_s

    # ------------------------------------------------------------------ inputs
    def fuse_vision(
        self,
        now_s: float,
        pose_frame: str,
        pos_ned_m: tuple[float, float, float],
        true_pos_enu_m: np.ndarray,
    ) -> None:
        """A vision pose the dialect's receiver accepted, in ``pose_frame`` "ned" or "frd"."""
        self.vision_t_s = now_s
        self.vision_frame = pose_frame
        self.vision_count += 1
        if self.local_offset_enu_m is None and self.config.ev_pos:
            e = ned_to_enu(pos_ned_m)
            self.local_offset_enu_m = np.asarray(true_pos_enu_m, dtype=float) - np.asarray(e)

    def set_origin(self, origin: GeodeticOrigin) -> None:
        self.origin = origin

    def local_ned_m(
        self, pos_enu_m: np.ndarray | tuple[float, float, float]
    ) -> tuple[float, float, float]:
        """A world (ENU) position in the filter's local NED frame."""
        off = self.start_enu_m if self.local_offset_enu_m is None else self.local_offset_enu_m
        d = np.asarray(pos_enu_m, dtype=float) - off
        return (float(d[1]), float(d[0]), float(-d[2]))

    def world_enu_m(self, pos_ned_m: tuple[float, float, float]) -> tuple[float, float, float]:
        off = self.start_enu_m if self.local_offset_enu_m is None else self.local_offset_enu_m
        e = ned_to_enu(pos_ned_m)
        return (e[0] + float(off[0]), e[1] + float(off[1]), e[2] + float(off[2]))

    def geodetic(self, pos_enu_m: np.ndarray) -> tuple[float, float, float] | None:
        """(lat, lon, alt AMSL) of a world position, None without an origin."""
        if self.origin is None:
            return None
        n, e, d = self.local_ned_m(pos_enu_m)
        lat, lon = self.origin.lat_lon_deg(n, e)
        return lat, lon, self.origin.alt_amsl_m - d

    # ------------------------------------------------------------------ state
    def vision_fresh(self, now_s: float | None = None) -> bool:
        t = self._now_s if now_s is None else now_s
        return self.vision_t_s is not None and t - self.vision_t_s <= self.config.ev_timeout_s

    @property
    def tilt_aligned(self) -> bool:
        return self._now_s - self.boot_s >= TILT_ALIGN_S

    def step(self, now_s: float, true_pos_enu_m: np.ndarray) -> None:
        self._now_s = now_s
        c = self.config
        if not self.tilt_aligned:
            return
        vision = self.vision_fresh(now_s)
        if c.ev_yaw and vision:
            if not self.heading_valid:
                self.yaw_align = not (c.frd_pose_clears_yaw_align and self.vision_frame == "frd")
            self.heading_valid = True
        elif c.mag_yaw and self.gps_fix:  # outdoors the compass is usable
            self.heading_valid = self.yaw_align = True
        aiding = None
        if c.ev_pos and vision and self.heading_valid:
            ned_ok = self.vision_frame != "ned" or self.yaw_align or not c.frd_pose_clears_yaw_align
            frd_ok = self.vision_frame != "frd" or c.ev_yaw
            if ned_ok and frd_ok:
                aiding = "vision"
        if aiding is None and c.gps_pos and self.gps_fix and self.heading_valid:
            aiding = "gps"
            if self.origin is None:  # the first fix sets the origin where the vehicle is
                here = np.asarray(true_pos_enu_m, dtype=float)
                d = here - self.start_enu_m
                lat, lon = self.true_origin.lat_lon_deg(float(d[1]), float(d[0]))
                self.origin = GeodeticOrigin(lat, lon, self.true_origin.alt_amsl_m + float(d[2]))
                self.local_offset_enu_m = here
        self.aiding = aiding
        if aiding is not None:
            self.last_aid_s = now_s

    @property
    def attitude_valid(self) -> bool:
        return self.tilt_aligned

    @property
    def local_xy_valid(self) -> bool:
        return (
            self.last_aid_s is not None
            and self._now_s - self.last_aid_s <= self.config.no_aid_timeout_s
        )

    @property
    def local_z_valid(self) -> bool:
        return self.tilt_aligned

    @property
    def global_valid(self) -> bool:
        if self.origin is None or not self.local_xy_valid:
            return False
        return self.yaw_align or not self.config.global_needs_yaw_align
