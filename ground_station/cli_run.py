"""``rhtl run MISSION.toml``: fly a whole mission end to end, recorded, summarised, plotted.

``rhtl run MISSION.toml [--sitl | --autopilot URL --mocap MOCAP_URL] [--duration-s T]
[--speed X] [--record DIR]``

Design decisions:

* The processes and connections (SITL or bridge, vision, zenoh session, clock) are
  :mod:`ground_station.run_stack`'s; the command line is :mod:`ground_station.run_args`';
  the online loop is :mod:`ground_station.mission_runner`'s. This module wires them, owns
  the exit status, and writes what a run leaves behind.
* Everything that can be refused is refused before anything moves: bad arguments and
  invalid missions exit 2, an unsatisfiable global mission exits 3 (the planner is built
  before the SITL starts). An aborted or stuck planner lands and exits 4; a failure of a part
  (a child exiting, the autopilot refusing) lands if it can and exits 1; Ctrl-C or SIGTERM
  lands, stops the children and exits 130. In every case the recording, ``summary.json``
  and the figure are written for what was flown.
* Progress goes to stderr (:mod:`ground_station.run_console`: a live status block on a
  terminal, plain lines otherwise) and ends with a short human summary; the JSON is in
  ``summary.json``, rewritten every two seconds while flying with status ``running``
  (:mod:`ground_station.summary_file`), and on stdout only with ``--json``.
* ``--live [PORT]`` serves the recording's channels over Foxglove's WebSocket protocol
  while flying (the recorder's second sink); the port is tried before anything starts.
* Keeping time at ``--speed 5`` on a small machine: zenoh downsamples camera frames and
  clock ticks on ingress (:func:`~ground_station.run_stack.open_ground_session`), the clock extrapolates between ticks
  (:func:`rhtl.clock_source.follow_sim_clock`), the SITL's pacer slows down instead of bursting
  (its ``--max-lag-ms``), the GIL switch interval is 0.5 ms, this process and
  the SITL run at nice -5 when allowed and the vision process 10 below them. The failsafe
  limits are the flight interface's, in simulated seconds, except link loss: three missed
  1 Hz heartbeats (as MAVSDK) instead of one and a half.
"""

from __future__ import annotations

import contextlib
import json
import logging
import os
import sys
import time
from pathlib import Path
from typing import Any

from ground_station.cli_replay import planner_fingerprint
from ground_station.lockstep_planner import PlannerLockstep
from ground_station.mission_runner import MissionRunner, ObservationBuffer, RunResult
from ground_station.recording import MISSION_ATTACHMENT, RECORDING_NAME, RUN_TOPIC, RunRecorder
from ground_station.run_args import RunArgs, UsageError, parse_args
from ground_station.run_console import RunConsole, summary_lines
from ground_station.run_guards import ChildWatch, finish_landing_on_interrupt, ignore_interrupts
from ground_station.run_outcome import judge_outcome
from ground_station.run_stack import (
    Stack,
    make_flight,
    sitl_stats,
    start_stack,
    subscribe_inputs,
    wait_inputs,
)
from ground_station.run_summary import (
    avoid_timeline_from_floor,
    avoid_timeline_from_mission,
    build_summary,
    flight_stats,
    percentiles_ms,
)
from ground_station.summary_file import RUNNING, SUMMARY_NAME, PeriodicSummary, write_summary
from rhtl.fleet import Fleet, load_fleet
from rhtl.mission import (
    Mission,
    MissionError,
    load_mission,
    require_camera,
    require_flight_triggers,
)
from rhtl.pose_stream import PoseStream
from rhtl.processes import ProcessSupervisor, terminate_on_sigterm

log = logging.getLogger(__name__)

__all__ = ["UsageError", "fly", "main", "parse_args"]

EXIT_OK, EXIT_FAILED, EXIT_BAD_INPUT, EXIT_UNSAT, EXIT_ABORTED, EXIT_INTERRUPTED = (
    0,
    1,
    2,
    3,
    4,
    130,
)
RUN_NICE = -5


def main(argv: list[str]) -> int:
    try:
        args = parse_args(argv)
    except SystemExit as exc:  # --help (0) or argparse's error (2), already printed
        return int(exc.code or 0)
    except UsageError as exc:
        print(f"rhtl run: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    try:
        fleet = load_fleet(args.mission_path)
        if fleet.is_fleet and args.lockstep:
            print(
                f"rhtl run: {args.mission_path}: --lockstep is for one vehicle, "
                "this is a fleet file",
                file=sys.stderr,
            )
            return EXIT_BAD_INPUT
        if fleet.is_fleet:
            return _run_fleet(args, fleet)
        if not args.sitl and args.autopilot:  # a fleet's links: cli_run_fleet, per vehicle
            from rhtl.link_policy import unsigned_link_warning
            from rhtl.security.environment import lab_signing_key_hex

            key = args.signing_key or lab_signing_key_hex()
            warning = unsigned_link_warning(args.autopilot, key, args.insecure)
            if warning:
                print(f"rhtl run: {warning}", file=sys.stderr)
        mission = load_mission(args.mission_path)
        require_flight_triggers(mission)
        require_camera(mission)  # the SITL renders and vision classifies: colours must separate
    except MissionError as exc:
        print(f"rhtl run: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    try:
        from ground_station.planner.controller import RecedingHorizonController, Unsatisfiable
        from ground_station.planner.ltl import LtlSyntaxError, NotCoSafeError

        controller = RecedingHorizonController(mission, heuristic=args.heuristic)
    except Unsatisfiable as exc:
        print(
            f"rhtl run: {mission.source}: the global mission is unsatisfiable: {exc}",
            file=sys.stderr,
        )
        return EXIT_UNSAT
    except MissionError as exc:  # e.g. a misspelt proposition: names the file itself
        print(f"rhtl run: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except (LtlSyntaxError, NotCoSafeError) as exc:  # as rhtl plan says it
        print(f"rhtl run: {mission.source}: [spec].global: {exc}".replace("\n", " "),
              file=sys.stderr)  # fmt: skip
        return EXIT_BAD_INPUT
    except ValueError as exc:
        print(f"rhtl run: {mission.source}: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    if not _record_dir_made(args):
        return EXIT_BAD_INPUT
    if args.live_port is not None:
        from ground_station.replay_live import check_port

        try:
            check_port(args.live_port)
        except OSError as exc:
            print(f"rhtl run: --live {args.live_port}: {exc}", file=sys.stderr)
            return EXIT_BAD_INPUT
    return fly(args, mission, controller)


GIL_SWITCH_INTERVAL_S = 0.0005


def _record_dir_made(args: RunArgs) -> bool:
    """Create ``--record`` before anything starts; False (after a one-line error) if it cannot be."""
    try:
        args.record.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        print(
            f"rhtl run: --record {args.record}: cannot create the directory ({exc})",
            file=sys.stderr,
        )
        return False
    return True


def _run_fleet(args: RunArgs, fleet: Fleet) -> int:
    """A fleet file: every vehicle (:mod:`ground_station.cli_run_fleet`), after the same
    checks as for one vehicle, for each vehicle."""
    from ground_station.cli_run_fleet import run_fleet
    from ground_station.planner.controller import Unsatisfiable
    from ground_station.planner.fleet_planner import FleetPlanner
    from ground_station.planner.ltl import LtlSyntaxError, NotCoSafeError

    for v in fleet.vehicles:
        require_flight_triggers(v.mission)
        require_camera(v.mission)
    try:
        FleetPlanner(fleet, heuristic=args.heuristic)
    except (Unsatisfiable, LtlSyntaxError, NotCoSafeError) as exc:
        print(f"rhtl run: {fleet.source}: a vehicle's global mission: {exc}", file=sys.stderr)
        return EXIT_UNSAT if isinstance(exc, Unsatisfiable) else EXIT_BAD_INPUT
    if not _record_dir_made(args):
        return EXIT_BAD_INPUT
    with terminate_on_sigterm():  # SIGTERM lands the fleet as Ctrl-C does
        return run_fleet(args, fleet)


def fly(args: RunArgs, mission: Mission, controller: Any) -> int:
    # Many threads share this process (setpoint loop, mocap, MAVLink, vision input, the
    # recorder); with the default 5 ms GIL switch interval a thread woken by a message can
    # wait several intervals, i.e. tens of ms of simulated time at --speed 5.
    sys.setswitchinterval(GIL_SWITCH_INTERVAL_S)
    _raise_priority()
    run_dir = args.record
    wall0 = time.monotonic()
    console = None if args.quiet else RunConsole(sys.stderr)
    progress = None if console is None else (lambda line: print(line, file=sys.stderr, flush=True))
    periodic: PeriodicSummary | None = None
    result = RunResult()
    poses = PoseStream(keep=1)  # replaced once the clock exists
    recorder: RunRecorder | None = None
    stack: Stack | None = None
    flight: Any = None
    observations = ObservationBuffer()
    floor: list[Any] = []
    exit_code = EXIT_OK
    watch: ChildWatch | None = None
    sup = ProcessSupervisor(log_dir=run_dir / "logs")
    shutting_down = contextlib.ExitStack()  # from the clean-up to the written summary
    try:
        with terminate_on_sigterm():
            try:
                if console is not None:
                    console.phase("starting", "SITL, vision" if args.sitl else "bridge, vision")
                stack = start_stack(args, args.mission_path, sup)
                if console is not None:
                    console.phase("connecting", "waiting for motion capture and vision")
                    stack.subscribers += [
                        stack.session.declare_subscriber(key, cb)
                        for key, cb in console.zenoh_listeners().items()
                    ]
                poses = PoseStream(
                    stack.clock, keep=200_000, restamp_clock=None if args.sitl else stack.clock
                )
                observations = ObservationBuffer(restamp_clock=None if args.sitl else stack.clock)
                (run_dir / "processes.json").write_text(json.dumps(sup.manifest(), indent=2) + "\n")
                recorder = RunRecorder(
                    run_dir / RECORDING_NAME, stack.clock, mission=mission, live_port=args.live_port
                )
                if progress is not None and args.live_port is not None:
                    progress(f"rhtl run: Foxglove live on ws://127.0.0.1:{recorder.live_port}")
                # from here on a killed run leaves a summary that says "running", never "ok"
                # (the closure reads result and flight as they are rebound below)
                periodic = PeriodicSummary(
                    run_dir / SUMMARY_NAME,
                    lambda: _running_summary(
                        args, mission, result, poses, floor, flight, wall0, stack
                    ),
                ).start()
                recorder.attach(MISSION_ATTACHMENT, args.mission_path.read_bytes())
                recorder.add_metadata(
                    "run",
                    {
                        "heuristic": args.heuristic,
                        "speed": str(args.speed),
                        "duration_s": str(args.duration_s),
                        "mode": "sitl" if args.sitl else "autopilot",
                        "mission": mission.name,
                        "planner_fingerprint": planner_fingerprint(),
                    },
                )
                # zenoh has downsampled the frames already; --frame-every 0: no frames at all
                # on a real flight, record the observations as the runner re-stamped them, so a
                # replay selects exactly the observations the flight did
                recorder.subscribe(
                    stack.session,
                    mocap=False,
                    observations=args.sitl,
                    frame_every=1,
                    frames=args.frame_every > 0,
                )
                if not args.sitl:
                    observations.add_listener(recorder.write_observation)
                subscribe_inputs(stack, poses, observations, floor)
                stack.pose_source.add_listener(recorder.write_pose)
                wait_inputs(sup, poses, observations, args.startup_timeout_s, need_vision=True)
                flight = make_flight(args.mission_path, stack, args, run_dir, sup)
                (run_dir / "processes.json").write_text(json.dumps(sup.manifest(), indent=2) + "\n")
                watch = ChildWatch(sup, lambda why: _land_for(flight, why)).start()
                recorder.write_json(RUN_TOPIC, {"event": "take_off", "t_s": stack.clock.now_s()})
                lockstep = _planner_lockstep(args, stack, flight)
                runner = MissionRunner(
                    mission,
                    controller,
                    flight,
                    poses,
                    observations,
                    stack.clock,
                    duration_s=args.duration_s,
                    on_decision=_decision_sink(recorder, stack.session, console),
                    progress=None if console is not None else progress,
                    land_guard=lambda: finish_landing_on_interrupt(
                        on_abandon=lambda: setattr(result, "end", "landing_abandoned")
                    ),
                    lockstep=lockstep,
                )
                runner.result = result
                runner.run()
                death = watch.check_now()
                if death is not None:
                    result.status, result.end = "failed", "child_exited"
                    was = f" (the run then: {result.reason})" if result.reason else ""
                    if death.startswith("onboard"):
                        landed = "the autopilot's own offboard-loss failsafe lands the vehicle"
                    elif death.startswith("sitl"):
                        landed = "the simulated vehicle went with it"
                    elif result.t_takeoff_s is None:
                        landed = "before the take-off"
                    else:
                        landed = "the vehicle was landed"
                    result.reason = f"{death}; {landed}{was}"
                    result.failsafes.append(
                        {"t_s": round(stack.clock.now_s(), 4), "kind": "child_exited",
                         "detail": death}
                    )  # fmt: skip
                exit_code = {"ok": EXIT_OK, "aborted": EXIT_ABORTED, "stuck": EXIT_ABORTED}.get(
                    result.status, EXIT_FAILED
                )
            except KeyboardInterrupt:
                result.status, result.reason = "interrupted", "interrupted (Ctrl-C or SIGTERM)"
                if result.end == "landing_abandoned":
                    result.reason += (
                        "; the landing was abandoned by another one within 2 s: the vehicle "
                        "may still be in the air"
                    )
                exit_code = EXIT_INTERRUPTED
            except (
                Exception
            ) as exc:  # any part failing: report it on one line, still write what we have
                log.debug("run failed", exc_info=True)
                result.status, result.reason = "failed", f"{type(exc).__name__}: {exc}"
                result.end = result.end or (
                    "child_exited" if type(exc).__name__ == "ChildError" else "exception"
                )
                exit_code = EXIT_FAILED
                print(f"rhtl run: {result.reason}", file=sys.stderr)
    finally:
        shutting_down.enter_context(
            ignore_interrupts("closing the children and the record, then writing summary.json")
        )
        if watch is not None:
            watch.stop()
        if periodic is not None:
            periodic.stop()
        if console is not None:
            console.close()
        sim_s = stack.clock.now_s() if stack is not None else 0.0
        _close_quietly(flight)
        stats = sitl_stats(stack.session) if stack is not None and args.sitl else None
        if recorder is not None:
            _quietly(
                lambda: recorder.write_json(
                    RUN_TOPIC, {"event": "end", "status": result.status, "t_s": sim_s}
                ),
                "recording the end",
            )
        if stack is not None:
            for close in stack.closers:
                try:
                    close()
                except Exception as exc:  # shutting down: report, carry on
                    log.warning("closing %s: %s", close, exc)
            for sub in stack.subscribers:
                with contextlib.suppress(Exception):
                    sub.undeclare()
        if recorder is not None:
            _quietly(recorder.close, "closing the recording")
        if stack is not None:
            with contextlib.suppress(Exception):
                stack.session.close()
        sup.close()
    try:
        summary = _summarise(args, mission, result, poses, floor, flight, wall0, sim_s)
    except Exception as exc:  # never lose the summary: write what is known, say why
        log.exception("summarising the run")
        result.status, result.end = "failed", "exception"
        result.reason = f"summary failed: {type(exc).__name__}: {exc}; run: {result.reason}"
        # unknown, not none: a failed summary must not read as a clean track
        summary = {"mission": mission.name, "violations": None, "failsafes": [], "served": []}
    # on the SITL, safety is also judged on the vehicle's true position (a biased or forged
    # tracker can keep the motion-capture track out of a cell the vehicle was in)
    truth = (stats or {}).get("truth_violations")
    summary["violations_truth"] = truth
    summary["min_distance_to_avoid_truth_m"] = (stats or {}).get("truth_min_distance_to_avoid_m")
    judged = summary["violations"] or [{**v, "source": "sitl truth"} for v in truth or ()]
    outcome = judge_outcome(result.status, result.reason, judged, summary["failsafes"], result.end)
    summary.update(outcome.to_json_dict())
    exit_code = outcome.exit_code if exit_code != EXIT_INTERRUPTED else EXIT_INTERRUPTED
    if stats is not None:
        summary["sitl"] = stats
    if recorder is not None:  # what the recorder refused (did not decode) or failed to write
        summary["recorder"] = {
            "rejected": dict(recorder.rejected),
            "errors": recorder.errors,
            "flushes": recorder.flushes,
        }
    write_summary(run_dir / SUMMARY_NAME, summary)
    shutting_down.close()
    if args.plot and result.visited:
        _plot(mission, result, poses, run_dir)
    if args.json:
        print(json.dumps(summary))
    if progress is not None:
        for line in summary_lines(summary, str(run_dir)):
            progress(line)
    return exit_code


def _planner_lockstep(args: RunArgs, stack: Stack, flight: Any) -> PlannerLockstep | None:
    """``--lockstep``: the planner's answers (before the take-off: the SITL waits for a
    planner only once it has answered), hooked to the onboard client's command acks."""
    if not args.lockstep:
        return None
    lockstep = PlannerLockstep(stack.session)
    stack.subscribers.append(lockstep)  # undeclared with the session's other declarations
    flight.on_command_acked = lockstep.command_acked
    return lockstep


def _raise_priority() -> None:
    """Ask for a higher scheduling priority (nice -5) before any thread exists, so every
    thread of this process and the SITL child inherit it: when the CPU is short, the
    setpoint loop and motion-capture handling must win over batch work, as an autopilot's
    own control loops do. Without the privilege this is skipped (and logged)."""
    try:
        os.nice(RUN_NICE)
    except OSError as exc:
        log.info("running at normal priority (%s)", exc)


def _running_summary(
    args: RunArgs,
    mission: Mission,
    result: RunResult,
    poses: PoseStream,
    floor: list[Any],
    flight: Any,
    wall0: float,
    stack: Stack,
) -> dict[str, Any]:
    """The summary of the flight so far; never "ok" (the run has not ended). Safety is not
    judged here: ``track_safety`` over a whole flight's track costs ~0.35 s of CPU (18 000
    poses), taken from the setpoint and motion-capture threads every period; it is judged
    once, at the end (``violations`` and ``min_distance_to_avoid_m`` are null until then)."""
    no_track = PoseStream(stack.clock, keep=1)
    doc = _summarise(args, mission, result, no_track, [], flight, wall0, stack.clock.now_s())
    doc["status"] = RUNNING
    doc["reason"] = "the run has not ended (if it is not running, it was killed here)"
    doc["violations"] = doc["min_distance_to_avoid_m"] = None
    doc["poses"] = len(poses.track)
    return doc


def _decision_sink(recorder: RunRecorder, session: Any, console: RunConsole | None = None):
    """Decisions go to the recording and the terminal; the flight interface gets its typed
    command from the :class:`rhtl.onboard_client.OnboardClient` on
    :func:`rhtl.keys.planner_decision`."""

    def sink(doc: dict[str, Any]) -> None:
        recorder.write_decision(doc)
        if console is not None:
            console.decision(doc)

    return sink


def _flight_link(flight: Any) -> Any:
    """The MAVLink link's counters as the flight interface reported them (or None)."""
    stats = getattr(flight, "stats", None) if flight is not None else None
    if isinstance(stats, dict):
        return stats.get("link")
    return getattr(flight, "link_stats", None) if flight is not None else None


def _land_for(flight: Any, why: str) -> None:
    """A child exited in flight: the flight interface lands (``child_exited``)."""
    abort = getattr(flight, "abort", None)
    if abort is not None:
        abort("child_exited", why)


def _quietly(fn: Any, what: str) -> None:
    """Shutting down: a failing step is logged, never allowed to lose ``summary.json``."""
    try:
        fn()
    except Exception as exc:
        log.warning("%s: %s: %s", what, type(exc).__name__, exc)


def _close_quietly(flight: Any) -> None:
    if flight is None:
        return
    close = getattr(flight, "close", None)
    if close is not None:
        try:
            close()
        except Exception as exc:  # shutting down: report, carry on
            log.warning("closing the flight interface: %s", exc)


FLIGHT_TIMING = (
    "setpoint_period_ms_p50", "setpoint_period_ms_p99", "setpoint_jitter_ms",
    "mocap_to_setpoint_ms_p50", "mocap_to_setpoint_ms_p99", "setpoint_compute_ms_p99",
    "decision_to_setpoint_ms_p50", "decision_to_setpoint_ms_p99", "max_excursion_m",
    "setpoints_sent",
)  # fmt: skip


def _flight_timing(flight: Any) -> dict[str, Any]:
    """The flight interface's timing figures as the onboard process last reported them."""
    stats = getattr(flight, "stats", None) if flight is not None else None
    doc = stats if isinstance(stats, dict) else {}
    return {k: doc.get(k) for k in FLIGHT_TIMING}


def _summarise(
    args: RunArgs,
    mission: Mission,
    result: RunResult,
    poses: PoseStream,
    floor: list[Any],
    flight: Any,
    wall0: float,
    sim_s: float,
) -> dict[str, Any]:
    track = list(poses.track)
    if floor:
        timeline = avoid_timeline_from_floor(floor, mission.spec.avoid)
    else:
        timeline = avoid_timeline_from_mission(
            mission, result.visited, t0_s=result.t_takeoff_s or 0.0
        )
    hz, failsafes = flight_stats(flight)
    failsafes = [*result.failsafes, *failsafes]
    t0 = result.t_takeoff_s or 0.0
    return build_summary(
        mission=mission,
        served=result.served,
        visited=result.visited,
        track=track,
        timeline=timeline,
        planner_ms=result.planner_ms,
        setpoint_hz=hz,
        failsafes=failsafes,
        wall_s=time.monotonic() - wall0,
        sim_s=sim_s,
        status=result.status,
        reason=result.reason,
        deferred=result.deferred,
        extra={
            "heuristic": args.heuristic,
            "speed": str(args.speed),
            "decisions": len(result.decisions),
            "t_takeoff_s": None if result.t_takeoff_s is None else round(result.t_takeoff_s, 3),
            "flight_s": None if result.t_end_s is None else round(result.t_end_s - t0, 3),
            "truth": "sitl floor" if floor else "mission file",
            "flight": _flight_timing(flight),
            "planner_cpu_ms": percentiles_ms(result.planner_cpu_ms),
            "link": _flight_link(flight),
        },
    )


def _plot(mission: Mission, result: RunResult, poses: PoseStream, run_dir: Path) -> None:
    from ground_station.cli_replay import draw_trajectory, sensed_requests

    try:
        draw_trajectory(
            mission,
            [v.cell for v in result.visited],
            [(p.pos_enu_m[0], p.pos_enu_m[1]) for p in poses.track],
            run_dir / "trajectory.png",
            title=mission.name,
            sensed=sensed_requests(result.decisions),
        )
    except Exception as exc:  # the figure is a convenience; never lose the summary for it
        log.warning("could not draw the trajectory: %s", exc)
        print(f"rhtl run: could not draw {run_dir / 'trajectory.png'}: {exc}", file=sys.stderr)
