"""Several quadrotors in one SITL world: ``rhtl sitl FLEET.toml``.

One :class:`~sitl.app.Simulation` per vehicle of the fleet (its own rigid body, autopilot,
MAVLink endpoint and system id, mocap rigid body ``rhtl/<name>/mocap/pose`` and camera
``rhtl/<name>/camera/frame``), stepped in lock-step on one clock over one shared floor.

Design decisions:

* **PX4's multi-instance convention.** Vehicle ``i`` (0-based, file order) sends its
  offboard/API link to UDP ``14540 + i`` and has system id ``i + 1``:
  ``ROMFS/px4fmu_common/init.d-posix/px4-rc.mavlink`` sets
  ``udp_offboard_port_remote=$((14540+px4_instance))`` (and 14549 for every instance
  above 9), ``init.d-posix/rcS`` ``param set MAV_SYS_ID $((px4_instance+1))``. The same
  rule is applied here through the parameter (``MAV_SYS_ID`` / ArduPilot's
  ``SYSID_THISMAV``) before boot, so the dialect's own routing rules use it. (A vehicle's
  ``link`` in the fleet file is for real flights; the SITL follows the convention.)
* **One world.** One clock (the first vehicle's session publishes ``rhtl/sim/clock`` and
  ``rhtl/sim/floor``), one floor that every vehicle's visits update (a request is
  serviced by whichever vehicle reaches it; ``after_visit`` fires on any vehicle's
  visit), and each camera renders the other vehicles in view as quadrotors (dark frame,
  rotor discs), not as a colour.
* **Contact is a collision.** Two vehicles whose rotor discs overlap (each rotor a disc of
  ``QUAD_ROTOR_M`` at the arm's end, placed with the body's attitude; discs closer than
  two radii horizontally and 0.1 m vertically) is recorded as a collision (time,
  vehicles, centre distance), logged
  as an error, and reported in ``{"op": "stats"}`` and ``{"op": "truth"}``; the minimum
  distance between any two vehicles over the run is kept too. The bodies are not pushed
  apart (the SITL has no contact dynamics): a collision means the run failed.
* It quacks like one :class:`~sitl.app.Simulation` for :func:`sitl.app.run` and
  :class:`sitl.app.Pacer` (``links``, ``service_mavlink``, ``step``, ``t_s``, ``options``).
"""

from __future__ import annotations

import dataclasses
import logging
import math
import threading
from typing import Any

import numpy as np
import zenoh

from rhtl.fleet import Fleet
from rhtl.frames import quat_to_matrix
from sitl.app import Pacer, Simulation, SitlOptions
from sitl.camera import QUAD_ARM_M, QUAD_ROTOR_M
from sitl.floor import Floor
from sitl.mavlink_link import MavlinkLink, UdpUrl

log = logging.getLogger(__name__)

PX4_API_PORT = 14540  # px4-rc.mavlink: udp_offboard_port_remote = 14540 + instance
PX4_API_PORT_LAST = 14549  # ... and 14549 for every instance above 9
REACH_M = QUAD_ARM_M + QUAD_ROTOR_M  # centre to the outer edge of a rotor disc


def rotor_centres_enu_m(pos_enu_m: Any, q_enu_flu_wxyz: Any) -> np.ndarray:
    """The four rotor centres (X frame, arms at ±45°) in ENU."""
    d = QUAD_ARM_M / math.sqrt(2.0)
    body = np.array([[d, d, 0.0], [d, -d, 0.0], [-d, d, 0.0], [-d, -d, 0.0]])
    return np.asarray(pos_enu_m, dtype=float) + body @ quat_to_matrix(q_enu_flu_wxyz).T


def discs_touch(a: np.ndarray, b: np.ndarray) -> bool:
    """Any rotor disc of one vehicle overlapping one of the other's (horizontally within
    two radii, vertically within 0.1 m)."""
    diff = a[:, None, :] - b[None, :, :]
    horiz = np.hypot(diff[..., 0], diff[..., 1])
    return bool(((horiz < 2 * QUAD_ROTOR_M) & (np.abs(diff[..., 2]) < 0.1)).any())


def api_port(instance: int) -> int:
    """PX4's offboard/API UDP port for SITL instance ``instance`` (px4-rc.mavlink)."""
    return PX4_API_PORT + instance if instance <= 9 else PX4_API_PORT_LAST


def sysid_param(autopilot: str) -> str:
    return "MAV_SYS_ID" if autopilot == "px4" else "SYSID_THISMAV"


def vehicle_options(
    fleet: Fleet, base: SitlOptions, mavlink_host: str = "127.0.0.1"
) -> list[SitlOptions]:
    """Each vehicle's options: its name, its MAVLink endpoint (udpout to ``api_port(i)``
    on ``mavlink_host``, or ``base.mavlink``'s port + i for a base other than PX4's 14540),
    its system id ``i + 1`` set as the firmware's parameter before boot, its own seed."""
    out = []
    for v in fleet.vehicles:
        b = base.mavlink
        port = api_port(v.index) if b.port == PX4_API_PORT else b.port + v.index
        mav = UdpUrl(b.mode, b.host if b.host else mavlink_host, port)
        line = ("fleet", v.index + 1, f"{sysid_param(base.autopilot)} {v.index + 1}")
        out.append(
            dataclasses.replace(
                base,
                mavlink=mav,
                vehicle_name=v.name,
                seed=base.seed + 101 * v.index,
                param_lines=(*base.param_lines, line),
            )
        )
    return out


@dataclasses.dataclass(frozen=True)
class Collision:
    t_s: float
    a: str
    b: str
    distance_m: float


class FleetSimulation:
    """Every vehicle of ``fleet`` in one world (see the module docstring)."""

    def __init__(self, fleet: Fleet, options: SitlOptions, session: zenoh.Session | None) -> None:
        self.fleet = fleet
        self.options = options
        self.floor = Floor(fleet.shared)
        self.sims: list[Simulation] = []
        self.names = fleet.names
        for i, (v, opts) in enumerate(
            zip(fleet.vehicles, vehicle_options(fleet, options), strict=True)
        ):
            if i > 0 and opts.gcs is not None:  # one GCS port, told apart by system id
                opts = dataclasses.replace(opts, gcs=options.gcs)
            self.sims.append(
                Simulation(v.mission, opts, session, floor=self.floor, world_publisher=i == 0)
            )
        self.collisions: list[Collision] = []
        self._in_contact: set[tuple[str, str]] = set()
        self.min_distance_m = math.inf
        self.min_distance_pair: tuple[str, str] | None = None
        self._lock = threading.Lock()
        self.pacer: Pacer | None = None

    # -- the Simulation interface sitl.app.run and Pacer use
    @property
    def t_s(self) -> float:
        return self.sims[0].t_s

    @property
    def links(self) -> list[MavlinkLink]:
        return [link for s in self.sims for link in s.links]

    @property
    def steps(self) -> int:
        return self.sims[0].steps

    def service_mavlink(self) -> None:
        with self._lock:
            for s in self.sims:
                s.service_mavlink()

    def step(self) -> None:
        with self._lock:
            t = 0.0
            for s in self.sims:
                t = s.step_physics()
            for s in self.sims:
                s.step_io(t)
            states = [s.vehicle.state for s in self.sims]
            self.sims[0].step_floor(t, [tuple(x.pos_enu_m) for x in states])
            for i, s in enumerate(self.sims):
                s.step_camera(t, [x for j, x in enumerate(states) if j != i])
            self._check_contact(t)
            self.sims[0].publish_clock(t)

    def _check_contact(self, t: float) -> None:
        states = [s.vehicle.state for s in self.sims]
        p = [x.pos_enu_m for x in states]
        rotors: dict[int, np.ndarray] = {}  # only for vehicles near another one

        def rotors_of(k: int) -> np.ndarray:
            if k not in rotors:
                rotors[k] = rotor_centres_enu_m(states[k].pos_enu_m, states[k].q_enu_flu_wxyz)
            return rotors[k]

        for i in range(len(p)):
            for j in range(i + 1, len(p)):
                d = math.dist(p[i], p[j])
                pair = (self.names[i], self.names[j])
                if d < self.min_distance_m:
                    self.min_distance_m, self.min_distance_pair = d, pair
                if d < 2 * REACH_M and discs_touch(rotors_of(i), rotors_of(j)):
                    if pair not in self._in_contact:
                        self._in_contact.add(pair)
                        c = Collision(t, pair[0], pair[1], d)
                        self.collisions.append(c)
                        log.error("t=%.2f s: collision between %s and %s (%.3f m)", t, *pair, d)
                else:
                    self._in_contact.discard(pair)

    # -- control (tests) and summaries
    def control(self, request: dict[str, Any]) -> dict[str, Any]:
        """As :meth:`Simulation.control`, with ``"vehicle": NAME`` choosing one vehicle
        (default: the first); ``stats`` and ``truth`` carry the fleet's collisions."""
        name = request.get("vehicle", self.names[0])
        if name not in self.names:
            raise ValueError(f"unknown vehicle {name!r} (expected one of {', '.join(self.names)})")
        reply = self.sims[self.names.index(name)].control(request)
        if request.get("op") in ("stats", "truth"):
            with self._lock:
                reply["fleet"] = self.fleet_stats()
        return reply

    def fleet_stats(self) -> dict[str, Any]:
        return {
            "vehicles": list(self.names),
            "collisions": [dataclasses.asdict(c) for c in self.collisions],
            "min_distance_m": None
            if math.isinf(self.min_distance_m)
            else round(self.min_distance_m, 4),
            "min_distance_pair": self.min_distance_pair,
            "truth_violations": {
                name: self.floor.avoid_entries_of(k) for k, name in enumerate(self.names)
            },
        }

    def close(self) -> None:
        for s in self.sims:
            s.close()
