"""``rhtl sitl MISSION.toml [options]``: start the bundled quadrotor SITL (a fleet file:
every vehicle in one world, :mod:`sitl.fleet`; the ready line then lists ``"vehicles"``
with each one's name, system id and MAVLink endpoint, 14540 + i as PX4's SITL does).

The emulated autopilot starts with its firmware's parameter defaults, indoors (a GNSS
receiver without a fix, a disturbed compass): like a real mocap-only vehicle it will not fly
until it has been given the parameters a lab sets (``--params FILE``, repeatable, e.g.
``onboard/params/px4_mocap.params``; ``--param NAME=VALUE``, applied after the files) and
until external vision and an EKF origin arrive. ``--gps`` puts it outdoors with a fix.

Prints exactly one line to stdout when ready, a JSON object
``{"event": "ready", "mavlink": ..., "gcs": ..., "zenoh": ..., "autopilot": ..., "speed": ...}``
(plus ``"mavlink_local_port"`` and ``"camera"``), then runs until SIGINT/SIGTERM (or
``--duration`` of simulated time) and exits 0. Bad input (mission, options) is one line on
stderr and exit status 2; a resource that cannot be had (a port in use) is exit status 1.
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import signal
import sys
import threading
import time

from rhtl.cli_options import (
    MAX_SECONDS,
    int_in,
    milliseconds,
    number_in,
    parse_speed,
    positive_seconds,
    probability,
    rate_hz,
    seed,
)
from rhtl.fleet import load_fleet
from rhtl.lockstep import LockstepTimeout
from rhtl.mission import MissionError, require_flight_triggers
from rhtl.security import SecurityError
from rhtl.security.environment import lab_signing_key_hex
from rhtl.zenoh_config import make_config, open_session
from sitl.faults import FaultConfig
from sitl.mavlink_link import LinkUrlError, UdpUrl, signing_key_bytes
from sitl.mocap import MocapConfig
from sitl.params import ParamFileError, assignment_lines, read_param_file

log = logging.getLogger(__name__)


class _Usage(Exception):
    pass


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # type: ignore[override]
        raise _Usage(message)


def _speed(text: str) -> float | None:
    """``--speed``: :func:`rhtl.cli_options.parse_speed`; None is ``max``."""
    return parse_speed(text).factor


def _window(text: str) -> tuple[float, float]:
    try:
        a, b = (float(x) for x in text.split(":"))
    except ValueError:
        a = b = math.nan
    if not (0.0 <= a < b <= MAX_SECONDS):
        raise argparse.ArgumentTypeError(
            f"expected T0:T1 in seconds, 0 <= T0 < T1 <= {MAX_SECONDS:g}, got {text!r}"
        )
    return (a, b)


def _vector3(text: str) -> tuple[float, float, float]:
    try:
        e, n, u = (float(x) for x in text.split(","))
    except ValueError:
        e = n = u = math.nan
    if not all(abs(c) <= 100.0 for c in (e, n, u)):  # NaN fails too
        raise argparse.ArgumentTypeError(f"expected E,N,U in metres within ±100, got {text!r}")
    return (e, n, u)


def build_parser() -> argparse.ArgumentParser:
    p = _Parser(
        prog="rhtl sitl",
        description="Bundled quadrotor SITL: MAVLink on UDP, mocap and camera on zenoh.",
    )
    p.add_argument("mission", help="mission TOML file")
    p.add_argument(
        "--mavlink",
        default="udpout:127.0.0.1:14540",
        help="offboard link (udpout:HOST:PORT or udpin:HOST:PORT)",
    )
    p.add_argument("--gcs", default="udpout:127.0.0.1:14550", help="ground-station link, or 'none'")
    p.add_argument("--autopilot", choices=("px4", "ardupilot"), default="px4")
    p.add_argument(
        "--zenoh-listen", default="tcp/127.0.0.1:7447", help="zenoh locator to listen on, or 'none'"
    )
    p.add_argument("--speed", type=_speed, default=1.0, help="real-time factor, or 'max'")
    p.add_argument("--seed", type=seed, default=0)
    p.add_argument("--physics-hz", type=number_in(100.0, 2000.0, "rate in Hz"), default=250.0)
    p.add_argument(
        "--duration",
        type=positive_seconds,
        default=None,
        help="stop after this many simulated seconds",
    )
    p.add_argument(
        "--max-lag-ms",
        type=number_in(0.0, math.inf, "number of milliseconds (or inf)"),
        default=50.0,
        help="behind schedule by more than this (wall ms), slow down instead of catching up; 'inf': always catch up",
    )
    p.add_argument(
        "--signing-key",
        default=None,
        help="a MAVLink 2 signing key already installed on the vehicle: 64 hex digits or a "
        "passphrase (SHA-256); without it SETUP_SIGNING installs one",
    )
    p.add_argument(
        "--params",
        action="append",
        default=[],
        metavar="FILE",
        help="parameter file loaded before boot (NAME VALUE lines, .parm, PX4 'param set', "
        "QGroundControl .params); repeatable",
    )
    p.add_argument(
        "--param",
        action="append",
        default=[],
        metavar="NAME=VALUE",
        help="one parameter, applied after --params; repeatable",
    )
    p.add_argument(
        "--gps",
        action="store_true",
        help="outdoors: a GNSS fix and a usable compass (default: indoors, no fix)",
    )
    p.add_argument(
        "--lockstep",
        action="store_true",
        help="step only when the flight interface (rhtl onboard --lockstep) and, on camera "
        "ticks, vision have answered: the same outcome at any speed and load",
    )
    p.add_argument(
        "--lockstep-join",
        action="store_true",
        help="with --lockstep: hold the world at the first step until the flight interface "
        "has answered, and before the take-off until a planner has commanded it (rhtl run)",
    )
    p.add_argument(
        "--lockstep-timeout",
        type=number_in(0.1, 3600.0, "number of seconds"),
        default=10.0,
        metavar="S",
        help="wall seconds a lockstep participant may stay silent before the run stops",
    )
    p.add_argument(
        "--lockstep-join-timeout",
        type=number_in(0.1, 3600.0, "number of seconds"),
        default=60.0,
        metavar="S",
        help="wall seconds to wait at t=0 for the participants' first answer",
    )
    p.add_argument("--no-camera", action="store_true", help="do not render camera frames")
    p.add_argument("--camera-width", type=int_in(16, 4096, "a width in pixels"), default=320)
    p.add_argument("--camera-height", type=int_in(16, 4096, "a height in pixels"), default=240)
    p.add_argument(
        "--camera-rate", type=rate_hz, default=30.0, help="camera frames per simulated second"
    )
    p.add_argument("--mocap-rate", type=rate_hz, default=120.0)
    p.add_argument("--mocap-noise-m", type=number_in(0.0, 1.0, "noise in metres"), default=0.0005)
    p.add_argument(
        "--mocap-att-noise-rad", type=number_in(0.0, 1.0, "noise in radians"), default=0.002
    )
    p.add_argument("--mocap-latency-ms", type=milliseconds, default=5.0)
    p.add_argument(
        "--mavlink-loss-in",
        type=probability,
        default=0.0,
        help="drop probability towards the vehicle",
    )
    p.add_argument(
        "--mavlink-loss-out",
        type=probability,
        default=0.0,
        help="drop probability from the vehicle",
    )
    p.add_argument("--mavlink-latency-in-ms", type=milliseconds, default=0.0)
    p.add_argument("--mavlink-latency-out-ms", type=milliseconds, default=0.0)
    p.add_argument("--mocap-dropout-rate", type=probability, default=0.0)
    p.add_argument(
        "--mocap-dropout",
        type=_window,
        action="append",
        default=[],
        metavar="T0:T1",
        help="no mocap in [T0, T1) s (repeatable)",
    )
    p.add_argument(
        "--mocap-jump",
        type=_window,
        action="append",
        default=[],
        metavar="T0:T1",
        help="poses captured in [T0, T1) s offset by --mocap-jump-m (a tracker swapping "
        "rigid bodies; repeatable)",
    )
    p.add_argument(
        "--mocap-jump-m",
        type=_vector3,
        default=(2.0, 0.0, 0.0),
        metavar="E,N,U",
        help="the offset of --mocap-jump in metres, ENU (default 2,0,0)",
    )
    p.add_argument("--camera-drop-rate", type=probability, default=0.0)
    return p


def main(argv: list[str]) -> int:
    try:
        args = build_parser().parse_args(argv)
    except _Usage as exc:
        print(f"rhtl sitl: {exc}", file=sys.stderr)
        return 2
    except SystemExit as exc:  # --help
        return int(exc.code or 0)
    try:
        fleet = load_fleet(args.mission)
        mission = fleet.shared
        mavlink = UdpUrl.parse(args.mavlink, "--mavlink")
        gcs = None if args.gcs == "none" else UdpUrl.parse(args.gcs, "--gcs")
        faults = FaultConfig(
            mavlink_in_loss=args.mavlink_loss_in,
            mavlink_out_loss=args.mavlink_loss_out,
            mavlink_in_latency_s=args.mavlink_latency_in_ms / 1e3,
            mavlink_out_latency_s=args.mavlink_latency_out_ms / 1e3,
            mocap_dropout_rate=args.mocap_dropout_rate,
            mocap_dropout_windows_s=tuple(args.mocap_dropout),
            mocap_jump_windows_s=tuple(args.mocap_jump),
            mocap_jump_enu_m=args.mocap_jump_m,
            camera_drop_rate=args.camera_drop_rate,
        )
        mocap = MocapConfig(
            rate_hz=args.mocap_rate,
            pos_noise_m=args.mocap_noise_m,
            att_noise_rad=args.mocap_att_noise_rad,
            latency_s=args.mocap_latency_ms / 1e3,
        )
        for flag, v in (("--camera-rate", args.camera_rate), ("--mocap-rate", args.mocap_rate)):
            if v > args.physics_hz:
                raise ValueError(
                    f"{flag} {v:g}: at most --physics-hz ({args.physics_hz:g}), one sample a step"
                )
        require_flight_triggers(mission)
        if args.lockstep and fleet.is_fleet:
            raise ValueError("--lockstep: one vehicle only (a fleet file was given)")
        if args.lockstep_join and not args.lockstep:
            raise ValueError("--lockstep-join needs --lockstep")
        if args.lockstep and args.zenoh_listen == "none":
            raise ValueError("--lockstep needs zenoh: its participants answer on it")
        if args.signing_key is not None and not args.signing_key:
            raise ValueError(
                "--signing-key: expected a key (64 hex digits or a passphrase), got an empty string"
            )
        make_config(listen=[] if args.zenoh_listen == "none" else [args.zenoh_listen])
        if args.signing_key is None:  # under --security: the lab's key signs the vehicle's side
            args.signing_key = lab_signing_key_hex()
        param_lines = [line for f in args.params for line in read_param_file(f)]
        param_lines += assignment_lines(args.param)
    except (MissionError, LinkUrlError, ParamFileError, ValueError, SecurityError) as exc:
        print(f"rhtl sitl: {exc}", file=sys.stderr)
        return 2

    from sitl.app import Simulation, SitlOptions, run, serve_control
    from sitl.fleet import FleetSimulation
    from sitl.floor import FloorError

    options = SitlOptions(
        mavlink=mavlink,
        gcs=gcs,
        autopilot=args.autopilot,
        speed=args.speed,
        seed=args.seed,
        physics_hz=args.physics_hz,
        signing_key=signing_key_bytes(args.signing_key) if args.signing_key else None,
        gps_fix=args.gps,
        param_lines=tuple(param_lines),
        camera=not args.no_camera,
        camera_width=args.camera_width,
        camera_height=args.camera_height,
        camera_rate_hz=args.camera_rate,
        mocap=mocap,
        faults=faults,
        duration_s=args.duration,
        max_lag_wall_s=args.max_lag_ms / 1e3,
        lockstep=args.lockstep,
        lockstep_timeout_wall_s=args.lockstep_timeout,
        lockstep_join_timeout_wall_s=args.lockstep_join_timeout,
        lockstep_join=args.lockstep_join,
    )
    listen = [] if args.zenoh_listen == "none" else [args.zenoh_listen]
    try:
        session = open_session(listen=listen)
    except Exception as exc:  # zenoh raises ZError for a busy or invalid endpoint
        print(f"rhtl sitl: cannot listen on zenoh {args.zenoh_listen}: {exc}", file=sys.stderr)
        return 1
    try:
        try:
            sim: Simulation | FleetSimulation
            if fleet.is_fleet:
                sim = FleetSimulation(fleet, options, session)
            else:
                sim = Simulation(mission, options, session)
        except (FloorError, ParamFileError) as exc:
            print(f"rhtl sitl: {exc}", file=sys.stderr)
            return 2
        except ValueError as exc:
            print(f"rhtl sitl: {exc}", file=sys.stderr)
            return 2
        except OSError as exc:
            print(f"rhtl sitl: cannot open MAVLink socket: {exc}", file=sys.stderr)
            return 1
        queryable = serve_control(session, sim)
        stop = threading.Event()

        def on_signal(signum: int, _frame: object) -> None:
            log.info("signal %d: stopping", signum)
            stop.set()

        signal.signal(signal.SIGINT, on_signal)
        signal.signal(signal.SIGTERM, on_signal)
        ready = {
            "event": "ready",
            "mavlink": str(mavlink),
            "mavlink_local_port": sim.links[0].local_port,
            "gcs": str(gcs) if gcs else None,
            "zenoh": listen[0] if listen else None,
            "autopilot": args.autopilot,
            "speed": "max" if args.speed is None else args.speed,
            "lockstep": args.lockstep,
            "camera": not args.no_camera,
            "gps": args.gps,
            "params": [
                f"{n}={v:g}"
                for n, v in (
                    sim.sims[0] if isinstance(sim, FleetSimulation) else sim
                ).params_applied
            ],
        }
        if isinstance(sim, FleetSimulation):
            ready["vehicles"] = [
                {
                    "name": s.options.vehicle_name,
                    "sysid": s.dialect.sysid,
                    "mavlink": str(s.options.mavlink),
                    "mavlink_local_port": s.links[0].local_port,
                }
                for s in sim.sims
            ]
        print(json.dumps(ready), flush=True)
        wall0 = time.monotonic()
        failure: list[BaseException] = []

        def loop() -> None:
            try:
                run(sim, stop)
            except LockstepTimeout as exc:  # reported below, without a traceback
                failure.append(exc)
            except Exception as exc:  # reported below: the process must not exit 0 on a crash
                log.exception("simulation loop failed")
                failure.append(exc)

        worker = threading.Thread(target=loop, name="sitl-loop", daemon=True)
        worker.start()
        while worker.is_alive():
            worker.join(0.2)
        wall = time.monotonic() - wall0
        if failure and isinstance(failure[0], LockstepTimeout):
            print(f"rhtl sitl: {failure[0]}", file=sys.stderr)
            queryable.undeclare()
            sim.close()
            return 1
        if failure:
            print(
                f"rhtl sitl: simulation failed at t={sim.t_s:.3f} s: {failure[0]!r}",
                file=sys.stderr,
            )
            queryable.undeclare()
            sim.close()
            return 1
        log.info(
            "stopped at t=%.2f s sim after %.2f s wall (x%.1f)",
            sim.t_s,
            wall,
            sim.t_s / max(wall, 1e-9),
        )
        queryable.undeclare()
        sim.close()
        return 0
    finally:
        session.close()
