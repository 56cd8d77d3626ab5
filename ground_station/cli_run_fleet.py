"""``rhtl run FLEET.toml --sitl``: every vehicle of a fleet on the bundled SITL.

One ``rhtl sitl FLEET.toml`` child (one world; vehicle i on MAVLink 14540 + i style ports
from a free base port, system id i + 1), one ``rhtl vision FLEET.toml --vehicle NAME``
child per vehicle, one ``rhtl onboard FLEET.toml --vehicle NAME`` child per vehicle (its
own MAVLink endpoint, ``rhtl/NAME/…`` keys, preflight against the lab parameter set), and
in this process one :class:`~rhtl.onboard_client.OnboardClient` and one
:class:`~ground_station.mission_runner.MissionRunner` per vehicle (a thread each), all
deciding through one :class:`~ground_station.planner.fleet_planner.FleetPlanner`
(:class:`~ground_station.fleet_controller.FleetVehicleController`).

Writes ``DIR/summary.json`` (the fleet: status, requests served by whom, the minimum
distance between any two vehicles over the flight from motion capture and from the SITL's
rigid bodies, collisions and other violations), ``DIR/<vehicle>/summary.json`` (each
vehicle's status, served, visits, planner times), ``DIR/<vehicle>/decisions.jsonl`` and,
with ``--plot``, ``DIR/trajectory.png`` (each vehicle in its own colour).

Design decisions and limits:

* The planners talk to the flight interfaces only across the process boundary (issue 12's
  decision/arrival/state messages, one vehicle's keys each). A lost onboard process (it
  exits, or its state stops) fails that vehicle's runner with the reason (``OnboardLost``);
  the other vehicles fly on and land, the failed one keeps its reservation on the cell its
  motion capture shows (nobody flies into it) and its autopilot lands it on offboard loss;
  the fleet's status is then not "ok". Only the SITL and vision children are fatal to the
  whole run.
* Each vehicle is judged as ``rhtl run`` judges one (:mod:`ground_station.run_outcome`):
  its motion-capture track against the avoidance cells of the mission file's schedule, its
  flight interface's failsafes, its runner's status. A vehicle that entered an avoidance
  cell makes the fleet ``violated`` (exit 4), one landed by a failsafe makes it
  ``failsafe``; the fleet-wide rules (a request served twice, two vehicles in one cell, a
  collision) are violations too. (Until issue 13's review the fleet path judged only the
  fleet-wide rules: a vehicle parked in an unsafe cell ended ``ok``.)
* ``DIR/run.mcap`` holds the mission, every vehicle's motion capture
  (``rhtl/<name>/mocap/pose``) and the fleet journal (every decision with its inputs, every
  reservation move, in the planner's order); ``rhtl replay DIR`` re-runs a fresh fleet
  planner on it (:mod:`ground_station.fleet_replay`).
* Without ``--sitl``: real vehicles. Each vehicle's ``link`` (its autopilot) and ``mocap``
  (its rigid body: one ``rhtl mocap-bridge --vehicle NAME`` child each, or ``"zenoh"``)
  from the file, refused up front naming the vehicle and the key when missing; the wall
  clock, poses and observations re-stamped on arrival as for one vehicle; this process
  listens on ``--zenoh-listen`` and every child connects to it and to ``--zenoh-connect``
  (companion computers, cameras). ``--onboard remote``: no onboard child, each vehicle's
  ``rhtl onboard FLEET.toml --vehicle NAME`` runs on its companion computer.
* ``--speed`` must be reachable: each vehicle adds about half a core of SITL and a tenth
  of a core of vision at speed 1 (benchmarks/bench_fleet_run.py).
* A run is "ok" only if every vehicle's runner ended "ok" and there was no violation:
  a collision, two vehicles in one cell, a request served twice.
"""

from __future__ import annotations

import contextlib
import json
import logging
import math
import statistics
import sys
import threading
import time
from collections.abc import Callable, Mapping, Sequence
from typing import Any

from ground_station.fleet_controller import FleetVehicleController
from ground_station.fleet_replay import JOURNAL_TOPIC
from ground_station.mission_runner import MissionRunner, ObservationBuffer, RunResult
from ground_station.planner.fleet_planner import FleetDecision, FleetPlanner
from ground_station.recording import (
    MISSION_ATTACHMENT,
    RECORDING_NAME,
    RunRecorder,
)
from ground_station.run_args import RunArgs
from ground_station.run_guards import finish_landing_on_interrupt, ignore_interrupts
from ground_station.run_outcome import (
    EXIT_ABORTED,
    EXIT_FAILED,
    EXIT_INTERRUPTED,
    EXIT_OK,
    Outcome,
    judge_outcome,
    judged_violations,
)
from ground_station.run_stack import (
    LINK_LOST_S,
    VISION_NICE,
    connect_locator,
    open_ground_session,
    sitl_params,
    sitl_stats,
)
from ground_station.run_summary import avoid_timeline_from_mission, flight_stats, track_safety
from ground_station.summary_file import RUNNING, SUMMARY_NAME, PeriodicSummary, write_summary
from rhtl import keys
from rhtl.cli_options import Speed
from rhtl.clock import WallClock
from rhtl.clock_source import follow_sim_clock
from rhtl.fleet import MOCAP_ON_ZENOH, Fleet
from rhtl.link_policy import UnsignedLinkRefused, unsigned_link_warning
from rhtl.messages import MocapPose
from rhtl.mission import MissionError
from rhtl.onboard_client import OnboardClient, child_alive_check
from rhtl.pose_stream import PoseStream
from rhtl.processes import ProcessSupervisor, free_tcp_port, free_udp_port, rhtl_argv
from rhtl.security.environment import lab_signing_key_hex
from rhtl.zenoh_config import loopback_locator

log = logging.getLogger(__name__)

EXIT_BAD_INPUT = 2


def _udp_base(n: int) -> int:
    """A UDP port p with p .. p + n - 1 free on loopback (the SITL's vehicle i sends to p + i)."""
    import socket

    for _ in range(50):
        p = free_udp_port()
        socks = []
        try:
            for q in range(p, p + n):
                s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
                s.bind(("127.0.0.1", q))
                socks.append(s)
            return p
        except OSError:
            continue
        finally:
            for s in socks:
                s.close()
    raise RuntimeError(f"no {n} free UDP ports in a row")


def run_fleet(args: RunArgs, fleet: Fleet) -> int:
    if args.autopilot is not None:
        print(
            f"rhtl run: {fleet.source}: a fleet's autopilots are its vehicles' [[vehicles]] "
            "link keys, not --autopilot (or fly the bundled SITL: --sitl)",
            file=sys.stderr,
        )
        return EXIT_BAD_INPUT
    if not args.sitl:
        try:
            require_real_vehicles(fleet)
        except MissionError as exc:
            print(f"rhtl run: {exc}", file=sys.stderr)
            return EXIT_BAD_INPUT
        key = args.signing_key or lab_signing_key_hex()
        for v in fleet.vehicles:  # each autopilot link: signed, loopback or --insecure
            try:
                warning = unsigned_link_warning(str(v.link), key, args.insecure)
            except UnsignedLinkRefused as exc:
                print(
                    f"rhtl run: {fleet.source}: [[vehicles]] #{v.index + 1} '{v.name}'.link: {exc}",
                    file=sys.stderr,
                )
                return EXIT_BAD_INPUT
            if warning:
                print(f"rhtl run: vehicle {v.name}: {warning}", file=sys.stderr)
    sys.setswitchinterval(0.0005)
    run_dir = args.record
    sup = ProcessSupervisor(log_dir=run_dir / "logs")
    n = len(fleet.vehicles)
    names = fleet.names
    results: dict[str, RunResult] = {v: RunResult() for v in names}
    poses = {v.name: PoseStream(keep=1) for v in fleet.vehicles}  # replaced once clocked
    observations = {v: ObservationBuffer() for v in names}
    decisions: dict[str, list[dict[str, Any]]] = {v: [] for v in names}
    fleet_decisions: list[FleetDecision] = []
    flights: list[Any] = []
    subscribers: list[Any] = []
    session: Any = None
    recorder: RunRecorder | None = None
    stats: dict[str, Any] | None = None
    failure = ""
    interrupted = False
    shutting_down = contextlib.ExitStack()  # from the clean-up to the written summary
    threads: list[threading.Thread] = []
    periodic: PeriodicSummary | None = None
    wall0 = time.monotonic()
    clock: Any = None
    try:
        links: dict[str, str] = {}
        onboard_listen: dict[str, str] = {}
        vision_listen = {v: loopback_locator(free_tcp_port()) for v in names}
        if args.sitl:
            zport, mport = free_tcp_port(), _udp_base(n)
            endpoint = f"tcp/127.0.0.1:{zport}"
            argv = [str(args.mission_path), "--params", str(sitl_params(args.mission_path, run_dir)),
                    "--gcs", "none", "--mavlink", f"udpout:127.0.0.1:{mport}",
                    "--zenoh-listen", endpoint, "--speed", str(args.speed),
                    "--camera-rate", f"{args.camera_rate_hz:g}"]  # fmt: skip
            if args.seed is not None:
                argv += ["--seed", str(args.seed)]
            sup.start("sitl", rhtl_argv("sitl", *argv)).wait_for_json_event(
                "ready", timeout_s=args.startup_timeout_s
            )
            own = f"tcp/127.0.0.1:{free_tcp_port()}"
            session = open_ground_session(
                listen=[own], connect=[endpoint], speed=args.speed, frame_every=args.frame_every,
                camera_rate_hz=args.camera_rate_hz,
            )  # fmt: skip
            clock, clock_sub = follow_sim_clock(session, args.startup_timeout_s)
            subscribers.append(clock_sub)
            peers = [endpoint, own]  # what the vision and onboard children connect to
            links = {v.name: f"udpin://127.0.0.1:{mport + v.index}" for v in fleet.vehicles}
        else:
            # real vehicles: this process listens, every child connects to it and to the
            # --zenoh-connect peers (the vehicles' companion computers and cameras)
            session = open_ground_session(
                listen=[args.zenoh_listen], connect=list(args.zenoh_connect), speed=Speed(1.0),
                frame_every=args.frame_every, camera_rate_hz=args.camera_rate_hz,
            )  # fmt: skip
            clock = WallClock()
            peers = [connect_locator(args.zenoh_listen), *args.zenoh_connect]
            links = {v.name: str(v.link) for v in fleet.vehicles}
            if args.onboard == "child":
                onboard_listen = {v: loopback_locator(free_tcp_port()) for v in names}
            for v in fleet.vehicles:
                if v.mocap != MOCAP_ON_ZENOH:
                    to = [*peers, vision_listen[v.name]]
                    to += [onboard_listen[v.name]] if v.name in onboard_listen else []
                    sup.start(
                        f"mocap-bridge-{v.name}",
                        rhtl_argv("mocap-bridge", str(v.mocap), "--vehicle", v.name,
                                  *(a for ep in to for a in ("--zenoh-connect", ep))),
                    )  # fmt: skip
        restamp = None if args.sitl else clock
        for v in fleet.vehicles:
            observations[v.name] = ObservationBuffer(restamp_clock=restamp)
        for v in fleet.vehicles:
            sup.start(
                f"vision-{v.name}",
                rhtl_argv(
                    "vision",
                    str(args.mission_path),
                    "--vehicle",
                    v.name,
                    "--zenoh-listen",
                    vision_listen[v.name],
                    *(a for ep in peers for a in ("--zenoh-connect", ep)),
                ),
                nice=VISION_NICE,
            )
            poses[v.name] = PoseStream(clock, keep=200_000, restamp_clock=restamp).subscribe(
                session, v.name
            )
            subscribers.append(
                session.declare_subscriber(
                    keys.vision_observation(v.name), observations[v.name].on_sample
                )
            )
        (run_dir / "processes.json").write_text(json.dumps(sup.manifest(), indent=2) + "\n")
        for name in names:
            if poses[name].wait_first(args.startup_timeout_s) is None:
                raise RuntimeError(
                    f"{name}: no motion-capture pose within {args.startup_timeout_s:.0f} s"
                )
            if not observations[name].wait_first(args.startup_timeout_s):
                raise RuntimeError(
                    f"{name}: no vision observation within {args.startup_timeout_s:.0f} s"
                )
        onboard: dict[str, Callable[[], None] | None] = dict.fromkeys(names)
        if args.onboard == "child":
            onboard.update(start_onboards(args, fleet, sup, links, peers, onboard_listen, run_dir))
        (run_dir / "processes.json").write_text(json.dumps(sup.manifest(), indent=2) + "\n")
        params = {"claim_ttl": 10.0, "livelock": 120.0, "aside_for": 5.0}
        planner = FleetPlanner(
            fleet,
            heuristic=args.heuristic,
            claim_ttl=params["claim_ttl"],
            livelock=params["livelock"],
            aside_for=params["aside_for"],
        )
        recorder = RunRecorder(run_dir / RECORDING_NAME, clock)
        # from here on a killed run leaves a summary that says "running", never "ok"
        periodic = PeriodicSummary(
            run_dir / SUMMARY_NAME,
            lambda: running_fleet_summary(fleet, results, clock.now_s(), wall0),
        ).start()
        recorder.attach(MISSION_ATTACHMENT, args.mission_path.read_bytes())
        recorder.add_metadata(
            "run",
            {"heuristic": args.heuristic, "speed": str(args.speed), "fleet": "true",
             "vehicles": ",".join(names), "mode": "sitl" if args.sitl else "vehicles", "duration_s": str(args.duration_s),
             **{k: str(x) for k, x in params.items()}},
        )  # fmt: skip
        for v in fleet.vehicles:
            poses[v.name].add_listener(_pose_recorder(recorder, keys.mocap_pose(v.name)))

        # each OnboardClient publishes its vehicle's FlightCommands on rhtl/<v>/planner/decision;
        # the fleet's claims go out here
        claim_pubs = {v: session.declare_publisher(keys.planner_claim(v)) for v in names}

        def publish(fd: FleetDecision) -> None:
            fleet_decisions.append(fd)
            claim_pubs[fd.vehicle].put(json.dumps(claim_message(fd, clock.now_s())).encode())

        def decision_sink(name: str) -> Callable[[dict[str, Any]], None]:
            def sink(doc: dict[str, Any]) -> None:
                decisions[name].append(doc)

            return sink

        def journal(doc: dict[str, Any]) -> None:
            recorder.write_json(JOURNAL_TOPIC, doc)  # schema rhtl.Json (SCHEMAS knows it)

        lock = threading.Lock()
        runners: list[MissionRunner] = []
        for v in fleet.vehicles:
            flight = OnboardClient(session, clock, vehicle=v.name, check_alive=onboard[v.name])
            flights.append(flight)
            flight.wait_ready(args.startup_timeout_s)
            ctl = FleetVehicleController(planner, v.name, clock, lock, publish, journal=journal)
            poses[v.name].add_listener(ctl.on_pose)
            runner = MissionRunner(
                v.mission, ctl, flight, poses[v.name], observations[v.name], clock,
                duration_s=args.duration_s, on_decision=decision_sink(v.name),
            )  # fmt: skip
            results[v.name] = runner.result
            runners.append(runner)
        errors: list[str] = []

        def fly(r: MissionRunner, name: str) -> None:
            try:
                r.run()
            except Exception as exc:  # one vehicle's failure is reported, the others fly on
                log.exception("%s failed", name)
                errors.append(f"{name}: {type(exc).__name__}: {exc}")

        threads.extend(
            threading.Thread(target=fly, args=(r, v), name=f"runner-{v}", daemon=True)
            for r, v in zip(runners, names, strict=True)
        )
        for t in threads:
            t.start()
        while any(t.is_alive() for t in threads):
            for t in threads:
                t.join(0.5)
            # the SITL and vision are the whole fleet's; a lost onboard fails its vehicle only
            if any(c.poll() is not None for c in sup.children if not c.name.startswith("onboard-")):
                sup.check_alive()
        failure = "; ".join(errors)
    except KeyboardInterrupt:
        interrupted = True
        failure = "interrupted (Ctrl-C or SIGTERM)"
        failure += land_fleet(flights, threads, failure, world_alive=True)
    except Exception as exc:  # any part failing: one line, still write what we have
        log.debug("fleet run failed", exc_info=True)
        failure = f"{type(exc).__name__}: {exc}"
        print(f"rhtl run: {failure}", file=sys.stderr)
        sitl_dead = any(c.name == "sitl" and c.poll() is not None for c in sup.children)
        failure += land_fleet(flights, threads, failure, world_alive=not sitl_dead)
    finally:
        shutting_down.enter_context(
            ignore_interrupts("closing the children and the record, then writing summary.json")
        )
        if periodic is not None:
            periodic.stop()
        sim_s = clock.now_s() if clock is not None else 0.0
        failsafes = {
            v.name: flight_stats(f)[1] for v, f in zip(fleet.vehicles, flights, strict=False)
        }
        for f in flights:
            with contextlib.suppress(Exception):
                f.close()
        for ps in poses.values():
            with contextlib.suppress(Exception):
                ps.close()
        if session is not None:
            stats = sitl_stats(session) if args.sitl else None
            for s in subscribers:
                with contextlib.suppress(Exception):
                    s.undeclare()
            with contextlib.suppress(Exception):
                session.close()
        sup.close()
        if recorder is not None:
            with contextlib.suppress(Exception):
                recorder.close()
    try:
        summary = fleet_summary(
            fleet, results, poses, fleet_decisions, stats, failure, sim_s, failsafes=failsafes
        )
    except Exception as exc:  # the summary is written whatever killed the run
        log.exception("summarising the fleet run")
        failure = failure or f"summary failed: {type(exc).__name__}: {exc}"
        summary = {"status": "failed", "reason": failure, "mission": fleet.name,
                   "sim_s": round(sim_s, 2), "violations": None, "vehicles": {}}  # fmt: skip
    summary["wall_s"] = round(time.monotonic() - wall0, 2)
    if interrupted and summary["status"] == "failed":
        summary["status"] = "interrupted"
    for vname in names:
        vdir = run_dir / vname
        vdir.mkdir(parents=True, exist_ok=True)
        if vname in summary["vehicles"]:
            write_summary(vdir / SUMMARY_NAME, summary["vehicles"][vname])
        with (vdir / "decisions.jsonl").open("w") as fh:
            for doc in decisions[vname]:
                fh.write(json.dumps(doc) + "\n")
    write_summary(run_dir / SUMMARY_NAME, summary)
    shutting_down.close()
    if args.plot:
        from ground_station.plot import plot_trajectory

        plot_trajectory(
            fleet.shared,
            run_dir / "trajectory.png",
            vehicle_cells={v: [x.cell for x in results[v].visited] for v in names},
            vehicle_tracks_enu_m={v: [p.pos_enu_m[:2] for p in poses[v].track] for v in names},
            title=f"{fleet.name} ({len(names)} vehicles, {summary['status']})",
        )
    print(json.dumps(summary))
    if summary["status"] == "ok":
        return EXIT_OK
    if interrupted:
        return EXIT_INTERRUPTED
    # a part failed (a child, a vehicle's onboard process lost): 1, as for one vehicle
    return EXIT_FAILED if failure or summary["status"] == "failed" else EXIT_ABORTED


LAND_WAIT_S = 60.0  # wall seconds the runners get to land after an interrupt or a death


def land_fleet(
    flights: Sequence[Any], threads: Sequence[threading.Thread], why: str, world_alive: bool
) -> str:
    """After a Ctrl-C/SIGTERM or a dead SITL/vision child: every vehicle in the air is told
    to land (``OnboardClient.abort``: its runner's waits raise, and the runner lands it) and,
    while the world still runs, the runners are given :data:`LAND_WAIT_S` to put them down,
    a further Ctrl-C only printing a notice and two within 2 s abandoning the wait, as for
    one vehicle (:func:`finish_landing_on_interrupt`). Returns what to add to the reason."""
    for f in flights:
        try:
            f.abort("interrupted" if "interrupted" in why else "child_exited", why)
        except Exception as exc:  # one vehicle's link must not keep the others in the air
            log.error("telling a vehicle to land: %s", exc)
    if not world_alive:
        return "; the SITL is gone: nothing to land"
    abandoned: list[bool] = []
    try:
        with finish_landing_on_interrupt(on_abandon=lambda: abandoned.append(True)):
            deadline = time.monotonic() + LAND_WAIT_S
            for t in threads:
                t.join(max(0.0, deadline - time.monotonic()))
    except KeyboardInterrupt:
        pass
    if abandoned:
        return "; the landing was abandoned by another one within 2 s: vehicles may still be in the air"
    if any(t.is_alive() for t in threads):
        return f"; not every vehicle had landed within {LAND_WAIT_S:.0f} s"
    return "; every vehicle was landed"


def running_fleet_summary(
    fleet: Fleet, results: Mapping[str, RunResult], sim_s: float, wall0: float
) -> dict[str, Any]:
    """The fleet's summary while it flies (rewritten every 2 s): never "ok", and cheap
    (safety and separation are judged once, at the end)."""
    return {
        "status": RUNNING,
        "reason": "the run has not ended (if it is not running, it was killed here)",
        "mission": fleet.name,
        "sim_s": round(sim_s, 2),
        "wall_s": round(time.monotonic() - wall0, 2),
        "violations": None,
        "vehicles": {
            v: {
                "vehicle": v,
                "status": RUNNING,
                "served": len(r.served),
                "cells_visited": len(r.visited),
                "decisions": len(r.decisions),
            }
            for v, r in results.items()
        },
    }


def start_onboards(
    args: RunArgs,
    fleet: Fleet,
    sup: ProcessSupervisor,
    links: dict[str, str],
    connect: list[str],
    listen: dict[str, str],
    run_dir: Any,
) -> dict[str, Callable[[], None]]:
    """One ``rhtl onboard FLEET.toml --vehicle NAME`` child per vehicle (its autopilot
    ``links[NAME]``, its ``DIR/NAME/flight.tlog``, the SITL's clock with ``--sitl``, a zenoh
    listener ``listen[NAME]`` if given, for its motion-capture bridge), all started before
    any is waited for; returns each vehicle's ``check_alive`` for its
    :class:`~rhtl.onboard_client.OnboardClient`. Link loss as for one vehicle
    (:func:`ground_station.run_stack.onboard_argv`: three missed heartbeats)."""
    children = {}
    for v in fleet.vehicles:
        (run_dir / v.name).mkdir(parents=True, exist_ok=True)
        argv = [str(args.mission_path), "--vehicle", v.name, "--autopilot", links[v.name],
                "--tlog", str(run_dir / v.name / "flight.tlog"),
                "--link-lost-s", f"{LINK_LOST_S:g}",
                "--startup-timeout-s", f"{args.startup_timeout_s:g}"]  # fmt: skip
        argv += [a for ep in connect for a in ("--zenoh-connect", ep)]
        if v.name in listen:
            argv += ["--zenoh-listen", listen[v.name]]
        if args.sitl:
            argv.append("--sim-clock")
        if args.signing_key:
            argv += ["--signing-key", args.signing_key]
        if args.setpoint_on_pose:
            argv.append("--setpoint-on-pose")
        children[v.name] = sup.start(f"onboard-{v.name}", rhtl_argv("onboard", *argv))
    for child in children.values():
        child.wait_for_json_event("ready", timeout_s=args.startup_timeout_s)
    return {name: child_alive_check(child) for name, child in children.items()}


def require_real_vehicles(fleet: Fleet) -> None:
    """A fleet flown without ``--sitl`` needs each vehicle's autopilot (``link``) and motion
    capture (``mocap``); raises :class:`MissionError` naming the vehicle and the key."""
    for v in fleet.vehicles:
        for key, value, what in (
            ("link", v.link, 'its autopilot URL, e.g. "udpin://0.0.0.0:14541"'),
            ("mocap", v.mocap, 'its rigid body, e.g. "natnet://10.0.0.5?rigid_body=2", or "zenoh"'),
        ):
            if value is None:
                raise MissionError(
                    fleet.source,
                    f"[[vehicles]] #{v.index + 1} '{v.name}'.{key}",
                    f"missing: a real fleet (rhtl run without --sitl) needs {what}; "
                    "or fly the bundled SITL with --sitl",
                )


def claim_message(fd: FleetDecision, t_s: float) -> dict[str, Any]:
    """What a fleet planner publishes on ``rhtl/<vehicle>/planner/claim`` after a decision:
    its reservation and its claims (a planner elsewhere would build its book from these)."""
    d = fd.decision
    return {
        "vehicle": fd.vehicle,
        "t_s": t_s,
        "cell": list(d.cell),
        "next_cell": list(d.next_cell),
        "claims": [[r, list(c)] for r, c in fd.claims],
        "released": [[r, list(c)] for r, c in fd.released],
        "served": [[r, list(c)] for r, c in fd.served],
        "waiting_on": list(fd.waiting_on),
    }


def _pose_recorder(recorder: RunRecorder, topic: str) -> Callable[[MocapPose], None]:
    def record(p: MocapPose) -> None:
        doc = {"t_s": p.t_s, "pos_enu_m": list(p.pos_enu_m), "seq": p.seq,
               "quat_enu_flu_wxyz": list(p.quat_enu_flu_wxyz)}  # fmt: skip
        recorder.write_json(topic, doc, t_s=p.t_s)

    return record


def _judge_vehicles(
    fleet: Fleet,
    results: Mapping[str, RunResult],
    poses: Mapping[str, PoseStream],
    failsafes: Mapping[str, Sequence[Any]],
    truth: Mapping[str, Sequence[dict[str, Any]]] | None = None,
) -> dict[str, tuple[Outcome, list[dict[str, Any]], float | None, list[Any]]]:
    """Each vehicle's (outcome, avoidance violations, min distance to avoid, failsafes);
    ``truth``: the SITL's entries on each vehicle's true position, judged when the
    motion-capture track shows none."""
    visits = sorted((x for r in results.values() for x in r.visited), key=lambda x: x.t_s)
    takeoffs = [r.t_takeoff_s for r in results.values() if r.t_takeoff_s is not None]
    timeline = avoid_timeline_from_mission(fleet.shared, visits, t0_s=min(takeoffs, default=0.0))
    out = {}
    for v in fleet.names:
        res = results[v]
        track = list(poses[v].track) if v in poses else []
        tracked, min_d = track_safety(fleet.shared.grid, track, timeline)
        own = [dict(x) for x in judged_violations(tracked, (truth or {}).get(v))]
        fs = [*res.failsafes, *failsafes.get(v, ())]
        out[v] = (judge_outcome(res.status, res.reason, own, fs, res.end), own, min_d, fs)
    return out


def fleet_summary(
    fleet: Fleet,
    results: dict[str, RunResult],
    poses: dict[str, PoseStream],
    fleet_decisions: list[FleetDecision],
    stats: dict[str, Any] | None,
    failure: str,
    sim_s: float,
    failsafes: Mapping[str, Sequence[Any]] | None = None,
) -> dict[str, Any]:
    """The fleet's summary from the runners, the motion-capture tracks, the flight
    interfaces' failsafes and the SITL's counters (pure; see the module docstring for what
    makes a run "ok").

    Each vehicle is judged as one vehicle is (:func:`judge_outcome`): its own track against
    the avoidance cells (``track_safety``, the mission file's schedule with every vehicle's
    visits), its failsafes and its runner's status; a vehicle that entered an avoidance
    cell or was landed by a failsafe is never ``ok``, and neither is the fleet."""
    names = fleet.names
    violations: list[str] = []
    sitl_fleet = (stats or {}).get("fleet") or {}
    judged = _judge_vehicles(
        fleet, results, poses, failsafes or {}, sitl_fleet.get("truth_violations")
    )
    served_by: dict[str, list[Any]] = {}
    for fd in fleet_decisions:
        for r, c in fd.served:
            served_by.setdefault(f"{r}@{c[0]},{c[1]}", []).append(fd.vehicle)
        for r, c in fd.served_again:
            violations.append(f"{r} at {list(c)} served again by {fd.vehicle}")
    for key, who in served_by.items():
        if len(who) > 1:
            violations.append(f"{key} served {len(who)} times ({', '.join(who)})")
    # the minimum distance between two vehicles over the flight, from motion capture
    # (tracks sampled on a common 0.05 s grid of their own time stamps)
    min_d, pair = math.inf, None
    shared_cell: list[tuple[float, str, str, list[int]]] = []
    sampled = {
        v: {round(p.t_s / 0.05): p.pos_enu_m for p in (poses[v].track if v in poses else ())}
        for v in names
    }
    for i, a in enumerate(names):
        for b in names[i + 1 :]:
            grid = fleet.shared.grid
            for k in sampled[a].keys() & sampled[b].keys():
                pa, pb = sampled[a][k], sampled[b][k]
                d = math.dist(pa, pb)
                if d < min_d:
                    min_d, pair = d, (a, b)
                ca, cb = grid.cell_at_enu_m(pa[0], pa[1]), grid.cell_at_enu_m(pb[0], pb[1])
                if ca is not None and ca == cb and min(pa[2], pb[2]) > 0.3:
                    shared_cell.append((round(k * 0.05, 2), a, b, list(ca)))
    if shared_cell:
        t0, a0, b0, where = shared_cell[0]
        violations.append(
            f"{a0} and {b0} in one cell {where} at t={t0} s ({len(shared_cell)} samples)"
        )
    for col in sitl_fleet.get("collisions", []):
        violations.append(
            f"collision between {col['a']} and {col['b']} at t={col['t_s']:.2f} s "
            f"({col['distance_m']:.3f} m)"
        )
    for v in names:
        for x in judged[v][1]:
            violations.append(f"{v} entered avoidance cell {x['cell']} at t={x['t_s']} s")
    if violations:  # as for one vehicle: a violation is the status whatever else happened
        status = "violated"
    elif failure:
        status = "failed"
    elif all(judged[v][0].status == "ok" for v in names):
        status = "ok"
    else:
        status = next(judged[v][0].status for v in names if judged[v][0].status != "ok")
        failure = "; ".join(
            f"{v}: {judged[v][0].status}"
            + (f" ({judged[v][0].reason})" if judged[v][0].reason else "")
            for v in names
            if judged[v][0].status != "ok"
        )
    vehicles = {}
    for v in names:
        res = results[v]
        outcome, own_violations, own_min_d, own_failsafes = judged[v]
        ms = res.planner_ms
        vehicles[v] = {
            "vehicle": v,
            **outcome.to_json_dict(),
            "violations": own_violations,
            "min_distance_to_avoid_m": None if own_min_d is None else round(own_min_d, 4),
            "failsafes": own_failsafes,
            "served": [{"request": s.request, "cell": list(s.cell), "t_s": round(s.t_s, 2)} for s in res.served],
            "cells_visited": len(res.visited),
            "decisions": len(res.decisions),
            "planner_ms": None if not ms else {
                "p50": round(statistics.median(ms), 3),
                "p99": round(sorted(ms)[min(len(ms) - 1, round(0.99 * (len(ms) - 1)))], 3),
                "max": round(max(ms), 3),
            },
        }  # fmt: skip
    return {
        "status": status,
        "reason": failure or (violations[0] if violations else ""),
        "mission": fleet.name,
        "sim_s": round(sim_s, 2),
        "served_by": served_by,
        "min_distance_m": None if math.isinf(min_d) else round(min_d, 3),
        "min_distance_pair": pair,
        "sitl_min_distance_m": sitl_fleet.get("min_distance_m"),
        "violations": violations,
        "vehicles": vehicles,
    }
