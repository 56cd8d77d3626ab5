"""The default autopilot backend: MAVLink 2 over pymavlink, for PX4 and ArduPilot.

Design decisions:

* Transport, identity, signing, trust and acknowledgements are :class:`onboard.mavlink_port.MavlinkPort`'s;
  everything the two firmwares do differently is the :class:`onboard.dialect.AutopilotDialect`
  chosen from the first trusted heartbeat; this class only sequences the verbs.
* ``wait_ready`` runs the start sequence (:mod:`onboard.start_sequence`): streams requested,
  the autopilot's estimator reporting a local position, EKF origin and home set and echoed.
* Modes and arming are confirmed from the heartbeat — a *signed* one when signing is on —
  never from a COMMAND_ACK alone.
* Take-off: ArduPilot arms in GUIDED and takes param7 as the height above home; PX4 arms in
  Hold and takes param7 as AMSL (home altitude from HOME_POSITION). A climb past the
  requested altitude (PX4 raises a take-off below ``MIS_TAKEOFF_ALT`` to it) is refused:
  the backend raises and the flight interface lands.
* Velocity setpoints: SET_POSITION_TARGET_LOCAL_NED, frame LOCAL_NED (both firmwares accept
  it), type_mask 2503 (velocity + yaw).
* Vision: ODOMETRY only, in the dialect's frames (PX4 LOCAL_NED/BODY_FRD, ArduPilot
  LOCAL_FRD/BODY_FRD), ``estimator_type`` VISION; a pose without a velocity yet is skipped.
* Signing (MAVLink 2): ``signing_key`` is 32 raw bytes, 64 hex digits, or a passphrase
  hashed with SHA-256 (as MAVProxy's ``signing setup`` does); the key gets onto the
  autopilot with ``rhtl signing setup`` (:mod:`onboard.signing_setup`).
"""

from __future__ import annotations

import contextlib
import hashlib
import logging
import math
from collections.abc import Callable

from pymavlink.dialects.v20 import common as mavlink2

from onboard.backend import (
    DEFAULT_HEALTH,
    BackendError,
    HealthRequirement,
    Telemetry,
    Vec3,
    VisionPose,
    disarm_after_landing,
)
from onboard.dialect import AutopilotDialect
from onboard.identity import DEFAULT_IDENTITY, MavIdentity
from onboard.mavlink_port import MavlinkPort, result_name
from onboard.start_sequence import DEFAULT_ORIGIN, GeoPoint, StartReport, StartSequence
from rhtl.clock import Clock

log = logging.getLogger(__name__)

TYPE_MASK_VELOCITY_YAW = 2503
TAKEOFF_OVERSHOOT_M = 0.3
TAKEOFF_SETTLED_MPS = 0.15


def signing_key_bytes(key: str | bytes) -> bytes:
    """A 32-byte MAVLink 2 secret from raw bytes, 64 hex digits or a passphrase."""
    if isinstance(key, bytes):
        if len(key) != 32:
            raise ValueError(f"signing key: expected 32 bytes, got {len(key)}")
        return key
    text = key.strip()
    if len(text) == 64:
        try:
            return bytes.fromhex(text)
        except ValueError:
            pass
    if not text:
        raise ValueError("signing key: expected 64 hex digits or a non-empty passphrase")
    return hashlib.sha256(text.encode("utf-8")).digest()


class MavlinkBackend:
    """:class:`onboard.backend.FlightBackend` over pymavlink."""

    def __init__(
        self,
        url: str,
        clock: Clock,
        signing_key: str | bytes | None = None,
        tlog_path: str | None = None,
        identity: MavIdentity = DEFAULT_IDENTITY,
        origin: GeoPoint = DEFAULT_ORIGIN,
    ) -> None:
        key = signing_key_bytes(signing_key) if signing_key is not None else None
        self.port = MavlinkPort(url, clock, identity, key, tlog_path)
        self.spec = self.port.spec
        self.clock = clock
        self.origin = origin
        self.start_report: StartReport | None = None

    # ------------------------------------------------------------------ link
    def connect(self, timeout_s: float = 10.0) -> None:
        if self.port.dialect is None or not self.port.connected():
            self.port.connect(timeout_s)

    def close(self) -> None:
        self.port.close()

    @property
    def autopilot(self) -> str:
        d = self.port.dialect
        return "unknown" if d is None else d.name

    @property
    def dialect(self) -> AutopilotDialect:
        d = self.port.dialect
        if d is None:
            raise BackendError("not connected to an autopilot yet")
        return d

    @property
    def rx_count(self) -> int:
        return self.port.rx_count

    @property
    def tx_count(self) -> int:
        return self.port.tx_count

    # ------------------------------------------------------------------ state
    def _mode_name(self) -> str:
        hb = self.port.heartbeat()
        if hb is None or self.port.dialect is None:
            return "UNKNOWN"
        return self.port.dialect.mode_name(int(hb[0].custom_mode))

    def _armed(self) -> bool:
        hb = self.port.heartbeat()
        return bool(hb is not None and hb[0].base_mode & mavlink2.MAV_MODE_FLAG_SAFETY_ARMED)

    def _height_m(self) -> float | None:
        lp = self.port.latest("LOCAL_POSITION_NED")
        return None if lp is None else -float(lp.z)

    def telemetry(self) -> Telemetry:
        port = self.port
        hb = port.heartbeat()
        lp = port.latest("LOCAL_POSITION_NED")
        ext = port.latest("EXTENDED_SYS_STATE")
        sst = port.latest("SYS_STATUS")
        landed = None
        if ext is not None and ext.landed_state != 0:
            landed = ext.landed_state == mavlink2.MAV_LANDED_STATE_ON_GROUND
        healthy = None
        if sst is not None:
            wanted = sst.onboard_control_sensors_present & sst.onboard_control_sensors_enabled
            healthy = (wanted & ~sst.onboard_control_sensors_health) == 0
        mode = self._mode_name()
        d = port.dialect
        return Telemetry(
            t_s=self.clock.now_s(),
            connected=port.connected(),
            autopilot=self.autopilot,
            armed=self._armed(),
            mode=mode,
            offboard=d is not None and mode == d.offboard_mode,
            landed=landed,
            pos_ned_m=None if lp is None else (float(lp.x), float(lp.y), float(lp.z)),
            vel_ned_mps=None if lp is None else (float(lp.vx), float(lp.vy), float(lp.vz)),
            sensors_healthy=healthy,
            last_heartbeat_s=None if hb is None else hb[1],
            status_texts=tuple(port.last_texts(8)),
            last_message_s=port.last_message_s(),
            rtt_s=port.rtt_s(),
        )

    def wait_ready(
        self, health: HealthRequirement = DEFAULT_HEALTH, timeout_s: float = 20.0
    ) -> Telemetry:
        self.connect(timeout_s)
        seq = StartSequence(self.port, self.dialect, self.origin)
        self.start_report = seq.run(health, timeout_s)
        return self.telemetry()

    # ------------------------------------------------------------------ commands
    def _wait(self, pred: Callable[[], bool], timeout_s: float, what: str) -> None:
        self.port.wait(pred, timeout_s, what)

    def _confirmed_command(
        self,
        command: int,
        params: tuple[float, ...],
        what: str,
        done: Callable[[], bool],
        shows: str,
        timeout_s: float,
    ) -> None:
        """Send ``command`` and wait until the heartbeat ``shows`` it (``done()``). Refused:
        :class:`BackendError` naming the MAV_RESULT and the autopilot's last text. Every ACK
        lost (three tries; at 20 % loss each way one try in three loses its ACK): the
        heartbeat decides, as it does for the result of an accepted command (issue 13: an ARM
        whose ACK was lost left the vehicle armed as the runner exited; a mode change whose
        ACK was lost aborted a flight that had changed mode)."""
        result = self.port.command_result(command, params)
        if result is None:
            log.warning("%s: no COMMAND_ACK after 3 tries; asking the heartbeat", what)
            try:
                self._wait(done, timeout_s, f"the heartbeat to report {shows}")
            except BackendError:
                raise BackendError(
                    f"{what}: no COMMAND_ACK after 3 tries and the heartbeat does not report "
                    f"{shows}"
                ) from None
            log.warning("%s: ACK lost, %s confirmed from the heartbeat", what, shows)
            return
        if result != mavlink2.MAV_RESULT_ACCEPTED:
            texts = self.port.last_texts(1)
            why = f" ({texts[0]})" if texts else ""
            raise BackendError(f"{what} refused by the autopilot: {result_name(result)}{why}")
        self._wait(done, timeout_s, f"the heartbeat to report {shows}")

    def set_mode(self, mode: str, timeout_s: float = 5.0) -> None:
        d = self.dialect
        try:
            params = d.set_mode_params(mode)
        except KeyError:
            raise BackendError(
                f"unknown {d.name} mode {mode!r} (known: {', '.join(d.modes())})"
            ) from None
        self._confirmed_command(
            mavlink2.MAV_CMD_DO_SET_MODE, params, f"DO_SET_MODE {mode}",
            lambda: self._mode_name() == mode, f"mode {mode}", timeout_s,
        )  # fmt: skip

    def arm(self, timeout_s: float = 5.0) -> None:
        mode = self.dialect.arm_mode()
        if mode is not None and self._mode_name() != mode:
            self.set_mode(mode, timeout_s)
        self._confirmed_command(
            mavlink2.MAV_CMD_COMPONENT_ARM_DISARM, (1.0,), "ARM", self._armed, "armed", timeout_s
        )

    def disarm(self, timeout_s: float = 5.0) -> None:
        if not self._armed():
            return
        self._confirmed_command(
            mavlink2.MAV_CMD_COMPONENT_ARM_DISARM, (0.0,), "DISARM",
            lambda: not self._armed(), "disarmed", timeout_s,
        )  # fmt: skip

    def take_off(self, altitude_m: float, timeout_s: float = 20.0) -> None:
        home = self.port.latest("HOME_POSITION")
        home_alt = None if home is None else home.altitude / 1000.0
        param7 = self.dialect.takeoff_param7(altitude_m, home_alt)
        nan = math.nan
        self.port.command(
            mavlink2.MAV_CMD_NAV_TAKEOFF, (0.0, 0.0, 0.0, nan, nan, nan, param7), what="NAV_TAKEOFF"
        )
        too_high = altitude_m + TAKEOFF_OVERSHOOT_M
        peak = [0.0]

        def height() -> float | None:
            h = self._height_m()
            if h is not None:
                peak[0] = max(peak[0], h)
            return h

        def overshoot() -> BackendError:
            return BackendError(
                f"the vehicle climbs past {too_high:.2f} m on a take-off to {altitude_m:.2f} m "
                "(PX4: MIS_TAKEOFF_ALT above the mission altitude? rhtl preflight)"
            )

        def high_enough() -> bool:
            h = height()
            return h is not None and (h >= altitude_m - 0.12 or peak[0] > too_high)

        self._wait(high_enough, timeout_s, f"the vehicle to climb to {altitude_m:.2f} m")

        def settled() -> bool:  # the climb may carry on a little: it must stop under the limit
            height()
            lp = self.port.latest("LOCAL_POSITION_NED")
            return peak[0] > too_high or (
                lp is not None and abs(float(lp.vz)) < TAKEOFF_SETTLED_MPS
            )

        with contextlib.suppress(BackendError):  # still climbing slowly after 1 s: go on
            self._wait(settled, 1.0, "the climb to stop")
        if peak[0] > too_high:
            raise overshoot()

    def start_offboard(self, timeout_s: float = 5.0) -> None:
        mode = self.dialect.offboard_mode
        if self._mode_name() != mode:
            self.set_mode(mode, timeout_s)

    def land(self, timeout_s: float = 30.0) -> None:
        mode = self.dialect.land_mode()
        if mode is not None:
            self.set_mode(mode)
        else:
            nan = math.nan
            self.port.command(
                mavlink2.MAV_CMD_NAV_LAND, (0.0, 0.0, 0.0, nan, nan, nan, nan), what="NAV_LAND"
            )

        def on_ground() -> bool:
            if not self._armed():
                return True
            ext = self.port.latest("EXTENDED_SYS_STATE")
            if ext is not None:  # the autopilot says when it has landed
                return bool(ext.landed_state == mavlink2.MAV_LANDED_STATE_ON_GROUND)
            lp = self.port.latest("LOCAL_POSITION_NED")
            return lp is not None and -lp.z < 0.05 and abs(lp.vz) < 0.05

        self._wait(on_ground, timeout_s, "the vehicle to land")
        disarm_after_landing(self.disarm, self.clock)

    def set_velocity(self, vel_ned_mps: Vec3, yaw_ned_rad: float) -> None:
        vn, ve, vd = (float(v) for v in vel_ned_mps)
        self.port.send(
            mavlink2.MAVLink_set_position_target_local_ned_message(
                int(self.clock.now_s() * 1000) & 0xFFFFFFFF, *self.port.target, mavlink2.MAV_FRAME_LOCAL_NED,
                TYPE_MASK_VELOCITY_YAW, 0.0, 0.0, 0.0, vn, ve, vd, 0.0, 0.0, 0.0, float(yaw_ned_rad), 0.0,
            )
        )  # fmt: skip

    def send_vision_pose(self, pose: VisionPose) -> None:
        d = self.port.dialect
        if d is None or pose.vel_ned_mps is None:
            return
        self.port.send_named("ODOMETRY", d.odometry(pose))
