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
* Take-off uses ``Action.set_takeoff_altitude`` + ``Action.takeoff`` (MAVSDK computes the
  AMSL altitude PX4 wants); land ``Action.land``. Vision goes out as
  ``Mocap.set_vision_position_estimate``.
* MAVSDK's Python API does not expose MAVLink 2 signing; use the pymavlink backend for a
  signed link.
"""

from __future__ import annotations

import asyncio
import logging
import math
import threading
from collections.abc import Callable, Coroutine
from concurrent.futures import Future
from dataclasses import replace
from typing import Any

from onboard.backend import (
    DEFAULT_HEALTH,
    BackendError,
    HealthRequirement,
    Telemetry,
    Vec3,
    VisionPose,
    disarm_after_landing,
)
from rhtl.clock import Clock
from rhtl.frames import quat_to_euler
from rhtl.links import parse_link_url

log = logging.getLogger(__name__)

_MODE_NAMES = {
    "OFFBOARD": "OFFBOARD",
    "HOLD": "AUTO.LOITER",
    "TAKEOFF": "AUTO.TAKEOFF",
    "LAND": "AUTO.LAND",
}


class MavsdkBackend:
    """:class:`onboard.backend.FlightBackend` over MAVSDK 4's asyncio API."""

    def __init__(self, url: str, clock: Clock, call_timeout_s: float = 10.0) -> None:
        self.spec = parse_link_url(url)
        self.clock = clock
        self.call_timeout_s = call_timeout_s
        self._loop = asyncio.new_event_loop()
        self._thread = threading.Thread(
            target=self._loop.run_forever, name="mavsdk-loop", daemon=True
        )
        self._mavsdk: Any = None
        self._system: Any = None
        self._action: Any = None
        self._offboard: Any = None
        self._telemetry: Any = None
        self._mocap: Any = None
        self._snap = Telemetry(t_s=0.0, connected=False)
        self._lock = threading.Lock()
        self._poller: Future[None] | None = None
        self._stop = threading.Event()
        self._offboard_started = False
        self._pending: set[Future[Any]] = set()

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
        from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
        from mavsdk.asyncio.plugins.action import ActionAsync
        from mavsdk.asyncio.plugins.mocap import MocapAsync
        from mavsdk.asyncio.plugins.offboard import OffboardAsync
        from mavsdk.asyncio.plugins.telemetry import TelemetryAsync

        self._thread.start()

        async def open_link() -> Any:
            config = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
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
        self._mocap = MocapAsync(system)
        self._poller = asyncio.run_coroutine_threadsafe(self._poll(), self._loop)
        self._wait(lambda s: s.connected, timeout_s, f"telemetry from the autopilot on {self.spec}")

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
        return self._wait(
            lambda s: s.connected and (not health.sensors_healthy or bool(s.sensors_healthy)),
            timeout_s, "autopilot health (local position ok and armable)",
        )  # fmt: skip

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
        from mavsdk.asyncio.plugins.mocap import (
            AngleBody,
            Covariance,
            PositionBody,
            VisionPositionEstimate,
        )

        roll, pitch, yaw = quat_to_euler(pose.quat_ned_frd_wxyz)
        est = VisionPositionEstimate(
            pose.t_usec, PositionBody(*map(float, pose.pos_ned_m)), AngleBody(roll, pitch, yaw),
            Covariance([math.nan]), pose.reset_counter,
        )  # fmt: skip
        self._fire(self._mocap.set_vision_position_estimate(est))
