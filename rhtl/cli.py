"""The ``rhtl`` command line: a thin dispatcher to each part's own entry point.

Each subcommand lives with its part and is imported only when invoked, so ``rhtl plan``
never loads OpenCV and ``rhtl automaton`` never loads zenoh. A handler is a function
``main(argv: list[str]) -> int`` that parses its own arguments and returns the exit status.
Only this entry point configures logging. Whatever a subcommand fails to catch is reported
here in one line (the trace goes to the debug log), never as a traceback.
"""

from __future__ import annotations

import importlib
import logging
import os
import sys

# subcommand -> (module, one-line help)
SUBCOMMANDS: dict[str, tuple[str, str]] = {
    "automaton": (
        "ground_station.cli_automaton",
        "translate LTL to a Büchi automaton or scLTL to a DFA",
    ),
    "plan": (
        "ground_station.cli_plan",
        "run the receding-horizon planner on the grid, without physics",
    ),
    "sitl": ("sitl.cli", "start the bundled quadrotor SITL (MAVLink, mocap, camera on zenoh)"),
    "fly": ("onboard.cli_fly", "fly a given cell path with the vector-field controller"),
    "onboard": (
        "onboard.cli",
        "the flight interface as its own process: planner commands in over zenoh, MAVLink out",
    ),
    "preflight": (
        "onboard.preflight",
        "check (and --fix) a real PX4/ArduPilot's set-up for a mocap-only flight",
    ),
    "signing": ("onboard.signing_setup", "MAVLink 2 signing: `rhtl signing setup` installs a key"),
    "vision": ("vision.cli", "classify floor cells in camera frames (process or one image)"),
    "run": ("ground_station.cli_run", "fly a whole mission end to end (SITL or real autopilot)"),
    "replay": ("ground_station.cli_replay", "replay a recorded run through the planner"),
    "mocap-bridge": (
        "mocap.cli",
        "bridge motion capture (OptiTrack, Vicon, Qualisys, VRPN) to zenoh poses",
    ),
    "camera": (
        "vision.camera_publisher",
        "publish a real downward camera (OpenCV source) on zenoh",
    ),
    "security": (
        "rhtl.security.cli",
        "make a lab's certificates, zenoh access rules and MAVLink signing key",
    ),
}

# subcommand -> its security role: with RHTL_SECURITY set, the command starts only with
# valid material for that role (rhtl.security.environment)
SECURITY_ROLES: dict[str, str] = {
    "sitl": "sitl",
    "fly": "ground",  # a planner-side client; its `rhtl onboard` child is "onboard"
    "onboard": "onboard",
    "vision": "vision",
    "run": "ground",
    "mocap-bridge": "mocap",
    "camera": "camera",
}


def take_security_option(argv: list[str]) -> list[str]:
    """``--security DIR`` (or ``--security=DIR``), which every command with a security role
    takes, defined once here: it sets ``RHTL_SECURITY`` for the command and its children and
    is removed from the command's own arguments. Raises :class:`SecurityError` without DIR."""
    from rhtl.security import SecurityError
    from rhtl.security.environment import SECURITY_ENV

    out: list[str] = []
    it = iter(argv)
    for a in it:
        if a == "--":
            out += [a, *it]
            break
        if a == "--security" or a.startswith("--security="):
            value = a.partition("=")[2] if "=" in a else next(it, "")
            if not value or value.startswith("-"):
                raise SecurityError("--security: expected the lab's security directory")
            os.environ[SECURITY_ENV] = value
            continue
        out.append(a)
    return out


def _usage() -> str:
    lines = [
        "usage: rhtl COMMAND [options]   (rhtl COMMAND --help for a command's options)",
        "",
        "Every command that speaks zenoh takes --security DIR (or RHTL_SECURITY=DIR): the",
        "lab's material from `rhtl security init`; it refuses to start without valid material.",
        "",
        "commands:",
    ]
    width = max(len(n) for n in SUBCOMMANDS)
    for name, (_, help_text) in SUBCOMMANDS.items():
        lines.append(f"  {name.ljust(width)}  {help_text}")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    args = list(sys.argv[1:] if argv is None else argv)
    logging.basicConfig(
        level=os.environ.get("RHTL_LOG", "WARNING").upper(),
        format="%(asctime)s %(levelname)s %(name)s: %(message)s",
        stream=sys.stderr,
    )
    if not args or args[0] in ("-h", "--help", "help"):
        print(_usage())
        return 0 if args else 2
    if args[0] == "--version":
        from rhtl import __version__

        print(f"rhtl {__version__}")
        return 0
    name, rest = args[0], args[1:]
    if name not in SUBCOMMANDS:
        from rhtl.spelling import did_you_mean

        hint = did_you_mean(name, SUBCOMMANDS) or " (rhtl --help lists the commands)"
        print(f"rhtl: unknown command {name!r}{hint}", file=sys.stderr)
        return 2
    from rhtl.security import SecurityError
    from rhtl.zenoh_config import ZenohEndpointError, ZenohOpenError

    if name in SECURITY_ROLES:
        from rhtl.security.environment import SECURITY_ENV, adopt_role

        try:
            rest = take_security_option(rest)
            adopt_role(SECURITY_ROLES[name])
        except SecurityError as exc:  # refuse to start: one line naming the file
            print(f"rhtl {name}: {SECURITY_ENV}: {exc}", file=sys.stderr)
            return 2
    module = importlib.import_module(SUBCOMMANDS[name][0])
    try:
        return int(module.main(rest) or 0)
    except KeyboardInterrupt:
        print("rhtl: interrupted", file=sys.stderr)
        return 130
    except (ZenohEndpointError, SecurityError) as exc:  # a bad locator or material: bad input
        print(f"rhtl {name}: {exc}", file=sys.stderr)
        return 2
    except ZenohOpenError as exc:
        print(f"rhtl {name}: {exc}", file=sys.stderr)
        return 1
    except Exception as exc:  # the last line of defence: report in one line, log the trace
        logging.getLogger(__name__).debug("unexpected failure", exc_info=True)
        print(
            f"rhtl {name}: {type(exc).__name__}: {exc} (RHTL_LOG=debug shows the trace)",
            file=sys.stderr,
        )
        return 1


if __name__ == "__main__":
    sys.exit(main())
