"""``rhtl onboard MISSION.toml --autopilot URL``: the flight interface as its own process.

With a fleet file (``[[vehicles]]``), ``--vehicle NAME`` picks the vehicle: its grid
position, altitude and zenoh keys ``rhtl/NAME/…`` (one ``rhtl onboard`` per vehicle).

It runs next to the autopilot (a companion computer, or the ground machine for the SITL):
MAVLink to the autopilot (``--backend pymavlink``, the default, or ``mavsdk``), motion
capture from zenoh forwarded as external vision, the vector fields at 50 Hz, the safety
monitor, the ``.tlog``. The planner (``rhtl run``, ``rhtl fly``) drives it over zenoh
(:mod:`onboard.server`, :mod:`rhtl.onboard_messages`).

* ``--sim-clock``: follow the SITL's clock on zenoh (what ``rhtl run --sitl`` passes);
  otherwise the wall clock.
* Before arming it runs ``rhtl preflight``'s checks (:func:`onboard.preflight.run_preflight`)
  on the connected autopilot and refuses to take off, naming every failing row, unless
  ``--skip-preflight`` (pymavlink backend only).
* It prints one JSON line ``{"event": "ready", ...}`` on stdout once the autopilot link,
  the clock and motion capture are up (what :mod:`rhtl.processes` waits for), then serves
  one flight: it exits 0 a few seconds after the vehicle is on the ground again, or on
  SIGINT/SIGTERM (landing first if airborne).

Exit status: 0 after a clean stop, 1 when a part failed to come up, 2 bad input (one line).
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import json
import logging
import sys
from collections.abc import Sequence
from typing import Any

from onboard.cli_usage import OneLineParser, UsageError, add_identity_options
from onboard.identity import COMPID_ONBOARD, IdentityError, MavIdentity
from onboard.server import HOLD_AFTER_S, PLANNER_TIMEOUT_S
from rhtl.cli_options import CEILING_M, add_vehicle_option, add_zenoh_options, positive_seconds
from rhtl.fleet import load_vehicle_mission
from rhtl.mission import Mission, MissionError, require_flight_triggers

log = logging.getLogger(__name__)

LINGER_S = 3.0  # mission seconds of final state after the flight, for the planner to read


def build_parser() -> argparse.ArgumentParser:
    p = OneLineParser(prog="rhtl onboard", description=__doc__.splitlines()[0])
    p.add_argument("mission", help="mission TOML file (grid, altitude)")
    p.add_argument(
        "--autopilot", required=True, metavar="URL",
        help="udpin://0.0.0.0:14540, udpout://H:P, tcp://H:P, serial:///dev/X:BAUD",
    )  # fmt: skip
    p.add_argument("--backend", choices=("pymavlink", "mavsdk"), default="pymavlink")
    p.add_argument("--sim-clock", action="store_true", help="follow the SITL's clock on zenoh")
    p.add_argument(
        "--lockstep",
        action="store_true",
        help="answer the SITL's ticks (rhtl sitl --lockstep); needs --sim-clock",
    )
    p.add_argument("--signing-key", help="MAVLink 2 signing key (64 hex digits or a passphrase)")
    p.add_argument("--tlog", metavar="PATH", help="write the MAVLink link to this .tlog")
    add_identity_options(p, compid=COMPID_ONBOARD)
    add_zenoh_options(p)
    add_vehicle_option(p)
    g = p.add_argument_group("safety")
    g.add_argument(
        "--planner-timeout-s", type=positive_seconds, default=PLANNER_TIMEOUT_S,
        help=f"land after this long without a planner command or heartbeat (default "
        f"{PLANNER_TIMEOUT_S:g}; the vehicle holds its cell after {HOLD_AFTER_S:g} s)",
    )  # fmt: skip
    g.add_argument(
        "--link-lost-s", type=positive_seconds, default=None,
        help="autopilot heartbeat silence that counts as a lost link (default 1.5)",
    )  # fmt: skip
    g.add_argument("--skip-preflight", action="store_true", help="take off without the checks")
    g.add_argument("--ceiling-m", type=CEILING_M, default=3.0, help="room height for the checks")
    g.add_argument(
        "--setpoint-on-pose", action="store_true",
        help="compute a setpoint on each motion-capture pose (the 50 Hz tick fills gaps)",
    )  # fmt: skip
    p.add_argument(
        "--startup-timeout-s", type=positive_seconds, default=60.0,
        help="wall seconds to wait for the autopilot, the clock and motion capture",
    )  # fmt: skip
    return p


def main(argv: Sequence[str]) -> int:
    try:
        args = build_parser().parse_args(list(argv))
        try:
            identity = MavIdentity.onboard(args.mav_sysid, args.mav_compid)
        except IdentityError as exc:
            raise UsageError(str(exc)) from None
        from rhtl.links import LinkUrlError, parse_link_url
        from rhtl.zenoh_config import make_config

        try:
            parse_link_url(args.autopilot)
        except LinkUrlError as exc:
            raise UsageError(str(exc)) from None
        make_config(listen=args.zenoh_listen, connect=args.zenoh_connect)
        if args.signing_key is not None and not args.signing_key.strip():
            raise UsageError("--signing-key: expected a key (64 hex digits or a passphrase)")
        if args.signing_key is None:  # under --security: the lab's key signs MAVLink
            from rhtl.security import SecurityError
            from rhtl.security.environment import lab_signing_key_hex

            try:
                args.signing_key = lab_signing_key_hex()
            except SecurityError as exc:
                raise UsageError(str(exc)) from None
        if args.backend == "mavsdk" and (args.signing_key or args.tlog):
            raise UsageError(
                "--signing-key (or the --security lab's key) and --tlog need the pymavlink backend"
            )
        if args.planner_timeout_s <= HOLD_AFTER_S:
            raise UsageError(
                f"--planner-timeout-s {args.planner_timeout_s:g}: expected more than the "
                f"{HOLD_AFTER_S:g} s after which the vehicle holds"
            )
        if args.lockstep and not args.sim_clock:
            raise UsageError("--lockstep needs --sim-clock (it answers the SITL's clock ticks)")
        if args.lockstep and args.setpoint_on_pose:
            raise UsageError("--lockstep: setpoints come from the loop's schedule, not poses")
        if args.lockstep and args.backend == "mavsdk":
            raise UsageError(
                "--lockstep needs --backend pymavlink (it reads the SITL's step markers)"
            )
        mission = load_vehicle_mission(args.mission, args.vehicle)
        require_flight_triggers(mission)
    except (UsageError, MissionError) as exc:
        print(f"rhtl onboard: {exc}", file=sys.stderr)
        return 2
    except SystemExit as exc:  # --help
        return int(exc.code or 0)
    return serve(args, mission, identity)


def make_backend(args: argparse.Namespace, clock: Any, identity: MavIdentity) -> Any:
    """The flight backend the options name."""
    if args.backend == "mavsdk":
        from onboard.mavsdk_backend import MavsdkBackend

        return MavsdkBackend(args.autopilot, clock)
    from onboard.mavlink_backend import MavlinkBackend

    return MavlinkBackend(
        args.autopilot, clock, signing_key=args.signing_key, tlog_path=args.tlog,
        identity=identity,
    )  # fmt: skip


def preflight_check(backend: Any, mission: Mission, ceiling_m: float, sysid: int) -> Any:
    """A callable for :meth:`FlightInterface.take_off` that runs the preflight checks and
    refuses the take-off with the failing rows."""
    from onboard.dialect import LabContext
    from onboard.preflight import run_preflight
    from rhtl.flight import FlightAborted

    def check() -> None:
        ctx = LabContext(mission.vehicle.altitude_m, ceiling_m, sysid)
        report = run_preflight(backend, ctx, forwarding=True)
        if not report.ok:
            print(report.table(), file=sys.stderr, flush=True)
            bad = [f"{r.parameter} {r.value} ({r.verdict})" for r in report.rows if not r.ok]
            raise FlightAborted(
                "preflight refused the take-off: " + ", ".join(bad)
                + " (rhtl preflight --fix; --skip-preflight to fly anyway)"
            )  # fmt: skip
        log.info("preflight passed (%d checks)", len(report.rows))

    return check


def serve(args: argparse.Namespace, mission: Mission, identity: MavIdentity) -> int:
    from onboard.flight_interface import FlightInterface
    from onboard.mocap_forwarder import MocapSubscriber
    from onboard.safety import DEFAULT_LIMITS
    from onboard.server import OnboardServer
    from rhtl import keys
    from rhtl.clock import WallClock
    from rhtl.clock_source import follow_sim_clock
    from rhtl.processes import terminate_on_sigterm
    from rhtl.zenoh_config import open_session

    with contextlib.ExitStack() as stack:
        session = open_session(listen=args.zenoh_listen, connect=args.zenoh_connect)
        stack.callback(session.close)
        clock: Any
        responder = None
        if args.lockstep:  # the steps are the clock (onboard.lockstep_responder)
            from onboard.lockstep_responder import LockstepResponder

            responder = LockstepResponder(session, vehicle=args.vehicle)
            stack.callback(responder.close)
            if not responder.sim_clock.wait_started(args.startup_timeout_s):
                print(
                    f"rhtl onboard: no SITL step on {keys.lockstep_step(args.vehicle)} within "
                    f"{args.startup_timeout_s:.0f} s (is the SITL running with --lockstep?)",
                    file=sys.stderr,
                )
                return 1
            # this thread's start-up (heartbeat, ...) is a script the world waits for, up to
            # the server's start; the clock lets it park between its looks at the autopilot
            clock = responder.clock()
            responder.actor_pending()
            responder.actor_claim()
        elif args.sim_clock:
            try:
                clock, sub = follow_sim_clock(session, args.startup_timeout_s)
            except TimeoutError as exc:
                print(f"rhtl onboard: {exc}", file=sys.stderr)
                return 1
            stack.callback(sub.undeclare)
        else:
            clock = WallClock()
        poses = MocapSubscriber(session, clock, vehicle=args.vehicle)
        stack.callback(poses.close)
        if responder is not None:
            responder.watch_poses(poses)
        if poses.wait_first(args.startup_timeout_s) is None:
            print(
                f"rhtl onboard: no motion-capture pose within {args.startup_timeout_s:.0f} s",
                file=sys.stderr,
            )
            return 1
        backend = make_backend(args, clock, identity)
        stack.callback(backend.close)
        if responder is not None:
            responder.marker_s = lambda: backend.port.marker_s
            backend.port.stamp_on_marker = True
        try:
            backend.connect()
        except Exception as exc:  # BackendError, OSError: one line, exit 1
            print(f"rhtl onboard: {args.autopilot}: {exc}", file=sys.stderr)
            return 1
        limits = DEFAULT_LIMITS
        if args.link_lost_s is not None:
            limits = dataclasses.replace(limits, link_lost_s=args.link_lost_s)
        fi = FlightInterface(
            backend, mission.grid, mission.vehicle.altitude_m, clock, poses, session=session,
            vehicle=args.vehicle, limits=limits, setpoint_on_pose=args.setpoint_on_pose,
        )  # fmt: skip
        check = (
            None
            if args.skip_preflight or args.backend == "mavsdk"
            else preflight_check(backend, mission, args.ceiling_m, identity.sysid)
        )
        server = OnboardServer(
            fi, session, clock, vehicle=args.vehicle, planner_timeout_s=args.planner_timeout_s,
            preflight=check, lockstep=responder,
        )  # fmt: skip
        if responder is not None:
            responder.attach(fi, server.awaiting_seq, on_resent=server.republish_state)
        server.start()
        if responder is not None:
            responder.actor_done()  # start-up over: the vehicle waits for its take-off
        print(json.dumps({"event": "ready", "autopilot": args.autopilot,
                          "identity": str(identity), "vehicle": args.vehicle}), flush=True)  # fmt: skip
        try:
            with terminate_on_sigterm():
                over_since: float | None = None
                while over_since is None or clock.now_s() - over_since < LINGER_S:
                    clock.sleep(0.2)
                    if over_since is None and server.flight_over:
                        over_since = clock.now_s()
                log.info("the flight is over")
        except KeyboardInterrupt:
            log.info("stopping")
        except Exception as exc:  # the clock stalled or closed: land and stop
            log.error("onboard: %s", exc)
        finally:
            server.close()
    return 0
