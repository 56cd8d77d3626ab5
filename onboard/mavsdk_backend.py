"""An alternative autopilot backend over MAVSDK 4 (``mavsdk.asyncio``, the native library).

Design decisions:

* MAVSDK's asyncio API runs on its own event loop in a background thread; the synchronous
  :class:`onboard.backend.FlightBackend` verbs submit coroutines to it and wait for them
  (``asyncio.run_coroutine_threadsafe``). Setpoints are submitted without waiting, so the
  control loop never blocks on MAVSDK.
* A poller coroutine refreshes a telemetry snapshot (armed, flight mode, position and
  velocity NED, landed state, health) at 20 Hz; every wait reads that snapshot and is
  timed on the injected clock, like the pymavlink backend.
* Modes are confirmed from the flight mode MAVSDK decodes from the heartbeat, not from
  ``Offboard.is_active`` (MAVSDK's own flag only says that it *asked* for offboard).
* Take-off uses ``Action.set_takeoff_altitude`` (which writes PX4's ``MIS_TAKEOFF_ALT``) +
  ``Action.takeoff``; land ``Action.land``.
* The start sequence is the pymavlink backend's (:mod:`onboard.start_sequence`: streams,
  the estimator's flags, EKF origin, home), sent and read through MAVSDK's MavlinkDirect
  plugin (:class:`_DirectPort`), and vision goes out the same way, as the PX4 dialect's
  ODOMETRY (``Mocap.set_vision_position_estimate`` is VISION_POSITION_ESTIMATE without a
  velocity). JSON has no NaN: a NaN field is sent as ``null``, which libmav decodes as NaN.
* PX4 only. Its Action/Offboard/Telemetry plugins speak PX4's modes; on ArduPilot
  ``connect`` raises a :class:`onboard.backend.BackendError` saying to use the pymavlink
  backend.
* rhtl's own identity (:class:`onboard.identity.MavIdentity`) through
  ``Configuration.create_manual``, never MAVSDK's 245/190 ground-station default.
* MAVSDK's Python API does not expose MAVLink 2 signing; use the pymavlink backend for a
  signed link.
"""

from __future__ import annotations

import asyncio
import json
import logging
import math
import threading
from collections.abc import Callable, Coroutine
from concurrent.futures import Future
from dataclasses import replace
from types import SimpleNamespace
from typing import Any

from pymavlink.dialects.v20 import common as mavlink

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
from onboard.px4_dialect import Px4Dialect
from onboard.start_sequence import (
    DEFAULT_ORIGIN,
    GeoPoint,
    StartReport,
    StartSequence,
    message_interval_params,
)
from rhtl.clock import Clock
from rhtl.links import parse_link_url

log = logging.getLogger(__name__)

_MODE_NAMES = {
    "OFFBOARD": "OFFBOARD",
    "HOLD": "AUTO.LOITER",
    "TAKEOFF": "AUTO.TAKEOFF",
    "LAND": "AUTO.LAND",
}


_WATCHED = ("ESTIMATOR_STATUS", "GPS_GLOBAL_ORIGIN", "HOME_POSITION", "LOCAL_POSITION_NED",
            "STATUSTEXT")  # fmt: skip


def _json_fields(fields: dict[str, Any]) -> str:
    def clean(v: Any) -> Any:
        if isinstance(v, float) and math.isnan(v):
            return None
        if isinstance(v, list):
            return [clean(x) for x in v]
        return v

    return json.dumps({k: clean(v) for k, v in fields.items()})


class _DirectPort:
    """The :class:`onboard.start_sequence.Port` of a MAVSDK system, over MavlinkDirect."""

    def __init__(self, backend: MavsdkBackend, direct: Any, identity: MavIdentity) -> None:
        self.clock = backend.clock
        self.target = (1, 1)
        self._backend = backend
        self._direct = direct
        self._identity = identity
        self._latest: dict[str, tuple[Any, float]] = {}
        self._texts: list[str] = []
        self._lock = threading.Lock()

    def on_message(self, msg: Any) -> None:
        fields = SimpleNamespace(**json.loads(msg.fields_json))
        with self._lock:
            self._latest[msg.message_name] = (fields, self.clock.now_s())
            if msg.message_name == "STATUSTEXT":
                self._texts = [*self._texts[-15:], str(getattr(fields, "text", ""))]

    def latest(self, kind: str, max_age_s: float = math.inf) -> Any:
        with self._lock:
            got = self._latest.get(kind)
        if got is None or self.clock.now_s() - got[1] > max_age_s:
            return None
        return got[0]

    def last_texts(self, n: int = 3) -> list[str]:
        with self._lock:
            return self._texts[-n:]

    def _message(self, name: str, fields: dict[str, Any]) -> Any:
        from mavsdk.plugins.mavlink_direct import MavlinkMessage

        i = self._identity
        return MavlinkMessage(name, i.sysid, i.compid, *self.target, _json_fields(fields))

    def send_named(self, name: str, fields: dict[str, Any]) -> None:
        self._backend._fire(self._direct.send_message(self._message(name, fields)))

    def command_result(
        self, command: int, params: tuple[float, ...], timeout_s: float = 3.0
    ) -> int | None:
        p = (list(params) + [0.0] * 7)[:7]
        fields = {"target_system": self.target[0], "target_component": self.target[1],
                  "command": command, "confirmation": 0,
                  **{f"param{i + 1}": float(v) for i, v in enumerate(p)}}  # fmt: skip
        try:
            ack = self._backend._run(
                self._direct.send_command(self._message("COMMAND_LONG", fields)),
                f"command {command}",
            )
        except BackendError:
            return None
        doc = json.loads(ack.fields_json or "{}")
        return int(doc["result"]) if "result" in doc else None

    def request_interval(self, kind: str, rate_hz: float) -> int | None:
        return self.command_result(
            mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, message_interval_params(kind, rate_hz)
        )


class MavsdkBackend:
    """:class:`onboard.backend.FlightBackend` over MAVSDK 4's asyncio API (PX4 only)."""

    def __init__(
        self,
        url: str,
        clock: Clock,
        call_timeout_s: float = 10.0,
        identity: MavIdentity = DEFAULT_IDENTITY,
        origin: GeoPoint = DEFAULT_ORIGIN,
    ) -> None:
        self.spec = parse_link_url(url)
        self.clock = clock
        self.call_timeout_s = call_timeout_s
        self.identity = identity
        self.origin = origin
        self.dialect: AutopilotDialect = Px4Dialect()
        self.start_report: StartReport | None = None
        self._port: _DirectPort | None = None
        self._loop = asyncio.new_event_loop()
        self._thread = threading.Thread(
            target=self._loop.run_forever, name="mavsdk-loop", daemon=True
        )
        self._mavsdk: Any = None
        self._system: Any = None
        self._action: Any = None
        self._offboard: Any = None
        self._telemetry: Any = None
        self._snap = Telemetry(t_s=0.0, connected=False)
        self._lock = threading.Lock()
        self._poller: Future[None] | None = None
        self._stop = threading.Event()
        self._offboard_started = False
        self._pending: set[Future[Any]] = set()
        self._watchers: list[Future[None]] = []

    # ------------------------------------------------------------------ plumbing
    def _run(self, coro: Coroutine[Any, Any, Any], what: str) -> Any:
        fut = asyncio.run_coroutine_threadsafe(coro, self._loop)
        try:
            return fut.result(timeout=self.call_timeout_s)
        except TimeoutError:
            fut.cancel()
            raise BackendError(
                f"MAVSDK {what}: no answer within {self.call_timeout_s:.0f} s"
            ) from None
        except BackendError:
            raise
        except Exception as exc:  # MAVSDK raises its own error types per plugin
            raise BackendError(f"MAVSDK {what} failed: {exc}") from None

    def _fire(self, coro: Coroutine[Any, Any, Any]) -> None:
        fut = asyncio.run_coroutine_threadsafe(coro, self._loop)
        self._pending.add(fut)
        fut.add_done_callback(self._pending.discard)

    def _wait(self, pred: Callable[[Telemetry], bool], timeout_s: float, what: str) -> Telemetry:
        deadline = self.clock.now_s() + timeout_s
        while True:
            snap = self.telemetry()
            if pred(snap):
                return snap
            if self.clock.now_s() >= deadline:
                raise BackendError(f"timed out after {timeout_s:.1f} s waiting for {what}")
            self.clock.sleep(0.05)

    # ------------------------------------------------------------------ link
    def connect(self, timeout_s: float = 10.0) -> None:
        if self._system is not None:
            return
        from mavsdk.asyncio import Configuration, Mavsdk
        from mavsdk.asyncio.plugins.action import ActionAsync
        from mavsdk.asyncio.plugins.mavlink_direct import MavlinkDirectAsync
        from mavsdk.asyncio.plugins.offboard import OffboardAsync
        from mavsdk.asyncio.plugins.telemetry import TelemetryAsync

        self._thread.start()

        async def open_link() -> Any:
            i = self.identity
            config = Configuration.create_manual(i.sysid, i.compid, True)
            self._mavsdk = Mavsdk(config)
            await self._mavsdk.add_any_connection(self.spec.mavsdk_url())
            return await self._mavsdk.first_autopilot(timeout_s=timeout_s)

        # MAVSDK's discovery waits on wall time; allow for a slow simulated clock as well
        old = self.call_timeout_s
        self.call_timeout_s = max(old, timeout_s + 5.0)
        try:
            system = self._run(open_link(), f"connect to {self.spec}")
        finally:
            self.call_timeout_s = old
        if system is None:
            raise BackendError(f"no autopilot heartbeat on {self.spec} within {timeout_s:.0f} s")
        self._system = system
        self._action = ActionAsync(system)
        self._offboard = OffboardAsync(system)
        self._telemetry = TelemetryAsync(system)
        direct = MavlinkDirectAsync(system)
        self._port = _DirectPort(self, direct, self.identity)
        for name in _WATCHED:
            self._watchers.append(
                asyncio.run_coroutine_threadsafe(self._watch(direct, name), self._loop)
            )
        self._poller = asyncio.run_coroutine_threadsafe(self._poll(), self._loop)
        self._wait(lambda s: s.connected, timeout_s, f"telemetry from the autopilot on {self.spec}")
        if self._snap.autopilot != "px4":
            raise BackendError(
                f"the MAVSDK backend flies PX4 only (its plugins speak PX4's modes); the autopilot "
                f"on {self.spec} is {self._snap.autopilot}: use --backend pymavlink"
            )

    async def _watch(self, direct: Any, name: str) -> None:
        port = self._port
        assert port is not None
        try:
            async for msg in direct.subscribe_message(name):
                if self._stop.is_set():
                    return
                port.on_message(msg)
        except Exception as exc:  # the link is closing
            log.debug("mavsdk watch %s: %s", name, exc)

    async def _poll(self) -> None:
        tel = self._telemetry
        while not self._stop.is_set():
            try:
                armed = await tel.armed()
                mode = (await tel.flight_mode()).name
                pv = await tel.position_velocity_ned()
                landed = (await tel.landed_state()).name
                health = await tel.health()
                connected = bool(await self._system.is_connected())
                ap = (await self._system.autopilot_type()).name.upper()
            except Exception as exc:  # a telemetry value may not exist yet
                log.debug("mavsdk telemetry: %s", exc)
                await asyncio.sleep(0.05)
                continue
            t = self.clock.now_s()
            with self._lock:
                self._snap = Telemetry(
                    t_s=t,
                    connected=connected,
                    autopilot="px4"
                    if "PX4" in ap
                    else ("ardupilot" if "ARDU" in ap else "unknown"),
                    armed=bool(armed),
                    mode=_MODE_NAMES.get(mode, mode),
                    offboard=mode == "OFFBOARD",
                    landed=None if landed == "UNKNOWN" else landed == "ON_GROUND",
                    pos_ned_m=(pv.position.north_m, pv.position.east_m, pv.position.down_m),
                    vel_ned_mps=(pv.velocity.north_m_s, pv.velocity.east_m_s, pv.velocity.down_m_s),
                    sensors_healthy=bool(health.is_local_position_ok and health.is_armable),
                    last_heartbeat_s=t if connected else self._snap.last_heartbeat_s,
                )
            await asyncio.sleep(0.05)

    def close(self) -> None:
        self._stop.set()
        for w in self._watchers:
            w.cancel()
        if self._poller is not None:
            try:
                self._poller.result(timeout=2.0)
            except Exception as exc:  # cancelled or failed while closing: nothing to report
                log.debug("mavsdk poller: %s", exc)
        if self._mavsdk is not None:
            self._loop.call_soon_threadsafe(self._mavsdk.destroy)
            self._mavsdk = None
        if self._thread.is_alive():
            self._loop.call_soon_threadsafe(self._loop.stop)
            self._thread.join(timeout=2.0)

    # ------------------------------------------------------------------ verbs
    def telemetry(self) -> Telemetry:
        with self._lock:
            return replace(self._snap, t_s=self.clock.now_s())

    def wait_ready(
        self, health: HealthRequirement = DEFAULT_HEALTH, timeout_s: float = 20.0
    ) -> Telemetry:
        self.connect(timeout_s)
        assert self._port is not None
        self.start_report = StartSequence(self._port, self.dialect, self.origin).run(
            health, timeout_s
        )
        return self.telemetry()

    def arm(self, timeout_s: float = 5.0) -> None:
        self._run(self._action.arm(), "arm")
        self._wait(lambda s: s.armed, timeout_s, "armed")

    def disarm(self, timeout_s: float = 5.0) -> None:
        if not self.telemetry().armed:
            return
        self._run(self._action.disarm(), "disarm")
        self._wait(lambda s: not s.armed, timeout_s, "disarmed")

    def take_off(self, altitude_m: float, timeout_s: float = 20.0) -> None:
        self._run(self._action.set_takeoff_altitude(float(altitude_m)), "set_takeoff_altitude")
        self._run(self._action.takeoff(), "takeoff")
        self._wait(
            lambda s: s.pos_ned_m is not None and -s.pos_ned_m[2] >= altitude_m - 0.12,
            timeout_s, f"the vehicle to climb to {altitude_m:.2f} m",
        )  # fmt: skip

    def set_velocity(self, vel_ned_mps: Vec3, yaw_ned_rad: float) -> None:
        from mavsdk.asyncio.plugins.offboard import VelocityNedYaw

        vn, ve, vd = (float(v) for v in vel_ned_mps)
        self._fire(
            self._offboard.set_velocity_ned(VelocityNedYaw(vn, ve, vd, math.degrees(yaw_ned_rad)))
        )

    def start_offboard(self, timeout_s: float = 5.0) -> None:
        self._run(self._offboard.start(), "offboard start")
        self._offboard_started = True
        self._wait(lambda s: s.offboard, timeout_s, "the heartbeat to report OFFBOARD")

    def set_mode(self, mode: str, timeout_s: float = 5.0) -> None:
        if mode == "OFFBOARD":
            self.start_offboard(timeout_s)
        elif mode in ("AUTO.LAND", "LAND"):
            self._run(self._action.land(), "land")
        elif mode in ("AUTO.LOITER", "HOLD"):
            self._run(self._action.hold(), "hold")
        else:
            raise BackendError(
                f"mode {mode!r} is not available through MAVSDK's Action/Offboard plugins"
            )

    def land(self, timeout_s: float = 30.0) -> None:
        self._run(self._action.land(), "land")
        self._wait(lambda s: (not s.armed) or s.landed is True, timeout_s, "the vehicle to land")
        disarm_after_landing(self.disarm, self.clock)

    def send_vision_pose(self, pose: VisionPose) -> None:
        if self._port is None or pose.vel_ned_mps is None:
            return
        self._port.send_named("ODOMETRY", self.dialect.odometry(pose))
