"""``rhtl preflight --autopilot URL [--fix [--reboot]]``: is this vehicle set up for a
mocap-only mission flight?

Connects with rhtl's identity (and key), recognises PX4 or ArduPilot from the heartbeat,
asks for the streams the flight needs, reads every parameter of the dialect's
:meth:`~onboard.dialect.AutopilotDialect.preflight_rules` (failsafes that would climb to a
60 m RTL altitude under a lab ceiling, vision fusion, height and heading sources, the GCS
failsafe's system id ...), checks that vision arrives and is fused (the estimator's own
flags; with ``--zenoh-connect`` it forwards the motion capture itself, as the flight will),
and prints one table: parameter, value, recommended, verdict, why.

``--fix`` writes the recommended value of every wrong parameter (PARAM_SET, confirmed by the
PARAM_VALUE echo) and says which ones take effect only after a reboot; ``--reboot`` then
reboots the autopilot (MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN, disarmed only) and checks again.
A parameter that needs a reboot reads back its new value at once (PARAM_VALUE reports the
stored value on both firmwares), so a later run cannot tell whether the reboot happened:
reboot after ``--fix``, by ``--reboot`` or by a power cycle.

Exit status: 0 everything is right; 1 something is not (or could not be read); 2 bad input.
The same checks run from Python (:func:`run_preflight`) on a backend that is already
connected — what ``rhtl run --autopilot`` does before it takes off.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import logging
import sys
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

from pymavlink.dialects.v20 import common as mavlink

from onboard.backend import BackendError
from onboard.cli_usage import OneLineParser, UsageError, add_identity_options, identity_from
from onboard.dialect import (
    EST_POS_HORIZ_REL,
    LabContext,
    ParamRule,
    estimator_missing,
)
from onboard.identity import MavIdentity
from onboard.mavlink_backend import MavlinkBackend
from onboard.start_sequence import StartSequence
from rhtl.cli_options import (
    CEILING_M,
    add_vehicle_option,
    milliseconds,
    number_in,
    positive_seconds,
)

log = logging.getLogger(__name__)

VISION_WAIT_S = 5.0


@dataclass
class Row:
    parameter: str
    value: str
    recommended: str
    verdict: str  # "ok" | "WRONG" | "missing" | "fixed" | "fixed, reboot"
    why: str

    @property
    def ok(self) -> bool:
        return self.verdict in ("ok", "fixed")

    def to_json_dict(self) -> dict[str, Any]:
        return {
            "parameter": self.parameter, "value": self.value, "recommended": self.recommended,
            "verdict": self.verdict, "why": self.why,
        }  # fmt: skip


@dataclass
class PreflightReport:
    autopilot: str
    rows: list[Row] = field(default_factory=list)
    reboot_needed: list[str] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return all(r.ok for r in self.rows) and not self.reboot_needed

    def table(self) -> str:
        head = ("parameter", "value", "recommended", "verdict", "why")
        cells = [head] + [
            (r.parameter, r.value, r.recommended, r.verdict, r.why) for r in self.rows
        ]
        widths = [max(len(c[i]) for c in cells) for i in range(4)]
        lines = ["  ".join(c[i].ljust(widths[i]) for i in range(4)) + "  " + c[4] for c in cells]
        lines.insert(1, "  ".join("-" * w for w in widths) + "  " + "-" * 3)
        verdict = "ready for a mocap-only flight" if self.ok else "NOT ready"
        lines.append(f"{self.autopilot}: {verdict}")
        if self.reboot_needed:
            lines.append(
                "reboot the autopilot for " + ", ".join(self.reboot_needed) + " to take effect"
                " (rhtl preflight --fix --reboot does it)"
            )
        return "\n".join(lines)


def _fmt(v: float | None, is_int: bool) -> str:
    if v is None:
        return "-"
    return str(round(v)) if is_int and abs(v - round(v)) < 1e-6 else f"{v:g}"


def _read(backend: MavlinkBackend, rule: ParamRule) -> tuple[str, float, int] | None:
    for name in (rule.name, *rule.aliases):
        got = backend.port.param_read(name)
        if got is not None:
            return name, got[0], got[1]
    return None


def check_params(
    backend: MavlinkBackend, ctx: LabContext, fix: bool, report: PreflightReport
) -> None:
    for rule in backend.dialect.preflight_rules(ctx):
        got = _read(backend, rule)
        rec = _fmt(rule.recommended, rule.is_int)
        expected = rule.expected if rule.expected != rec else rec
        why = rule.why + (" (reboot)" if rule.reboot else "")
        if got is None:
            report.rows.append(Row(rule.name, "-", expected, "missing", why))
            continue
        name, value, ptype = got
        if rule.ok(value):
            report.rows.append(Row(name, _fmt(value, rule.is_int), expected, "ok", why))
            continue
        if not fix:
            report.rows.append(Row(name, _fmt(value, rule.is_int), expected, "WRONG", why))
            continue
        try:
            new = backend.port.param_set(name, rule.recommended, ptype)
        except BackendError as exc:
            report.rows.append(
                Row(name, _fmt(value, rule.is_int), expected, "WRONG", f"{why}; {exc}")
            )
            continue
        shown = f"{_fmt(value, rule.is_int)} -> {_fmt(new, rule.is_int)}"
        if rule.reboot:
            report.reboot_needed.append(name)
            report.rows.append(Row(name, shown, expected, "fixed, reboot", why))
        else:
            report.rows.append(Row(name, shown, expected, "fixed", why))


def check_streams(backend: MavlinkBackend, report: PreflightReport) -> None:
    seq = StartSequence(backend.port, backend.dialect)
    try:
        seq.request_streams()
        refused: list[str] = []
    except BackendError as exc:
        refused = [str(exc)]
    granted = [k for k, r in seq.report.intervals.items() if r == mavlink.MAV_RESULT_ACCEPTED]
    wanted = list(backend.dialect.streams_hz)
    verdict = "ok" if not refused else "WRONG"
    report.rows.append(
        Row(
            "streams", f"{len(granted)}/{len(wanted)} granted", "all required",
            verdict,
            "; ".join(refused) or "every message the flight reads is requested "
            "(MAV_CMD_SET_MESSAGE_INTERVAL); ArduPilot's SRn_* default to 0",
        )
    )  # fmt: skip


def check_vision(backend: MavlinkBackend, forwarding: bool, report: PreflightReport) -> None:
    port = backend.port
    status = backend.dialect.status_message
    with contextlib.suppress(BackendError):  # the verdict below says what is missing
        port.wait(
            lambda: (m := port.latest(status, 2.0)) is not None
            and int(m.flags) & EST_POS_HORIZ_REL != 0,
            VISION_WAIT_S, "vision",
        )  # fmt: skip
    msg = port.latest(status, 2.0)
    hint = (
        ""
        if forwarding
        else "; nothing forwards motion capture here (give --zenoh-connect to the mocap bridge)"
    )
    if msg is None:
        report.rows.append(
            Row(
                "vision fused",
                f"no {status}",
                "local position",
                "WRONG",
                "the estimator reports nothing" + hint,
            )
        )
        return
    flags = int(msg.flags)
    missing = estimator_missing(flags)
    if not missing:
        value = "local position"
    elif not flags & EST_POS_HORIZ_REL:
        value = "no local position"
    else:
        value = "no " + missing[0]
    why = (
        "the estimator's own flags: with motion capture arriving and fused it has a local position"
    )
    report.rows.append(
        Row("vision fused", value, "local position", "ok" if not missing else "WRONG",
            why if not missing else why + hint)
    )  # fmt: skip
    if backend.dialect.name == "ardupilot":
        bit = mavlink.MAV_SYS_STATUS_SENSOR_VISION_POSITION
        with contextlib.suppress(BackendError):
            port.wait(
                lambda: (m := port.latest("SYS_STATUS", 1.0)) is not None
                and m.onboard_control_sensors_health & bit != 0,
                3.0, "a healthy vision bit",
            )  # fmt: skip
        sst = port.latest("SYS_STATUS", 3.0)
        healthy = sst is not None and sst.onboard_control_sensors_health & bit
        present = sst is not None and sst.onboard_control_sensors_present & bit
        report.rows.append(
            Row("vision arriving", "healthy" if healthy else ("present" if present else "absent"),
                "healthy", "ok" if healthy else "WRONG",
                "SYS_STATUS VISION_POSITION (AP_VisualOdom::healthy: a pose within 300 ms)")
        )  # fmt: skip


def run_preflight(
    backend: MavlinkBackend,
    ctx: LabContext,
    *,
    fix: bool = False,
    forwarding: bool = False,
) -> PreflightReport:
    """All checks on a connected backend (vision must already be forwarded to be seen)."""
    report = PreflightReport(backend.autopilot)
    check_streams(backend, report)
    check_params(backend, ctx, fix, report)
    check_vision(backend, forwarding, report)
    return report


# ----------------------------------------------------------------------------- the command


def build_parser() -> argparse.ArgumentParser:
    p = OneLineParser(prog="rhtl preflight", description=__doc__.splitlines()[0])
    p.add_argument(
        "--autopilot",
        required=True,
        metavar="URL",
        help="udpin://0.0.0.0:14540, udpout://H:P, tcp://H:P, serial:///dev/X:BAUD",
    )
    p.add_argument("--fix", action="store_true", help="write the recommended values")
    p.add_argument(
        "--reboot",
        action="store_true",
        help="with --fix: reboot when a fixed parameter needs it, then check again",
    )
    p.add_argument(
        "--mission",
        help="mission TOML: its altitude sets MIS_TAKEOFF_ALT / RTL_RETURN_ALT / RTL_ALT",
    )
    p.add_argument(
        "--altitude-m",
        type=number_in(0.0, 100.0, "altitude in metres", above=True),
        default=None,
        help="mission altitude (default 1.2, or the mission's)",
    )
    p.add_argument(
        "--ceiling-m", type=CEILING_M, default=3.0, help="height of the room (default 3.0)"
    )
    p.add_argument(
        "--mocap-latency-ms",
        type=milliseconds,
        default=10.0,
        help="motion capture to autopilot latency (default 10)",
    )
    p.add_argument("--signing-key", help="MAVLink 2 signing key (64 hex digits or a passphrase)")
    p.add_argument(
        "--zenoh-connect",
        action="append",
        default=[],
        metavar="LOCATOR",
        help="forward motion capture from this zenoh peer while checking (repeatable)",
    )
    add_vehicle_option(p)
    p.add_argument(
        "--timeout", type=positive_seconds, default=15.0, help="seconds to wait for the autopilot"
    )
    p.add_argument("--json", action="store_true", help="print the report as JSON")
    add_identity_options(p)
    return p  # fmt: skip


def _context(args: argparse.Namespace) -> LabContext:
    altitude = args.altitude_m
    if args.mission:
        from rhtl.mission import load_mission

        altitude = load_mission(args.mission).vehicle.altitude_m if altitude is None else altitude
    altitude = 1.2 if altitude is None else altitude
    if not 0.2 <= altitude < args.ceiling_m - 0.5:
        raise UsageError(
            f"--altitude-m {altitude:g}: expected 0.2 m up to half a metre under --ceiling-m {args.ceiling_m:g}"
        )
    if not args.mocap_latency_ms >= 0:
        raise UsageError(f"--mocap-latency-ms {args.mocap_latency_ms}: expected >= 0")
    return LabContext(altitude, args.ceiling_m, args.mav_sysid, args.mocap_latency_ms)


def main(argv: Sequence[str]) -> int:
    try:
        args = build_parser().parse_args(list(argv))
        from rhtl.mission import MissionError

        identity = identity_from(args)
        try:
            ctx = _context(args)
        except MissionError as exc:
            raise UsageError(str(exc)) from None
        if args.signing_key is not None and not args.signing_key.strip():
            raise UsageError("--signing-key: expected a key (64 hex digits or a passphrase)")
    except UsageError as exc:
        print(f"rhtl preflight: {exc}", file=sys.stderr)
        return 2
    except SystemExit as exc:  # --help
        return int(exc.code or 0)
    return _preflight(args, identity, ctx)


def _preflight(args: argparse.Namespace, identity: MavIdentity, ctx: LabContext) -> int:
    from rhtl.clock import WallClock

    clock = WallClock()
    with contextlib.ExitStack() as stack:
        forwarder = None
        backend = MavlinkBackend(
            args.autopilot, clock, signing_key=args.signing_key, identity=identity
        )
        stack.callback(backend.close)
        try:
            backend.connect(args.timeout)
            if args.zenoh_connect:
                forwarder = _forward_mocap(stack, backend, args, clock)
            report = run_preflight(backend, ctx, fix=args.fix, forwarding=forwarder is not None)
            if args.reboot:
                _reboot(backend, args.timeout)
                report = _after_reboot(
                    report, run_preflight(backend, ctx, fix=True, forwarding=forwarder is not None)
                )
        except BackendError as exc:
            print(f"rhtl preflight: {exc}", file=sys.stderr)
            return 1
    if args.json:
        print(json.dumps({"autopilot": report.autopilot, "ok": report.ok,
                          "reboot_needed": report.reboot_needed,
                          "rows": [r.to_json_dict() for r in report.rows]}))  # fmt: skip
    else:
        print(report.table())
    return 0 if report.ok else 1


def _forward_mocap(
    stack: contextlib.ExitStack, backend: MavlinkBackend, args: argparse.Namespace, clock: Any
) -> Any:
    from onboard.mocap_forwarder import MocapForwarder, MocapSubscriber
    from rhtl.zenoh_config import open_session

    session = open_session(connect=list(args.zenoh_connect))
    stack.callback(session.close)
    poses = MocapSubscriber(session, clock, vehicle=args.vehicle)
    stack.callback(poses.close)
    if poses.wait_first(args.timeout) is None:
        raise BackendError(f"no motion-capture pose on zenoh within {args.timeout:.0f} s")
    forwarder = MocapForwarder(backend, poses, clock).start()
    stack.callback(forwarder.stop)
    return forwarder


def _after_reboot(before: PreflightReport, after: PreflightReport) -> PreflightReport:
    """The report after the reboot, with what was fixed before it shown as fixed."""
    fixed = {r.parameter: r for r in before.rows if r.verdict.startswith("fixed")}
    for r in after.rows:
        if r.ok and r.parameter in fixed:
            r.value, r.verdict = fixed[r.parameter].value, "fixed"
    return after


def _reboot(backend: MavlinkBackend, timeout_s: float) -> None:
    """Reboot (disarmed) and wait for the heartbeat to stop and come back."""
    port = backend.port
    port.command(
        mavlink.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN, (1.0,), what="PREFLIGHT_REBOOT_SHUTDOWN"
    )
    port.wait(
        lambda: not port.connected_within(0.8), timeout_s, "the autopilot to go down for the reboot"
    )
    port.wait(
        lambda: port.connected_within(0.8), timeout_s, "the autopilot to come back after the reboot"
    )
