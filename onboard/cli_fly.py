"""``rhtl fly MISSION.toml --path "3,1;3,2;4,2" (--sitl | --autopilot URL)``.

Takes off, flies the given path of adjacent cells with the vector fields, lands, and
prints a JSON summary as its last line: ``cells_reached`` (``[{"cell": [x, y], "t_s"}]``,
seconds after take-off), ``max_excursion_m``, ``setpoint_hz`` and its jitter, ``failsafes``.

With ``--sitl`` it starts the bundled SITL (``sitl.testing.start_sitl``), passes
``--speed`` on, follows the SITL's clock from zenoh and connects to its MAVLink and zenoh
endpoints. With ``--autopilot URL`` it flies a real (or external) autopilot on the wall
clock, with motion capture from zenoh (``--zenoh-connect``/``--zenoh-listen``).

Exit status: 0 the path was flown and the vehicle landed, 1 the flight was aborted or
failed, 2 bad input (one line on stderr naming what is wrong).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import logging
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from rhtl.grid import Cell, Grid
from rhtl.mission import Mission, MissionError, load_mission, require_flight_triggers
from rhtl.zenoh_config import make_config

log = logging.getLogger(__name__)


class BadInput(ValueError):
    pass


def parse_path(text: str, grid: Grid) -> list[Cell]:
    """``"3,1;3,2;4,2"`` → cells, each in the grid and adjacent to (or equal to) the previous."""
    cells: list[Cell] = []
    for i, part in enumerate(p for p in text.split(";") if p.strip()):
        try:
            x, y = (int(v) for v in part.split(","))
        except ValueError:
            raise BadInput(
                f"--path item {i + 1} {part.strip()!r}: expected X,Y with integers"
            ) from None
        if not grid.contains((x, y)):
            raise BadInput(
                f"--path item {i + 1} [{x}, {y}]: outside the {grid.size[0]}x{grid.size[1]} grid"
            )
        if cells and abs(x - cells[-1][0]) + abs(y - cells[-1][1]) > 1:
            raise BadInput(
                f"--path item {i + 1} [{x}, {y}]: not adjacent to [{cells[-1][0]}, {cells[-1][1]}]"
            )
        cells.append((x, y))
    if not cells:
        raise BadInput('--path: expected cells like "3,1;3,2;4,2"')
    return cells


class _OneLineParser(argparse.ArgumentParser):
    """Argument errors as one line (``rhtl fly: ...``), exit status 2."""

    def error(self, message: str) -> None:  # type: ignore[override]
        raise BadInput(message)


def _parser() -> argparse.ArgumentParser:
    p = _OneLineParser(
        prog="rhtl fly", description="Fly a cell path with the vector-field controller."
    )
    p.add_argument("mission", help="mission TOML file")
    p.add_argument(
        "--path",
        required=True,
        help='cells "X,Y;X,Y;..." (adjacent; the first may be the start cell)',
    )
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument("--sitl", action="store_true", help="start the bundled SITL and fly it")
    src.add_argument(
        "--autopilot",
        metavar="URL",
        help="udpin://0.0.0.0:14540, udpout://H:P, tcp://H:P, serial:///dev/X:BAUD",
    )
    p.add_argument("--speed", type=float, default=1.0, help="SITL real-time factor (with --sitl)")
    p.add_argument(
        "--sitl-autopilot", choices=("px4", "ardupilot"), default="px4", help="SITL flavour"
    )
    p.add_argument("--backend", choices=("pymavlink", "mavsdk"), default="pymavlink")
    p.add_argument("--signing-key", help="MAVLink 2 signing key (64 hex digits or a passphrase)")
    p.add_argument(
        "--insecure",
        action="store_true",
        help="fly a non-loopback autopilot link without MAVLink signing (warned on every start)",
    )
    p.add_argument("--tlog", help="write the MAVLink link to this .tlog (pymavlink backend)")
    p.add_argument(
        "--zenoh-connect",
        action="append",
        default=[],
        help="zenoh endpoint to connect to (real flights)",
    )
    p.add_argument(
        "--zenoh-listen",
        action="append",
        default=[],
        help="zenoh endpoint to listen on (real flights)",
    )
    p.add_argument("--vehicle", default="quad", help="vehicle name in the zenoh keys")
    p.add_argument(
        "--sitl-arg",
        action="append",
        default=[],
        help="extra argument passed to the SITL (repeatable)",
    )
    p.add_argument(
        "--timeout",
        type=float,
        default=60.0,
        help="wall seconds to wait for the SITL, clock and mocap",
    )
    return p


def main(argv: Sequence[str]) -> int:
    parser = _parser()
    try:
        args = parser.parse_args(list(argv))
    except BadInput as exc:
        print(f"rhtl fly: {exc} (rhtl fly --help for usage)", file=sys.stderr)
        return 2
    try:
        mission = load_mission(args.mission)
        require_flight_triggers(mission)
        path = parse_path(args.path, mission.grid)
        if args.signing_key is not None and not args.signing_key:
            raise BadInput(
                "--signing-key: expected a key (64 hex digits or a passphrase), got an empty string"
            )
        if args.backend == "mavsdk" and args.signing_key:
            raise BadInput(
                "--signing-key needs the pymavlink backend (MAVSDK's python API does not expose signing)"
            )
        if args.backend == "mavsdk" and args.tlog:
            raise BadInput(
                "--tlog needs the pymavlink backend (MAVSDK does not expose the raw link)"
            )
        make_config(listen=args.zenoh_listen, connect=args.zenoh_connect)
        if args.speed <= 0:
            raise BadInput(f"--speed {args.speed}: expected a positive real-time factor")
        if args.autopilot:
            from rhtl.links import parse_link_url

            parse_link_url(args.autopilot)
            from rhtl.link_policy import unsigned_link_warning

            warning = unsigned_link_warning(args.autopilot, args.signing_key, args.insecure)
            if warning:
                print(f"rhtl fly: {warning}", file=sys.stderr)
        if path[0] != mission.vehicle.start and args.sitl:
            sc = mission.vehicle.start
            if abs(path[0][0] - sc[0]) + abs(path[0][1] - sc[1]) > 1:
                raise BadInput(
                    f"--path starts at {list(path[0])}, not at or next to the start cell {list(sc)}"
                )
    except (MissionError, BadInput, ValueError) as exc:
        print(f"rhtl fly: {exc}", file=sys.stderr)
        return 2
    summary = fly(mission, Path(args.mission), path, args)
    print(json.dumps(summary, separators=(",", ":")))
    return 0 if summary["status"] == "ok" else 1


def make_backend(kind: str, url: str, clock: Any, signing_key: str | None, tlog: str | None) -> Any:
    if kind == "mavsdk":
        from onboard.mavsdk_backend import MavsdkBackend

        if signing_key:
            raise BadInput(
                "--signing-key needs the pymavlink backend (MAVSDK's python API does not expose signing)"
            )
        return MavsdkBackend(url, clock)
    from onboard.mavlink_backend import MavlinkBackend

    return MavlinkBackend(url, clock, signing_key=signing_key, tlog_path=tlog)


def fly(
    mission: Mission, mission_path: Path, path: list[Cell], args: argparse.Namespace
) -> dict[str, Any]:
    """Fly ``path``; always lands and cleans up. Returns the summary."""
    from onboard.flight_interface import FlightAborted, FlightInterface
    from onboard.mocap_forwarder import MocapSubscriber
    from rhtl.clock import WallClock
    from rhtl.clock_source import follow_sim_clock
    from rhtl.zenoh_config import open_session

    summary: dict[str, Any] = {"status": "failed", "cells_reached": [], "failsafes": []}
    with contextlib.ExitStack() as stack:
        try:
            if args.sitl:
                from onboard.param_sets import param_file
                from sitl.testing import start_sitl

                # a vehicle the lab has configured (rhtl preflight --fix on a real one)
                extra = ["--params", str(param_file(args.sitl_autopilot)), *args.sitl_arg]
                if args.signing_key:
                    extra += ["--signing-key", args.signing_key]
                handle = start_sitl(
                    str(mission_path), speed=args.speed, autopilot=args.sitl_autopilot,
                    extra_args=extra, timeout_s=args.timeout,
                )  # fmt: skip
                stack.callback(handle.stop)
                url, connect, listen = handle.mavlink_client_url, [handle.zenoh_endpoint], []
            else:
                url, connect, listen = args.autopilot, args.zenoh_connect, args.zenoh_listen
            session = open_session(listen=listen, connect=connect)
            stack.callback(session.close)
            clock, _clock_sub = (
                follow_sim_clock(session, args.timeout) if args.sitl else (WallClock(), None)
            )
            poses = MocapSubscriber(session, clock, vehicle=args.vehicle)
            if poses.wait_first(args.timeout) is None:
                hint = (
                    ""
                    if args.sitl or args.zenoh_connect
                    else " (give --zenoh-connect to reach the mocap bridge or camera host)"
                )
                raise RuntimeError(f"no motion-capture pose within {args.timeout:.0f} s{hint}")
            backend = make_backend(args.backend, url, clock, args.signing_key, args.tlog)
            stack.callback(backend.close)
            fi = FlightInterface(
                backend,
                mission.grid,
                mission.vehicle.altitude_m,
                clock,
                poses,
                session=session,
                vehicle=args.vehicle,
            )
            try:
                start = fi.take_off()
                t0 = start.t_s
                summary["cells_reached"].append({"cell": list(start.cell), "t_s": 0.0})
                for cell in path:
                    if cell == fi.cell and cell == path[0]:
                        continue
                    r = fi.fly_to(cell)
                    summary["cells_reached"].append(
                        {"cell": list(r.cell), "t_s": round(r.t_s - t0, 3)}
                    )
                fi.land()
                summary["status"] = "ok"
            except FlightAborted as exc:
                summary["status"], summary["reason"] = "aborted", exc.reason
            except ValueError as exc:  # the path does not start next to where the vehicle is
                summary["status"], summary["reason"] = "failed", str(exc)
            finally:
                fi.land()
                summary.update(fi.stats.to_json_dict())
                summary["final_state"] = fi.state.value
        except (RuntimeError, OSError, TimeoutError) as exc:
            summary["reason"] = str(exc)
            log.error("rhtl fly: %s", exc)
    return summary
