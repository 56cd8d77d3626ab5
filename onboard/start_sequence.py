"""The start sequence of a mocap-only flight, the same for every backend and both autopilots.

Run after the first heartbeat, with motion capture already being forwarded as vision:

1. **Streams.** Ask for every message the flight depends on (MAV_CMD_SET_MESSAGE_INTERVAL,
   the dialect's ``streams_hz``); ArduPilot streams nothing by default (``SRn_*`` = 0) and
   PX4 sends LOCAL_POSITION_NED only once it is valid, so nothing is assumed. A refused
   *required* stream stops the start.
2. **Estimator.** Wait until the autopilot's own estimator says it has a local position:
   the ESTIMATOR_STATUS (PX4) or EKF_STATUS_REPORT (ArduPilot) flags attitude, horizontal
   and vertical velocity, local horizontal and vertical position set and no constant-position
   mode. This replaces "every SYS_STATUS sensor healthy", which indoors never holds (a GNSS
   receiver without a fix, a disturbed compass) and says nothing about the position.
3. **EKF origin.** Without GNSS nobody sets one, and without it PX4 has no global position
   (no Hold, so no arming in its boot mode, no Return) and ArduPilot cannot take off in
   GUIDED (``ModeGuided::do_user_takeoff_start``) nor send LOCAL_POSITION_NED. Send
   SET_GPS_GLOBAL_ORIGIN (once a second) until GPS_GLOBAL_ORIGIN comes back; an origin the
   autopilot already has is kept.
4. **Home.** Both set it by themselves once the origin exists (PX4 ``HomePosition::update``,
   ArduPilot ``Copter::update_home_from_EKF``); if HOME_POSITION does not arrive,
   MAV_CMD_DO_SET_HOME (current position) asks for it.
5. **Global and local position.** The global-position flag and a fresh LOCAL_POSITION_NED.

Every step is timed on the injected clock; a time-out names the step, what was missing, and
the autopilot's last STATUSTEXTs.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field
from typing import Any, Protocol

from pymavlink.dialects.v20 import common as mavlink

from onboard.backend import BackendError, HealthRequirement
from onboard.dialect import EST_POS_HORIZ_ABS, AutopilotDialect, estimator_missing
from rhtl.clock import Clock

log = logging.getLogger(__name__)

ORIGIN_RETRY_S = 1.0
HOME_REQUEST_S = 0.25
HOME_GRACE_S = 2.0


@dataclass(frozen=True)
class GeoPoint:
    """Where the EKF origin is put (the motion-capture frame is not geo-referenced, so any
    plausible point will do); the default is the paper's lab at Boston University."""

    lat_deg: float = 42.3505
    lon_deg: float = -71.1054
    alt_amsl_m: float = 10.0


DEFAULT_ORIGIN = GeoPoint()


def message_interval_params(kind: str, rate_hz: float) -> tuple[float, float, float]:
    """MAV_CMD_SET_MESSAGE_INTERVAL param1..3 for message ``kind`` at ``rate_hz`` (0: stop)."""
    msg_id = getattr(mavlink, f"MAVLINK_MSG_ID_{kind}")
    return float(msg_id), (-1.0 if rate_hz <= 0 else 1e6 / rate_hz), 0.0


class Port(Protocol):
    """The part of a MAVLink link the start sequence uses (:class:`onboard.mavlink_port.MavlinkPort`
    or the MAVSDK backend's MavlinkDirect port)."""

    clock: Clock
    target: tuple[int, int]

    def latest(self, kind: str, max_age_s: float = math.inf) -> Any: ...

    def send_named(self, name: str, fields: dict[str, Any]) -> None: ...

    def command_result(
        self, command: int, params: tuple[float, ...], timeout_s: float = 3.0
    ) -> int | None: ...

    def request_interval(self, kind: str, rate_hz: float) -> int | None: ...

    def last_texts(self, n: int = 3) -> list[str]: ...


@dataclass
class StartReport:
    """What the start sequence did, with clock times (s) from its beginning."""

    intervals: dict[str, int | None] = field(default_factory=dict)
    steps_s: dict[str, float] = field(default_factory=dict)
    origin_sent: bool = False
    home_commanded: bool = False


class StartSequence:
    def __init__(
        self, port: Port, dialect: AutopilotDialect, origin: GeoPoint = DEFAULT_ORIGIN
    ) -> None:
        self.port = port
        self.dialect = dialect
        self.origin = origin
        self.report = StartReport()

    def _poll(self, ready: Any, timeout_s: float, what: str, on_idle: Any = None) -> None:
        clock = self.port.clock
        t0 = clock.now_s()
        while True:
            problem = ready()
            if problem is None:
                return
            if clock.now_s() - t0 >= timeout_s:
                texts = self.port.last_texts(3)
                raise BackendError(
                    f"timed out after {timeout_s:.1f} s waiting for {what}: {problem}"
                    + (f"; autopilot says {texts}" if texts else "")
                )
            if on_idle is not None:
                on_idle(clock.now_s() - t0)
            clock.sleep(0.05)

    def request_streams(self) -> None:
        for kind, hz in self.dialect.streams_hz.items():
            result = self.port.request_interval(kind, hz)
            self.report.intervals[kind] = result
            if result != mavlink.MAV_RESULT_ACCEPTED and kind in self.dialect.required_streams:
                from onboard.mavlink_port import result_name

                why = "no answer" if result is None else result_name(result)
                raise BackendError(f"SET_MESSAGE_INTERVAL {kind} ({hz:g} Hz) refused: {why}")
            if result != mavlink.MAV_RESULT_ACCEPTED:
                log.info("stream %s at %g Hz not granted (%s)", kind, hz, result)

    def _estimator_problem(self) -> str | None:
        st = self.port.latest(self.dialect.status_message, max_age_s=3.0)
        if st is None:
            return f"no {self.dialect.status_message}"
        missing = estimator_missing(int(st.flags))
        return None if not missing else "no " + ", ".join(missing)

    def run(self, health: HealthRequirement, timeout_s: float) -> StartReport:
        clock = self.port.clock
        t0 = clock.now_s()
        steps = self.report.steps_s
        self.request_streams()
        steps["streams"] = clock.now_s() - t0
        if health.local_position:
            self._poll(
                self._estimator_problem, timeout_s,
                "the autopilot's estimator to report a local position (is vision arriving and "
                "fused? rhtl preflight checks the parameters)",
            )  # fmt: skip
            steps["estimator"] = clock.now_s() - t0
        if health.origin:
            self._set_origin(timeout_s)
            steps["origin"] = clock.now_s() - t0
            self._set_home(timeout_s)
            steps["home"] = clock.now_s() - t0
            self._poll(
                lambda: None
                if (st := self.port.latest(self.dialect.status_message, 3.0)) is not None
                and int(st.flags) & EST_POS_HORIZ_ABS
                else "no global position flag",
                timeout_s, "a global position after the origin",
            )  # fmt: skip
            steps["global_position"] = clock.now_s() - t0
        if health.local_position:
            self._poll(
                lambda: None
                if self.port.latest("LOCAL_POSITION_NED", max_age_s=1.0) is not None
                else "no LOCAL_POSITION_NED in the last second",
                timeout_s, "LOCAL_POSITION_NED",
            )  # fmt: skip
            steps["local_position"] = clock.now_s() - t0
        return self.report

    def _set_origin(self, timeout_s: float) -> None:
        if self.port.latest("GPS_GLOBAL_ORIGIN") is not None:
            return  # the autopilot has one (GNSS, or a previous run): keep it
        o = self.origin
        sent_at = [-math.inf]

        def send(elapsed_s: float) -> None:
            if elapsed_s - sent_at[0] >= ORIGIN_RETRY_S:
                sent_at[0] = elapsed_s
                self.port.send_named(
                    "SET_GPS_GLOBAL_ORIGIN",
                    {"target_system": self.port.target[0], "latitude": round(o.lat_deg * 1e7),
                     "longitude": round(o.lon_deg * 1e7), "altitude": round(o.alt_amsl_m * 1000),
                     "time_usec": 0},
                )  # fmt: skip
                self.report.origin_sent = True

        send(0.0)
        self._poll(
            lambda: None if self.port.latest("GPS_GLOBAL_ORIGIN") is not None else "no GPS_GLOBAL_ORIGIN",
            timeout_s, "the autopilot to confirm the EKF origin (GPS_GLOBAL_ORIGIN)", on_idle=send,
        )  # fmt: skip

    def _set_home(self, timeout_s: float) -> None:
        asked_at = [0.0]
        requested_at = [-math.inf]

        def ask(elapsed_s: float) -> None:
            if elapsed_s - requested_at[0] >= HOME_REQUEST_S:
                # the home appears with the global position; its stream may be 1 Hz or none
                requested_at[0] = elapsed_s
                self.port.send_named(
                    "COMMAND_LONG",
                    {"target_system": self.port.target[0], "target_component": self.port.target[1],
                     "command": mavlink.MAV_CMD_REQUEST_MESSAGE, "confirmation": 0,
                     "param1": float(mavlink.MAVLINK_MSG_ID_HOME_POSITION), "param2": 0.0,
                     "param3": 0.0, "param4": 0.0, "param5": 0.0, "param6": 0.0, "param7": 0.0},
                )  # fmt: skip
            if elapsed_s - asked_at[0] >= HOME_GRACE_S:
                asked_at[0] = elapsed_s
                self.report.home_commanded = True
                self.port.command_result(mavlink.MAV_CMD_DO_SET_HOME, (1.0,))

        self._poll(
            lambda: None if self.port.latest("HOME_POSITION") is not None else "no HOME_POSITION",
            timeout_s, "a home position (HOME_POSITION)", on_idle=ask,
        )  # fmt: skip
