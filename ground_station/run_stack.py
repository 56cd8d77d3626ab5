"""The processes and connections of a run: SITL (or bridge), zenoh session, clock, vision.

Design decisions:

* With ``--sitl`` the bundled SITL and the vision process run as child processes
  (:mod:`rhtl.processes`) on free loopback ports chosen here. The SITL starts with the
  lab's parameter set for the mission's altitude (:func:`sitl_params`: a vehicle a lab has
  configured), and sends nothing to a ground station unless ``--gcs URL`` asks for it.
  Zenoh peers do not
  route for each other, so every pair gets a direct link: the SITL listens, this process
  listens too and connects to the SITL, the vision process connects to both. On a real
  flight this process listens on ``--zenoh-listen`` and the vision process and the motion-capture
  bridge connect to it (and to ``--zenoh-connect`` peers, e.g. the vehicle's camera).
* One zenoh session, opened here and passed down. Camera frames and clock ticks are
  downsampled by zenoh on ingress (:func:`open_ground_session`). One clock: the SITL's
  simulated clock followed with extrapolation (:func:`rhtl.clock_source.follow_sim_clock`), or the wall
  clock on a real flight.
* The flight interface is its own process (``rhtl onboard``, :func:`make_flight`), started
  here as a child or already running on the vehicle (``--onboard remote``), and driven over
  zenoh by :class:`rhtl.onboard_client.OnboardClient`.
* The SITL slows down rather than bursting when it falls behind (its ``--max-lag-ms``, 50 ms
  by default), which every follower needs; the vision process runs :data:`VISION_NICE` below
  this process.
"""

from __future__ import annotations

import contextlib
import json
import logging
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ground_station.mission_runner import ObservationBuffer
from ground_station.run_args import RunArgs
from rhtl import keys
from rhtl.cli_options import Speed
from rhtl.clock import WallClock
from rhtl.clock_source import follow_sim_clock
from rhtl.messages import MessageError
from rhtl.onboard_client import OnboardClient, start_onboard_child
from rhtl.pose_stream import PoseStream
from rhtl.processes import (
    ChildError,
    ProcessSupervisor,
    free_tcp_port,
    free_udp_port,
    rhtl_argv,
)
from rhtl.zenoh_config import loopback_locator

log = logging.getLogger(__name__)

CLOCK_MAX_WALL_HZ = 200.0  # the clock extrapolates between ticks (rhtl.clock)
VISION_NICE = 10  # relative to this process
LINK_LOST_S = 3.0


def connect_locator(listen: str) -> str:
    """Where a local process connects to reach a listen locator (0.0.0.0 -> 127.0.0.1)."""
    proto, _, rest = listen.partition("/")
    host, _, port = rest.rpartition(":")
    if host in ("0.0.0.0", "[::]", "::"):
        host = "127.0.0.1"
    return f"{proto}/{host}:{port}"


# ----------------------------------------------------------------------------- the stack


@dataclass
class Stack:
    """What is up for a run: endpoints, the session, the clock, the children."""

    session: Any
    clock: Any
    autopilot_url: str
    zenoh_endpoint: str
    sitl_ready: dict[str, Any] | None
    subscribers: list[Any]
    pose_source: Any = None  # the PoseStream: the runner's and the recorder's poses
    closers: list[Any] = field(default_factory=list)
    onboard_connect: list[str] = field(default_factory=list)  # what `rhtl onboard` connects to
    onboard_listen: str | None = None  # where it listens (real flights: the sensors reach it)


def open_ground_session(
    listen: list[str],
    connect: list[str],
    speed: Speed,
    frame_every: int,
    camera_rate_hz: float = 30.0,
) -> Any:
    """The ground station's one zenoh session. Camera frames are downsampled (every
    ``frame_every``-th frame at the camera's simulated rate) and clock ticks capped at
    :data:`CLOCK_MAX_WALL_HZ` by zenoh itself on ingress, before any Python callback runs: at
    ``--speed 5`` the SITL sends 150 frames and 1250 ticks a wall second, which this process
    neither records nor needs (the clock extrapolates between ticks)."""
    import zenoh

    from rhtl.zenoh_config import make_config

    factor = speed.planning_factor
    frame_hz = camera_rate_hz / max(frame_every, 1) * factor
    conf = make_config(listen=listen, connect=connect)
    rules = [
        {"key_expr": keys.camera_frame(), "freq": frame_hz},
        {"key_expr": keys.sim_clock(), "freq": CLOCK_MAX_WALL_HZ},
    ]
    conf.insert_json5(
        "downsampling", json.dumps([{"flows": ["ingress"], "messages": ["put"], "rules": rules}])
    )
    return zenoh.open(conf)


def sitl_params(mission_path: Path, run_dir: Path) -> Path:
    """The SITL's parameter set: the lab's (:mod:`onboard.param_sets`) for this mission's
    altitude, as ``rhtl preflight --fix --mission`` leaves a real vehicle, so the onboard
    process's preflight check passes for any mission altitude. A fleet's SITL takes one set
    for every vehicle: it is rendered for the lowest vehicle (the altitude rules are upper
    bounds, ``MIS_TAKEOFF_ALT <= altitude``, so every vehicle's preflight passes)."""
    from onboard.param_sets import LabContext, Px4Dialect, render
    from rhtl.fleet import load_fleet

    altitude_m = min(v.vehicle.altitude_m for v in load_fleet(mission_path).vehicles)
    path = run_dir / "px4_mocap.params"  # the lab set, rendered for this mission
    path.write_text(render(Px4Dialect(), LabContext(altitude_m=altitude_m)), encoding="utf-8")
    return path


def start_stack(args: RunArgs, mission_path: Path, sup: ProcessSupervisor) -> Stack:
    """Start the SITL (or the bridge), open the session, follow the clock, start vision."""
    ready: dict[str, Any] | None = None
    if args.sitl:
        zport, mport = free_tcp_port(), free_udp_port()
        endpoint = loopback_locator(zport)
        argv = [
            str(mission_path),
            "--params",
            str(sitl_params(mission_path, args.record)),
            "--gcs",
            args.gcs or "none",
            "--mavlink",
            f"udpout:127.0.0.1:{mport}",
            "--zenoh-listen",
            endpoint,
            "--speed",
            str(args.speed),
            "--camera-rate",
            f"{args.camera_rate_hz:g}",
        ]
        if args.seed is not None:
            argv += ["--seed", str(args.seed)]
        if args.signing_key:
            argv += ["--signing-key", args.signing_key]
        if args.lockstep:  # the world waits for this stack's onboard child and planner too
            argv += ["--lockstep", "--lockstep-join"]
        child = sup.start("sitl", rhtl_argv("sitl", *argv))
        ready = child.wait_for_json_event("ready", timeout_s=args.startup_timeout_s)
        log.info("SITL ready: %s", ready)
        autopilot_url = f"udpin://127.0.0.1:{mport}"
        # zenoh peers do not route for each other: every pair needs a direct link, so we
        # listen too and the vision process connects to both of us
        own = loopback_locator(free_tcp_port())
        session = open_ground_session(
            listen=[own],
            connect=[endpoint],
            speed=args.speed,
            frame_every=args.frame_every,
            camera_rate_hz=args.camera_rate_hz,
        )
        vision_connect = [endpoint, own]
        onboard_connect = [endpoint, own]
        onboard_listen = None
    else:
        endpoint = connect_locator(args.zenoh_listen)
        autopilot_url = str(args.autopilot)
        session = open_ground_session(
            listen=[args.zenoh_listen],
            connect=list(args.zenoh_connect),
            speed=Speed(1.0),
            frame_every=args.frame_every,
            camera_rate_hz=args.camera_rate_hz,
        )
        vision_connect = [endpoint, *args.zenoh_connect]
        onboard_connect = [endpoint, *args.zenoh_connect]
        onboard_listen = loopback_locator(free_tcp_port()) if args.onboard == "child" else None
    vision_listen = loopback_locator(free_tcp_port())
    # real-flight sensor children (mocap bridge, camera) reach us, the vision process and the
    # remote peers directly: zenoh peers do not route for each other
    sensor_connect = (
        [endpoint, *args.zenoh_connect]
        + ([vision_listen] if args.vision_process else [])
        + ([onboard_listen] if onboard_listen else [])
    )
    if not args.sitl and args.mocap and args.mocap != "zenoh":
        sup.start(
            "mocap-bridge",
            rhtl_argv(
                "mocap-bridge",
                args.mocap,
                *(a for ep in sensor_connect for a in ("--zenoh-connect", ep)),
            ),
        )
    if not args.sitl and args.camera:
        sup.start(
            "camera",
            rhtl_argv(
                "camera",
                *args.camera,
                *(a for ep in sensor_connect for a in ("--zenoh-connect", ep)),
            ),
        )
    subscribers: list[Any] = []
    clock: Any
    if args.sitl:
        try:
            clock, clock_sub = follow_sim_clock(session, args.startup_timeout_s)
        except TimeoutError:
            raise ChildError(
                f"no SITL clock tick on zenoh ({endpoint}) within {args.startup_timeout_s:.0f} s"
            ) from None
        subscribers.append(clock_sub)
    else:
        clock = WallClock()
    if args.vision_process:
        # vision runs niced: when the CPU is short, a late observation only delays a decision
        # (the runner waits for it), while a late setpoint or mocap pose trips a failsafe
        sup.start(
            "vision",
            rhtl_argv(
                "vision",
                str(mission_path),
                "--zenoh-listen",
                vision_listen,
                *(a for ep in vision_connect for a in ("--zenoh-connect", ep)),
                *(("--lockstep",) if args.lockstep else ()),
            ),
            nice=VISION_NICE,
        )
    return Stack(
        session=session,
        clock=clock,
        autopilot_url=autopilot_url,
        zenoh_endpoint=endpoint,
        sitl_ready=ready,
        subscribers=subscribers,
        onboard_connect=onboard_connect,
        onboard_listen=onboard_listen,
    )


def onboard_argv(mission_path: Path, stack: Stack, args: RunArgs, run_dir: Path) -> list[str]:
    """The command line of the ``rhtl onboard`` child: the autopilot, the zenoh peers, the
    clock, the run's ``flight.tlog``. Link loss after three missed 1 Hz heartbeats (MAVSDK's
    timeout) rather than one and a half: a single late heartbeat must not land a mission."""
    argv = [str(mission_path), "--autopilot", stack.autopilot_url,
            "--tlog", str(run_dir / "flight.tlog"), "--link-lost-s", f"{LINK_LOST_S:g}",
            "--startup-timeout-s", f"{args.startup_timeout_s:g}"]  # fmt: skip
    argv += [a for ep in stack.onboard_connect for a in ("--zenoh-connect", ep)]
    if stack.onboard_listen:
        argv += ["--zenoh-listen", stack.onboard_listen]
    if args.sitl:
        argv.append("--sim-clock")
    if args.lockstep:
        argv.append("--lockstep")
    if args.signing_key:
        argv += ["--signing-key", args.signing_key]
    if args.setpoint_on_pose:
        argv.append("--setpoint-on-pose")
    return argv


def make_flight(
    mission_path: Path, stack: Stack, args: RunArgs, run_dir: Path, sup: ProcessSupervisor
) -> OnboardClient:
    """The flight interface: ``rhtl onboard`` started as a child (``--onboard child``, the
    default) or one already running elsewhere (``--onboard remote``), and the client that
    drives it. A child that exits is an onboard process lost."""
    check_alive = None
    if args.onboard == "child":
        argv = onboard_argv(mission_path, stack, args, run_dir)
        check_alive = start_onboard_child(sup, argv, args.startup_timeout_s)
    client = OnboardClient(stack.session, stack.clock, check_alive=check_alive)
    stack.closers.append(client.close)
    client.wait_ready(args.startup_timeout_s)
    return client


def wait_inputs(
    sup: ProcessSupervisor,
    poses: PoseStream,
    observations: ObservationBuffer,
    timeout_s: float,
    need_vision: bool,
) -> None:
    """Motion capture and (if vision is ours) a first observation, checking the children."""
    deadline = time.monotonic() + timeout_s
    while poses.wait_first(0.2) is None:
        sup.check_alive()
        if time.monotonic() > deadline:
            raise ChildError(
                f"no motion-capture pose on zenoh ({keys.mocap_pose()}) within {timeout_s:.0f} s"
            )
    while need_vision and not observations.wait_first(0.2):
        sup.check_alive()
        if time.monotonic() > deadline:
            raise ChildError(
                f"no vision observation on zenoh ({keys.vision_observation()}) within {timeout_s:.0f} s"
            )


# ----------------------------------------------------------------------------- main


def subscribe_inputs(
    stack: Stack, poses: PoseStream, observations: ObservationBuffer, floor: list[Any]
) -> None:
    from rhtl.messages import FloorTruth

    def on_floor(sample: Any) -> None:
        with contextlib.suppress(MessageError):
            floor.append(FloorTruth.from_bytes(sample.payload.to_bytes()))

    s = stack.session
    stack.pose_source = (
        poses  # one subscription feeds the flight interface, the runner and the recorder
    )
    stack.subscribers += [
        s.declare_subscriber(keys.mocap_pose(), poses.on_sample),
        s.declare_subscriber(keys.vision_observation(), observations.on_sample),
        s.declare_subscriber(keys.sim_floor(), on_floor),
    ]


def sitl_stats(session: Any, timeout_s: float = 2.0) -> dict[str, Any] | None:
    """The SITL's own counters (steps, frames, faults, pacing lag), from its control queryable."""
    try:
        replies = session.get(
            keys.sim_control(), payload=json.dumps({"op": "stats"}).encode(), timeout=timeout_s
        )
        for reply in replies:
            if reply.ok is not None:
                doc = json.loads(reply.ok.payload.to_bytes())
                return doc if isinstance(doc, dict) else None
    except Exception as exc:  # diagnostics only: never fail a run for them
        log.info("no SITL stats: %s", exc)
    return None
