"""``rhtl fly MISSION.toml --path "3,1;3,2;4,2" (--sitl | --autopilot URL)``.

Takes off, flies the given path of adjacent cells with the vector fields, lands, and
prints a JSON summary as its last line: ``cells_reached`` (``[{"cell": [x, y], "t_s"}]``,
seconds after take-off), ``max_excursion_m``, ``setpoint_hz`` and its jitter, ``failsafes``.

A thin client: the flight interface is an ``rhtl onboard`` child (:mod:`onboard.cli`), driven
over zenoh by :class:`rhtl.onboard_client.OnboardClient`, exactly as ``rhtl run`` drives it.
With ``--sitl`` it also starts the bundled SITL as a child (:mod:`rhtl.processes`), passes
``--speed`` on and follows the SITL's clock. With ``--autopilot URL`` it flies a real (or
external) autopilot on the wall clock; the onboard child takes motion capture from zenoh
(``--zenoh-connect``/``--zenoh-listen`` are passed to it).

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

from onboard.errors import OnboardError
from rhtl.cli_options import (
    MAX_SPEED,
    add_vehicle_option,
    add_zenoh_options,
    number_in,
    positive_seconds,
)
from rhtl.grid import Cell, Grid
from rhtl.mission import Mission, MissionError, load_mission, require_flight_triggers
from rhtl.zenoh_config import make_config

log = logging.getLogger(__name__)


class BadInput(OnboardError, ValueError):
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


def refuse_unsafe_cells(path: Sequence[Cell], mission: Mission) -> None:
    """A path into a cell that shows an avoidance request from the start is refused at the
    door: ``rhtl fly`` judges no violations after the fact (an outside review found such a
    path flown and reported ``ok``), so it must not fly one. Requests that appear later are
    the planner's business (``rhtl run``)."""
    from_start = {
        c: d.request
        for d in mission.dynamic
        if d.appear is None and d.request in mission.spec.avoid
        for c in d.cells
    }
    for i, c in enumerate(path):
        if c in from_start:
            raise BadInput(
                f"--path item {i + 1} {list(c)}: the cell shows avoidance request "
                f"'{from_start[c]}' from the start"
            )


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
    p.add_argument(
        "--speed",
        type=number_in(0.0, MAX_SPEED, "real-time factor", above=True),
        default=1.0,
        help="SITL real-time factor (with --sitl)",
    )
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
    add_zenoh_options(p, connect_help="zenoh peer to connect to (real flights)",
                      listen_help="zenoh locator to listen on (real flights)")  # fmt: skip
    add_vehicle_option(p)
    p.add_argument("--skip-preflight", action="store_true", help="take off without the checks")
    p.add_argument(
        "--sitl-arg",
        action="append",
        default=[],
        help="extra argument passed to the SITL (repeatable)",
    )
    p.add_argument(
        "--timeout",
        type=positive_seconds,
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
        refuse_unsafe_cells(path, mission)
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
            if not (args.zenoh_connect or args.zenoh_listen):
                raise BadInput(
                    "--autopilot needs --zenoh-connect LOCATOR (the mocap bridge or a zenoh "
                    "router, e.g. tcp/127.0.0.1:7447) or --zenoh-listen LOCATOR: the poses "
                    "come over zenoh"
                )
            from rhtl.link_policy import unsigned_link_warning
            from rhtl.security.environment import lab_signing_key_hex

            warning = unsigned_link_warning(
                args.autopilot, args.signing_key or lab_signing_key_hex(), args.insecure
            )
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


def _sitl_argv(
    mission_path: Path, args: argparse.Namespace, mav_port: int, zenoh: str
) -> list[str]:
    from onboard.param_sets import param_file

    # a vehicle the lab has configured (rhtl preflight --fix on a real one)
    argv = [str(mission_path), "--mavlink", f"udpout:127.0.0.1:{mav_port}", "--gcs", "none",
            "--zenoh-listen", zenoh, "--autopilot", args.sitl_autopilot, "--speed", f"{args.speed:g}",
            "--no-camera", "--params", str(param_file(args.sitl_autopilot)), *args.sitl_arg]  # fmt: skip
    if args.signing_key:
        argv += ["--signing-key", args.signing_key]
    return argv


def _onboard_argv(
    mission_path: Path, args: argparse.Namespace, url: str, connect: list[str], listen: list[str]
) -> list[str]:
    argv = [str(mission_path), "--autopilot", url, "--backend", args.backend,
            "--vehicle", args.vehicle, "--startup-timeout-s", f"{args.timeout:g}"]  # fmt: skip
    argv += [a for ep in connect for a in ("--zenoh-connect", ep)]
    argv += [a for ep in listen for a in ("--zenoh-listen", ep)]
    if args.sitl:
        argv.append("--sim-clock")
    if args.signing_key:
        argv += ["--signing-key", args.signing_key]
    if args.tlog:
        argv += ["--tlog", args.tlog]
    if args.skip_preflight:
        argv.append("--skip-preflight")
    return argv


def fly(
    mission: Mission, mission_path: Path, path: list[Cell], args: argparse.Namespace
) -> dict[str, Any]:
    """Fly ``path`` through an ``rhtl onboard`` child (and a SITL child with ``--sitl``);
    always lands and cleans up. Returns the summary."""
    from rhtl.clock import WallClock
    from rhtl.clock_source import follow_sim_clock
    from rhtl.flight import FlightError
    from rhtl.onboard_client import OnboardClient, start_onboard_child
    from rhtl.processes import (
        ChildError,
        ProcessSupervisor,
        free_tcp_port,
        free_udp_port,
        rhtl_argv,
    )
    from rhtl.zenoh_config import loopback_locator, open_session

    summary: dict[str, Any] = {"status": "failed", "cells_reached": [], "failsafes": []}
    with contextlib.ExitStack() as stack:
        sup = stack.enter_context(ProcessSupervisor())
        try:
            own = loopback_locator(free_tcp_port())
            if args.sitl:
                mav_port, zenoh = free_udp_port(), loopback_locator(free_tcp_port())
                sitl = sup.start(
                    "sitl", rhtl_argv("sitl", *_sitl_argv(mission_path, args, mav_port, zenoh))
                )
                sitl.wait_for_json_event("ready", timeout_s=args.timeout)
                url, connect, listen = f"udpin://127.0.0.1:{mav_port}", [zenoh], []
            else:
                url, connect, listen = args.autopilot, args.zenoh_connect, args.zenoh_listen
            session = open_session(listen=[own], connect=connect if args.sitl else [])
            stack.callback(session.close)
            clock: Any = WallClock()
            if args.sitl:
                clock, clock_sub = follow_sim_clock(session, args.timeout)
                stack.callback(clock_sub.undeclare)
            argv = _onboard_argv(mission_path, args, url, [*connect, own], listen)
            check_alive = start_onboard_child(sup, argv, args.timeout)
            client = OnboardClient(session, clock, vehicle=args.vehicle, check_alive=check_alive)
            stack.callback(client.close)
            client.wait_ready(args.timeout)
            try:
                start = client.take_off()
                t0 = start.t_s
                summary["cells_reached"].append({"cell": list(start.cell), "t_s": 0.0})
                here = start.cell
                for cell in path:
                    if cell == here and cell == path[0]:
                        continue
                    if abs(cell[0] - here[0]) + abs(cell[1] - here[1]) > 1:
                        raise ValueError(
                            f"cell {list(cell)} is not adjacent to the current cell {list(here)}"
                        )
                    r = client.fly_to(cell)
                    here = r.cell
                    summary["cells_reached"].append(
                        {"cell": list(r.cell), "t_s": round(r.t_s - t0, 3)}
                    )
                client.land()
                summary["status"] = "ok"
            except FlightError as exc:
                summary["status"] = "aborted"
                summary["reason"] = getattr(exc, "reason", str(exc))
            except ValueError as exc:  # the path does not start next to where the vehicle is
                summary["status"], summary["reason"] = "failed", str(exc)
            finally:
                with contextlib.suppress(FlightError):
                    client.land()
                # the flight interface's figures, never over this side's verdict
                verdict = ("status", "reason", "cells_reached", "final_state")
                summary.update({k: v for k, v in client.stats.items() if k not in verdict})
                summary["final_state"] = None if client.state is None else client.state.state
        except (ChildError, RuntimeError, OSError, TimeoutError) as exc:
            summary["reason"] = str(exc)
            log.error("rhtl fly: %s", exc)
        except Exception as exc:  # the summary is printed whatever failed (status failed)
            summary["reason"] = f"{type(exc).__name__}: {exc}"
            log.exception("rhtl fly failed")
    return summary
