"""``rhtl signing setup --autopilot URL --key KEY``: install a MAVLink 2 signing key on the
autopilot, then prove it works.

Do it over a trusted link — USB or a cable, never the radio the key is meant to protect
(the MAVLink signing guide): SETUP_SIGNING carries the key in clear. Steps:

1. Connect unsigned (rhtl's identity), wait for the autopilot's heartbeat.
2. Send SETUP_SIGNING (msg 256) with the 32-byte key and the current signing timestamp
   (10 µs units since 2015-01-01). PX4 (v1.18, ``mavlink_sign_control.cpp``) takes it on any
   link while it has no key (trust on first use) and needs a *signed* SETUP_SIGNING to change
   or clear one; ArduPilot (``GCS_MAVLINK::handle_setup_signing``) refuses it while armed.
   Neither acknowledges it.
3. Reconnect *signed* and require the proof: signed heartbeats from the autopilot and an
   ACCEPTED answer to a signed command (REQUEST_AUTOPILOT_CAPABILITIES).
4. Check that an unsigned command is now refused. ArduPilot accepts everything unsigned on
   its first channel (USB, ``MAVLINK_COMM_0``) by design, so there the check is reported, not
   failed: verify from the telemetry link.

``--disable`` clears the key (an all-zero key and timestamp, sent signed with ``--key``).
The key is never logged and never written to a tlog. Exit status: 0 the key works; 1 it does
not (or the autopilot did not answer); 2 bad input.
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Sequence

from pymavlink.dialects.v20 import common as mavlink

from onboard.backend import BackendError
from onboard.cli_usage import OneLineParser, UsageError, add_identity_options, identity_from
from onboard.identity import MavIdentity
from onboard.mavlink_backend import signing_key_bytes
from onboard.mavlink_port import MavlinkPort
from rhtl.cli_options import positive_seconds
from rhtl.clock import Clock, WallClock

SIGNING_EPOCH_S = 1420070400  # 2015-01-01 00:00 UTC
PROOF_COMMAND = mavlink.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES


def signing_timestamp(unix_s: float | None = None) -> int:
    """MAVLink 2 signing time: 10 µs units since 2015-01-01 UTC."""
    return int(((time.time() if unix_s is None else unix_s) - SIGNING_EPOCH_S) * 1e5)


def _setup_message(
    port: MavlinkPort, key: bytes, timestamp: int
) -> mavlink.MAVLink_setup_signing_message:
    return mavlink.MAVLink_setup_signing_message(*port.target, list(key), timestamp)


def install_key(
    url: str, key: bytes, identity: MavIdentity, clock: Clock, timeout_s: float = 10.0
) -> list[str]:
    """Install ``key`` and verify it; returns notes for the user, raises BackendError."""
    port = MavlinkPort(url, clock, identity)
    try:
        port.connect(timeout_s)
        for _ in range(3):  # no acknowledgement exists: say it three times
            port.send(_setup_message(port, key, signing_timestamp()))
            clock.sleep(0.2)
    finally:
        port.close()
    return verify_key(url, key, identity, clock, timeout_s)


def verify_key(
    url: str, key: bytes, identity: MavIdentity, clock: Clock, timeout_s: float = 10.0
) -> list[str]:
    notes: list[str] = []
    signed = MavlinkPort(url, clock, identity, signing_key=key)
    try:
        try:
            dialect = signed.connect(timeout_s)
        except BackendError as exc:
            raise BackendError(f"the key did not take: {exc}") from None
        result = signed.command_result(PROOF_COMMAND, (1.0,))
        if result != mavlink.MAV_RESULT_ACCEPTED:
            raise BackendError(f"a signed command was not accepted (result {result})")
        notes.append(f"{dialect.name}: signed heartbeats and a signed command accepted")
    finally:
        signed.close()
    unsigned = MavlinkPort(url, clock, identity)
    try:
        unsigned.open()
        result = unsigned.command_result(PROOF_COMMAND, (1.0,), timeout_s=1.5)
    finally:
        unsigned.close()
    if result is None:
        notes.append("an unsigned command is refused")
    elif dialect.name == "ardupilot":
        notes.append(
            "this link accepts unsigned commands: ArduPilot always does on its first channel "
            "(USB); check from the telemetry link"
        )
    else:
        raise BackendError("the autopilot still accepts unsigned commands")
    return notes


def clear_key(
    url: str, key: bytes, identity: MavIdentity, clock: Clock, timeout_s: float = 10.0
) -> None:
    port = MavlinkPort(url, clock, identity, signing_key=key)
    try:
        port.connect(timeout_s)
        for _ in range(3):
            port.send(_setup_message(port, bytes(32), 0))
            clock.sleep(0.2)
    finally:
        port.close()


def build_parser() -> argparse.ArgumentParser:
    p = OneLineParser(prog="rhtl signing", description="MAVLink 2 signing keys on the autopilot.")
    sub = p.add_subparsers(dest="action", required=True)
    s = sub.add_parser("setup", help="install a key over a trusted link and verify it")
    s.add_argument("--autopilot", required=True, metavar="URL", help="a trusted link (USB, cable)")
    s.add_argument(
        "--key", required=True, help="64 hex digits or a passphrase (SHA-256, as MAVProxy)"
    )
    s.add_argument(
        "--disable", action="store_true", help="clear the key instead (sent signed with --key)"
    )
    add_identity_options(s)
    s.add_argument(
        "--timeout", type=positive_seconds, default=10.0, help="seconds to wait for the autopilot"
    )
    return p  # fmt: skip


def main(argv: Sequence[str]) -> int:
    try:
        args = build_parser().parse_args(list(argv))
        identity = identity_from(args)
        try:
            key = signing_key_bytes(args.key)
        except ValueError as exc:
            raise UsageError(str(exc)) from None
    except UsageError as exc:
        print(f"rhtl signing: {exc}", file=sys.stderr)
        return 2
    except SystemExit as exc:  # --help
        return int(exc.code or 0)
    clock = WallClock()
    try:
        if args.disable:
            clear_key(args.autopilot, key, identity, clock, args.timeout)
            print("signing cleared")
            return 0
        for note in install_key(args.autopilot, key, identity, clock, args.timeout):
            print(note)
    except BackendError as exc:
        print(f"rhtl signing: {exc}", file=sys.stderr)
        return 1
    return 0
