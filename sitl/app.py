"""The SITL's simulation loop on a simulated clock, and its zenoh outputs.

Design decisions:

* One thread runs everything in a fixed order each physics step (``physics_hz``, 250 Hz by
  default): autopilot → rigid body → MAVLink I/O → motion capture → floor → camera →
  clock tick. Nothing reads the wall clock except the pacer, which sleeps so that simulated
  time runs at ``speed`` × real time (``speed`` None: as fast as possible) and, when the
  machine cannot keep up, slows down rather than bursting to catch up (:class:`Pacer`).
* The simulated clock is a :class:`rhtl.clock.ManualClock` advanced by the loop; its ticks
  are published as :class:`rhtl.messages.ClockTick` every step (≥ 200 Hz of simulated time)
  so other processes can follow it (:class:`rhtl.clock.FollowerClock`).
* World frame: ENU = the motion-capture and grid frame of the mission. The vehicle starts
  landed at the centre of the mission's start cell, heading +x (east, ENU yaw 0, NED yaw
  90°). Where LOCAL_POSITION_NED = 0 is is the estimator's business (:mod:`sitl.estimator`).
* The emulated autopilot boots with the firmware's parameter defaults plus the lab's
  parameter lines (``SitlOptions.param_lines``, from ``--params``/``--param``), indoors
  unless ``gps_fix``.
* Zenoh: the session is opened by the caller (``cli.main``) and passed in. Camera frames go
  out through a publisher with CongestionControl.DROP, so a slow subscriber loses stale
  frames instead of stalling the simulation; mocap poses, clock ticks and floor truth are
  small and must not be lost, so their publishers use CongestionControl.BLOCK (zenoh's
  default, DROP, lost poses under load); the floor truth is published when it changes
  and at 1 Hz. A queryable on ``rhtl.keys.sim_control()`` answers JSON requests
  ``{"op": "truth"}``, ``{"op": "faults", "set": {...}}`` and ``{"op": "stats"}`` (tests).
* Camera and floor come from :mod:`sitl.camera` and :mod:`sitl.floor`; the camera is
  rendered at ``rate_hz`` of simulated time from the true pose, including tilt.
* ``lockstep`` (opt-in, one vehicle): after each step (which ends its MAVLink with a
  ``SYSTEM_TIME`` marker) the loop waits at a :class:`rhtl.lockstep.StepBarrier` until the
  flight interface has answered the tick, the vision process has observed the frame of
  this step and, while the vehicle waits for a decision, the planner has handled it; then
  it reads the MAVLink that came in (the protocol and why it is deterministic:
  :mod:`rhtl.lockstep`). ``lockstep_join`` (``rhtl run``) holds the world at the first
  step until the flight interface has answered. Ticks then say ``speed`` 0
  (no follower extrapolates past a tick) and frames are published with BLOCK (a frame
  the barrier waits for must not be dropped). A participant silent for
  ``lockstep_timeout_wall_s`` stops the loop with :class:`rhtl.lockstep.LockstepTimeout`.
"""

from __future__ import annotations

import json
import logging
import math
import select
import threading
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np
import zenoh
from pymavlink.dialects.v20 import ardupilotmega, common

from rhtl import keys
from rhtl.clock import ManualClock
from rhtl.lockstep import LockstepAck, PlannerAck, StepBarrier, StepTick
from rhtl.messages import CameraFrame, ClockTick, MocapPose, Observation, decode_sample
from rhtl.mission import Mission
from rhtl.publisher_lock import PublisherLock, put_with_source
from sitl.ardupilot_dialect import ArduPilotDialect
from sitl.autopilot import AutopilotCore, AutopilotSettings
from sitl.controller import CascadeController
from sitl.dialect import AutopilotDialect, Peers
from sitl.estimator import Estimator, GeodeticOrigin
from sitl.faults import FaultConfig, FaultInjector
from sitl.floor import Floor
from sitl.mavlink_link import MavlinkLink, UdpUrl
from sitl.mavlink_server import MavlinkServer
from sitl.mocap import MocapConfig, MocapSystem
from sitl.params import load_assignments
from sitl.px4_dialect import Px4Dialect
from sitl.vehicle import Quadrotor, VehicleParams, VehicleState

log = logging.getLogger(__name__)

FLOOR_HZ = 50.0  # the floor follows the vehicle's visits every 20 ms


@dataclass(frozen=True)
class SitlOptions:
    mavlink: UdpUrl = field(default_factory=lambda: UdpUrl("udpout", "127.0.0.1", 14540))
    gcs: UdpUrl | None = field(default_factory=lambda: UdpUrl("udpout", "127.0.0.1", 14550))
    autopilot: str = "px4"
    speed: float | None = 1.0  # None: as fast as possible
    seed: int = 0
    physics_hz: float = 250.0
    signing_key: bytes | None = None  # a key already installed on the vehicle
    gps_fix: bool = False  # outdoors: a GNSS fix and a usable compass (default: indoors)
    # parameter-file lines (source, line number, text) applied at boot: --params / --param
    param_lines: tuple[tuple[str, int, str], ...] = ()
    camera: bool = True
    camera_width: int = 320
    camera_height: int = 240
    camera_rate_hz: float = 30.0
    mocap: MocapConfig = field(default_factory=MocapConfig)
    faults: FaultConfig = field(default_factory=FaultConfig)
    vehicle: VehicleParams = field(default_factory=VehicleParams)
    origin: GeodeticOrigin = field(default_factory=GeodeticOrigin)
    duration_s: float | None = None  # stop after this much simulated time
    vehicle_name: str = keys.DEFAULT_VEHICLE  # its zenoh key segment (a fleet: each its own)
    max_lag_wall_s: float = 0.05  # behind schedule by more: slow down instead of catching up
    lockstep: bool = False  # wait for the flight interface (and vision) every step
    lockstep_timeout_wall_s: float = 10.0  # a participant silent this long: the run stops
    lockstep_join_timeout_wall_s: float = 60.0  # ... before it has answered once
    # rhtl run: the flight interface is waited for from the first step and the planner from
    # the moment the vehicle waits for its take-off, before either has answered once
    lockstep_join: bool = False


class Simulation:
    """Everything in the simulated world, stepped by :meth:`step`."""

    def __init__(
        self,
        mission: Mission,
        options: SitlOptions,
        session: zenoh.Session | None,
        *,
        floor: Floor | None = None,
        world_publisher: bool = True,
    ) -> None:
        """``floor`` (a fleet, :mod:`sitl.fleet`): the floor all vehicles share; the
        ``world_publisher`` (one per world) publishes the clock and the floor truth."""
        self.mission = mission
        self.options = options
        self.clock = ManualClock(0.0)
        self.dt_s = 1.0 / options.physics_hz
        self.rng = np.random.default_rng(options.seed)
        self.faults = FaultInjector(options.faults, np.random.default_rng(options.seed + 1))

        cx, cy = mission.grid.center_enu_m(mission.vehicle.start)
        self.start_enu_m = (cx, cy, 0.0)
        self.vehicle = Quadrotor(options.vehicle, pos_enu_m=self.start_enu_m, yaw_enu_rad=0.0)
        self.controller = CascadeController(options.vehicle)
        self.estimator = Estimator(options.gps_fix, options.origin, self.start_enu_m)
        self.core = AutopilotCore(
            self.vehicle, self.controller, AutopilotSettings(), self.estimator
        )
        self.peers = Peers()
        self.dialect: AutopilotDialect
        if options.autopilot == "px4":
            self.dialect = Px4Dialect(self.core, self.estimator, self.peers)
            mav_module = common
        elif options.autopilot == "ardupilot":
            self.dialect = ArduPilotDialect(self.core, self.estimator, self.peers)
            mav_module = ardupilotmega
        else:
            raise ValueError(f"--autopilot {options.autopilot!r}: expected px4 or ardupilot")
        # the lab's parameter set, loaded before this boot (raises ParamFileError)
        self.params_applied = load_assignments(self.dialect.params, options.param_lines)
        self.dialect.boot(0.0)
        sysid = self.dialect.sysid
        self.links = [MavlinkLink(options.mavlink, "mavlink", mav_module, self.faults, 0, sysid)]
        if options.gcs is not None:
            self.links.append(MavlinkLink(options.gcs, "gcs", mav_module, self.faults, 1, sysid))
        self.server = MavlinkServer(
            self.links, self.dialect, self.core, self.estimator, self.peers, mav_module,
            signing_key=options.signing_key,
        )  # fmt: skip

        self.session = session
        self._pub_mocap = self._pub_clock = self._pub_frame = self._pub_floor = None
        if session is not None:
            # small and essential: never dropped; batched (not express), which costs ~1 us a put
            # instead of ~60 us and adds no measurable latency on loopback
            block = zenoh.CongestionControl.BLOCK
            name = options.vehicle_name
            self._pub_mocap = session.declare_publisher(
                keys.mocap_pose(name), congestion_control=block
            )
            self._pub_frame = session.declare_publisher(
                keys.camera_frame(name),
                congestion_control=block if options.lockstep else zenoh.CongestionControl.DROP,
                express=True,
            )
            if world_publisher:
                self._pub_clock = session.declare_publisher(
                    keys.sim_clock(), congestion_control=block
                )
                self._pub_floor = session.declare_publisher(
                    keys.sim_floor(), congestion_control=block
                )
        self.mocap = MocapSystem(
            options.mocap, self.faults, np.random.default_rng(options.seed + 2), self._publish_mocap
        )
        self.last_mocap: MocapPose | None = None

        self.floor = Floor(mission) if floor is None else floor  # FloorError: at_step
        self._owns_floor = floor is None  # a fleet's floor reports per vehicle (sitl.fleet)
        self.renderer = None
        if options.camera:
            from sitl.camera import CameraConfig, FloorRenderer

            cam = CameraConfig(
                width=options.camera_width,
                height=options.camera_height,
                rate_hz=options.camera_rate_hz,
            )
            self.renderer = FloorRenderer(mission, cam, seed=options.seed)
        self._camera_rng = np.random.default_rng(options.seed + 3)
        self._frame_seq = 0
        self._frames_due = 0  # frames and floor updates scheduled so far (see _due)
        self._floor_updates_due = 0
        self._next_truth_s = 0.0
        self.frames_rendered = 0
        self.render_s_total = 0.0
        self.steps = 0
        self._lock = threading.Lock()
        self.pacer: Pacer | None = None
        self.frame_seq_this_step: int | None = None  # the frame published by the last step
        self._last_frame_bytes: bytes | None = None
        self.barrier: StepBarrier | None = None
        self._lockstep_subs: list[Any] = []
        self._pub_step: Any = None
        self._last_frame_seq = -1
        if options.lockstep:
            if session is None:
                raise ValueError("--lockstep needs zenoh (its participants answer on it)")
            # the planner joins with its first answer (rhtl run); rhtl fly has none
            required = ("onboard", "vision", "planner") if options.camera else ("onboard",)
            self.barrier = StepBarrier(
                required,
                timeout_wall_s=options.lockstep_timeout_wall_s,
                join_timeout_wall_s=options.lockstep_join_timeout_wall_s,
                join=("onboard", "planner") if options.lockstep_join else (),
            )
            self._answer_sources = {
                who: PublisherLock(f"the lockstep answers of {who}")
                for who in ("onboard", "planner", "vision")
            }
            self._pub_step = session.declare_publisher(
                keys.lockstep_step(options.vehicle_name),
                congestion_control=zenoh.CongestionControl.BLOCK,
            )
            self._lockstep_subs = [
                session.declare_subscriber(keys.lockstep_ack(options.vehicle_name), self._on_ack),
                session.declare_subscriber(
                    keys.lockstep_planner(options.vehicle_name), self._on_planner_ack
                ),
                session.declare_subscriber(
                    keys.vision_observation(options.vehicle_name), self._on_observation
                ),
            ]

    @property
    def t_s(self) -> float:
        return self.clock.now_s()

    def _publish_mocap(self, pose: MocapPose) -> None:
        self.last_mocap = pose
        if self._pub_mocap is not None:
            put_with_source(self._pub_mocap, pose.to_bytes(), pose.seq)

    # ------------------------------------------------------------------ lockstep
    # each answer stream is locked to its first publisher (rhtl.publisher_lock), and the
    # barrier refuses answers for ticks and frames not published yet: one forged answer
    # from the future once switched the wait off for good
    def _on_ack(self, sample: zenoh.Sample) -> None:
        assert self.barrier is not None
        if not self._answer_sources["onboard"].admit(sample):
            return
        ack = decode_sample(sample, LockstepAck.from_bytes, "lockstep ack", log)
        if ack is not None:
            self.barrier.onboard_ack(ack)

    def _on_planner_ack(self, sample: zenoh.Sample) -> None:
        assert self.barrier is not None
        if not self._answer_sources["planner"].admit(sample):
            return
        ack = decode_sample(sample, PlannerAck.from_bytes, "lockstep planner ack", log)
        if ack is not None:
            self.barrier.planner_answered(ack)

    def _on_observation(self, sample: zenoh.Sample) -> None:
        assert self.barrier is not None
        if not self._answer_sources["vision"].admit(sample):
            return
        obs = decode_sample(sample, Observation.from_bytes, "lockstep observation", log)
        if obs is not None:
            self.barrier.vision_observed(obs.frame_seq)

    def wait_lockstep(self, stop: threading.Event) -> None:
        """Under ``lockstep``: wait until this step has been answered (raises
        :class:`rhtl.lockstep.LockstepTimeout`); otherwise return at once."""
        if self.barrier is not None:
            started = self.last_mocap is not None and (
                self.renderer is None or self._last_frame_bytes is not None
            )  # the joining processes start from a pose and a frame: publish those first
            self.barrier.wait(
                self.t_s, self.frame_seq_this_step, stop, self._republish, joins=started
            )
            # what the answers sent is read now, at this tick, whatever the speed (the
            # pacer, under lockstep, only sleeps)
            self.service_mavlink()

    def _republish(self) -> None:
        """While waiting: the last pose, frame and tick again, for a process that
        subscribed after they went out (each dedups by time)."""
        if self.last_mocap is not None and self._pub_mocap is not None:
            put_with_source(self._pub_mocap, self.last_mocap.to_bytes(), self.last_mocap.seq)
        if self._last_frame_bytes is not None and self._pub_frame is not None:
            self._pub_frame.put(self._last_frame_bytes)
        self.publish_clock(self.t_s)

    def step(self) -> None:
        with self._lock:
            self.frame_seq_this_step = None
            t = self.step_physics()
            if self.barrier is not None:
                self.barrier.published(t)  # answers up to t are possible from here on
            self.step_io(t)
            if self.barrier is not None:
                self.server.send_step_marker(t)
            s = self.vehicle.state
            self.step_floor(t, [tuple(s.pos_enu_m)])
            self.step_camera(t, ())
            self.publish_clock(t)

    # the parts of a step, in order (a fleet runs each part for every vehicle in turn)
    def step_physics(self) -> float:
        """Autopilot and rigid body over one physics step; returns the new time."""
        self.core.step(self.t_s, self.dt_s)
        self.vehicle.step(self.dt_s)
        self.steps += 1
        t = self.steps * self.dt_s
        self.clock.set(t)
        return t

    def step_io(self, t: float) -> None:
        self.server.step(t)
        self.mocap.step(t, self.vehicle.state)

    def step_floor(self, t: float, positions_enu_m: list[tuple[float, ...]]) -> None:
        """Every vehicle's visit (``positions_enu_m``) on the floor, every 20 ms."""
        if not self._due(self._floor_updates_due, FLOOR_HZ):
            return
        self._floor_updates_due += 1
        changed = self.floor.update_all(t, positions_enu_m)
        if (changed or t >= self._next_truth_s) and self._pub_floor is not None:
            self._next_truth_s = t + 1.0
            self._pub_floor.put(self.floor.truth(t).to_bytes())

    def step_camera(self, t: float, others: Sequence[VehicleState]) -> None:
        if self.renderer is not None and self._due(self._frames_due, self.options.camera_rate_hz):
            self._frames_due += 1
            self._camera_frame(t, others)

    def _due(self, k: int, rate_hz: float) -> bool:
        """Event ``k`` of a ``rate_hz`` schedule is due from the first step at or after
        ``k / rate_hz``: compared as step counts (``steps * rate >= k * physics_hz``, exact
        for whole rates), so a schedule is the same pattern of steps wherever it is looked
        at, never a float sum that drifts and breaks ties differently as time goes on."""
        return self.steps * rate_hz >= k * self.options.physics_hz

    def publish_clock(self, t: float) -> None:
        if self._pub_clock is not None:
            speed = 0.0 if self.options.lockstep else (self.options.speed or 0.0)
            put_with_source(self._pub_clock, ClockTick(t_s=t, speed=speed).to_bytes(), self.steps)
        if self._pub_step is not None:
            pose_seq = -1 if self.last_mocap is None else self.last_mocap.seq
            put_with_source(
                self._pub_step, StepTick(t, pose_seq, self._last_frame_seq).to_bytes(), self.steps
            )

    def service_mavlink(self) -> None:
        """Answer MAVLink that arrived since the last step, at the current simulated time."""
        with self._lock:
            self.server.service_incoming(self.t_s)

    def _camera_frame(self, t: float, others: Sequence[VehicleState] = ()) -> None:
        assert self.renderer is not None
        s = self.vehicle.state
        seq = self._frame_seq
        self._frame_seq += 1
        if self.faults.drop_camera_frame():
            return
        t0 = time.perf_counter()
        img = self.renderer.render(
            self.floor.labels(),
            tuple(s.pos_enu_m),
            tuple(s.q_enu_flu_wxyz),
            self._camera_rng,
            others=[tuple(o.pos_enu_m) for o in others],
        )
        self.render_s_total += time.perf_counter() - t0
        self.frames_rendered += 1
        if self._pub_frame is not None:
            frame = CameraFrame(t_s=t, seq=seq, intrinsics=self.renderer.intrinsics, image_bgr=img)
            data = frame.to_bytes()
            if self.barrier is not None:
                self.barrier.published(t, seq)
            self._pub_frame.put(data)
            if self.barrier is not None:
                self._last_frame_bytes = data
                self.frame_seq_this_step = self._last_frame_seq = seq

    # ------------------------------------------------------------------ control (tests)
    def truth(self) -> dict[str, Any]:
        with self._lock:
            s = self.vehicle.state
            return {
                "t_s": self.t_s,
                "pos_enu_m": [float(x) for x in s.pos_enu_m],
                "vel_enu_mps": [float(x) for x in s.vel_enu_mps],
                "quat_enu_flu_wxyz": [float(x) for x in s.q_enu_flu_wxyz],
                "rate_flu_radps": [float(x) for x in s.rate_flu_radps],
                "rotor_thrust_n": [float(x) for x in s.rotor_thrust_n],
                "on_ground": bool(s.on_ground),
                "armed": self.core.armed,
                "behaviour": self.core.behaviour.value,
                "mode": self.dialect.mode_name(),
                "position_valid": self.core.position_valid(),
                "estimator": {
                    "aiding": self.estimator.aiding,
                    "vision_fused": self.estimator.vision_count,
                    "yaw_align": self.estimator.yaw_align,
                    "global_valid": self.estimator.global_valid,
                    "origin": None
                    if self.estimator.origin is None
                    else [
                        self.estimator.origin.lat_deg,
                        self.estimator.origin.lon_deg,
                        self.estimator.origin.alt_amsl_m,
                    ],
                },
                "home_enu_m": None
                if self.dialect.home is None
                else [float(x) for x in self.dialect.home.pos_enu_m],
                "signing": self.server.signing_key is not None,
                "boots": self.server.boots,
                "params_pending_reboot": self.dialect.params.pending_reboot(),
                "gcs_peers": sorted([[*k, p.mav_type] for k, p in self.peers.by_id.items()]),
                "start_enu_m": list(self.start_enu_m),
                "floor": [[c[0], c[1], lab] for c, lab in sorted(self.floor.labels().items())],
            }

    def control(self, request: dict[str, Any]) -> dict[str, Any]:
        op = request.get("op")
        if op == "truth":
            return self.truth()
        if op == "faults":
            changes = request.get("set", {})
            if not isinstance(changes, dict):
                raise ValueError("faults: 'set' must be an object")
            with self._lock:
                cfg = self.faults.configure(**changes)
            return {"faults": cfg.to_dict()}
        if op == "stats":
            return {
                "t_s": self.t_s,
                "steps": self.steps,
                "faults": dict(self.faults.counts),
                "mocap_published": self.mocap.published,
                "frames_rendered": self.frames_rendered,
                "rejected_unsigned": sum(link.rejected_unsigned for link in self.links),
                "commands_received": self.server.commands_received,
                "max_lag_wall_s": None
                if self.pacer is None
                else round(self.pacer.max_lag_wall_s, 4),
                "forgiven_wall_s": None
                if self.pacer is None
                else round(self.pacer.forgiven_wall_s, 4),
                "truth_violations": self.floor.avoid_entries_of(0) if self._owns_floor else None,
                "truth_min_distance_to_avoid_m": self.floor.min_avoid_distance_of(0)
                if self._owns_floor
                else None,
                "lockstep": None
                if self.barrier is None
                else {
                    "waits": self.barrier.waits,
                    "wait_wall_s": round(self.barrier.wait_wall_s, 3),
                    "answers_refused": self.barrier.answers_refused,
                },
            }
        raise ValueError(f"unknown op {op!r} (expected truth, faults or stats)")

    def close(self) -> None:
        for sub in self._lockstep_subs:
            sub.undeclare()
        for link in self.links:
            link.close()


class World(Protocol):
    """What :func:`run`, :class:`Pacer` and :func:`serve_control` need: one
    :class:`Simulation`, or a fleet of them (:class:`sitl.fleet.FleetSimulation`)."""

    options: SitlOptions
    pacer: Pacer | None

    @property
    def t_s(self) -> float: ...

    @property
    def links(self) -> list[MavlinkLink]: ...

    def step(self) -> None: ...

    def service_mavlink(self) -> None: ...

    def control(self, request: dict[str, Any]) -> dict[str, Any]: ...


def serve_control(session: zenoh.Session, sim: World) -> Any:
    """Declare the control queryable (kept alive by the returned object)."""

    def on_query(query: zenoh.Query) -> None:
        try:
            raw = query.payload.to_bytes() if query.payload is not None else b"{}"
            request = json.loads(raw.decode("utf-8") or "{}")
            if not isinstance(request, dict):
                raise ValueError("expected a JSON object")
            reply = sim.control(request)
            query.reply(keys.sim_control(), json.dumps(reply).encode())
        except (ValueError, TypeError) as exc:
            query.reply_err(json.dumps({"error": str(exc)}).encode())

    return session.declare_queryable(keys.sim_control(), on_query)


class Pacer:
    """Sleeps so simulated time advances at ``speed`` × wall time (None: never sleeps).

    While it waits it answers MAVLink as packets arrive (``select`` on the link sockets), so
    the round trip of a command does not include the rest of a physics step. A loop that
    falls more than ``max_lag_wall_s`` behind its schedule (a loaded machine) does not sprint
    to catch up — every follower of the clock would then see stale data in simulated time —
    it forgives the debt and goes on at ``speed`` from where it is, as Gazebo slows its
    real-time factor down (``inf``: always catch up). Under lockstep it only sleeps: MAVLink
    is read after the barrier, at the tick the answers were given for."""

    def __init__(self, speed: float | None, sim: World, max_lag_wall_s: float = 0.05) -> None:
        self.speed = speed
        self._sim = sim
        self._wall0 = time.monotonic()
        self.max_lag_allowed_wall_s = max_lag_wall_s
        self.max_lag_wall_s = 0.0  # how far the loop fell behind its schedule, at worst
        self.forgiven_wall_s = 0.0  # wall time given up instead of being made up
        self._lockstep = getattr(sim, "barrier", None) is not None
        sim.pacer = self

    def wait_for(self, t_sim_s: float, stop: threading.Event) -> None:
        if self.speed is None:
            return
        deadline = self._wall0 + t_sim_s / self.speed
        lag = time.monotonic() - deadline
        if lag > self.max_lag_wall_s:
            self.max_lag_wall_s = lag
        if lag > self.max_lag_allowed_wall_s:
            self._wall0 += lag
            self.forgiven_wall_s += lag
            return
        while not stop.is_set():
            ahead = deadline - time.monotonic()
            if ahead <= 0.0002:
                return
            if self._lockstep:  # read once after the barrier, never at a load-dependent tick
                time.sleep(min(ahead, 0.05))
                continue
            readable, _, _ = select.select(self._sim.links, [], [], min(ahead, 0.05))
            if readable:
                self._sim.service_mavlink()


def run(sim: World, stop: threading.Event) -> None:
    """Step until ``stop`` is set (or ``duration_s`` of simulated time has passed)."""
    pacer = Pacer(sim.options.speed, sim, sim.options.max_lag_wall_s)
    duration = sim.options.duration_s
    while not stop.is_set():
        sim.step()
        if isinstance(sim, Simulation):  # a no-op unless --lockstep (one vehicle only)
            sim.wait_lockstep(stop)
        if duration is not None and sim.t_s >= duration:
            break
        pacer.wait_for(sim.t_s, stop)


def real_time_factor(sim_s: float, wall_s: float) -> float:
    return sim_s / wall_s if wall_s > 0 else math.inf
