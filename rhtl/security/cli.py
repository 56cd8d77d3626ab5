"""``rhtl security init DIR [--host ROLE=HOST[,HOST...]]... [--days N] [--force]``."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

from rhtl.cli_options import int_in
from rhtl.cli_usage import OneLineParser
from rhtl.security import SecurityError
from rhtl.security.layout import MAVLINK_ROLES, ROLES

_WHERE = {
    "ground": "the ground station (rhtl run)",
    "onboard": "the vehicle's companion computer (the flight interface, rhtl fly)",
    "vision": "wherever rhtl vision runs",
    "mocap": "wherever rhtl mocap-bridge runs",
    "camera": "wherever rhtl camera runs",
    "sitl": "the machine running rhtl sitl",
    "test": "test machines only (it may query the SITL's control interface): never a flight",
}


def _parse_hosts(items: Sequence[str]) -> dict[str, list[str]]:
    hosts: dict[str, list[str]] = {}
    for item in items:
        role, sep, names = item.partition("=")
        if not sep or not role or not names:
            raise SecurityError(f"--host {item!r}: expected ROLE=HOST[,HOST...]")
        hosts.setdefault(role.strip(), []).extend(n.strip() for n in names.split(",") if n.strip())
    return hosts


def _parser() -> argparse.ArgumentParser:
    p = OneLineParser(
        prog="rhtl security",
        description="Make a lab's security material: a certificate authority, a certificate "
        "and key per role, each role's zenoh TLS and access-control settings, and a MAVLink "
        "signing key. Then set RHTL_SECURITY=DIR for every rhtl command.",
    )
    sub = p.add_subparsers(dest="action", required=True)
    init = sub.add_parser("init", help="write DIR/<role>/ for every role")
    init.add_argument("dir", metavar="DIR")
    init.add_argument(
        "--host",
        action="append",
        default=[],
        metavar="ROLE=HOST[,HOST]",
        help="a host name or address other machines reach ROLE's listener on (repeatable); "
        f"roles: {', '.join(ROLES)}; localhost, 127.0.0.1 and ::1 are always included",
    )
    init.add_argument(
        "--days",
        type=int_in(1, 36500, "a number of days"),
        default=365,
        help="validity in days (default 365)",
    )
    init.add_argument("--force", action="store_true", help="replace existing material")
    return p


def main(argv: Sequence[str]) -> int:
    args = _parser().parse_args(list(argv))
    from rhtl.security.lab_init import init_lab

    try:
        written = init_lab(args.dir, _parse_hosts(args.host), days=args.days, force=args.force)
    except SecurityError as exc:
        print(f"rhtl security: {exc}", file=sys.stderr)
        return 2
    print(f"wrote {args.dir}: one directory per role; copy each whole to where it runs:")
    for files in written:
        extra = ", MAVLink signing key" if files.role in MAVLINK_ROLES else ""
        print(
            f"  {files.directory}/  ({files.role} certificate and key{extra}) -> {_WHERE[files.role]}"
        )
    print(
        "On each machine set RHTL_SECURITY to the directory holding the role directories, and use "
        "tls/HOST:PORT zenoh locators. The CA's private key was not kept: to add a host or renew, "
        "run init again with --force and copy every directory again."
    )
    return 0
