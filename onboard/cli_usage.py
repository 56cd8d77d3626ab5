"""Command-line plumbing shared by ``rhtl preflight`` and ``rhtl signing``: argparse errors
as one :class:`UsageError` line (the command prints ``rhtl CMD: message``, exit status 2),
and rhtl's MAVLink identity options."""

from __future__ import annotations

import argparse

from onboard.errors import OnboardError
from onboard.identity import COMPID_GROUND, DEFAULT_SYSID, IdentityError, MavIdentity
from rhtl.cli_options import int_in


class UsageError(OnboardError, ValueError):
    """A bad command line; ``str()`` is the one-line message."""


class OneLineParser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # type: ignore[override]
        raise UsageError(message)


def add_identity_options(p: argparse.ArgumentParser, compid: int = COMPID_GROUND) -> None:
    """``--mav-sysid`` / ``--mav-compid``; ``compid`` is the default component id (190 on the
    ground, :data:`onboard.identity.COMPID_ONBOARD` for ``rhtl onboard``)."""
    p.add_argument(
        "--mav-sysid", type=int_in(1, 255, "a MAVLink system id"), default=DEFAULT_SYSID,
        help=f"rhtl's MAVLink system id (default {DEFAULT_SYSID}; never QGroundControl's 255)",
    )  # fmt: skip
    p.add_argument(
        "--mav-compid", type=int_in(1, 255, "a MAVLink component id"), default=compid,
        help=f"rhtl's MAVLink component id (default {compid})",
    )  # fmt: skip


def identity_from(args: argparse.Namespace) -> MavIdentity:
    """The ground-station identity the options name, after checking ``--autopilot``;
    raises :class:`UsageError`."""
    from rhtl.links import LinkUrlError, parse_link_url

    try:
        parse_link_url(args.autopilot)
        return MavIdentity.ground(args.mav_sysid, args.mav_compid)
    except (LinkUrlError, IdentityError) as exc:
        raise UsageError(str(exc)) from None
