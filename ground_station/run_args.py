"""The command line of ``rhtl run``, parsed and cross-checked into a frozen :class:`RunArgs`.

Every inconsistency is refused here with one line naming the option and what was expected
(exit status 2), before any process starts: ``--mocap`` without ``--autopilot``, a bad
autopilot URL or motion-capture URL (:mod:`rhtl.mocap_urls`; a system whose extra is not
installed is refused here, naming the ``pip install``), ``--speed`` on a real flight, a
malformed zenoh locator.
"""

from __future__ import annotations

import argparse
import datetime as _dt
from dataclasses import dataclass
from pathlib import Path

from ground_station.errors import GroundStationError
from rhtl.cli_options import (
    Speed,
    int_in,
    parse_speed,
    positive_seconds,
    rate_hz,
    seed,
    tcp_port,
)
from rhtl.cli_usage import OneLineParser

CAMERA_RATE_HZ = (
    30.0  # the SITL's default; a real camera at another rate only changes the recorded rate
)


class UsageError(GroundStationError, ValueError):
    """A bad command line; ``str()`` is the one-line message."""


LIVE_PORT = 8765  # Foxglove's default WebSocket port


def build_parser() -> argparse.ArgumentParser:
    ap = OneLineParser(
        prog="rhtl run", description="Fly a whole mission end to end (SITL or real)."
    )
    ap.add_argument("mission", type=Path, help="mission TOML file")
    mode = ap.add_mutually_exclusive_group()
    mode.add_argument("--sitl", action="store_true", help="fly the bundled SITL (the default)")
    mode.add_argument(
        "--autopilot", metavar="URL", help="a real PX4/ArduPilot, e.g. udpin://0.0.0.0:14540"
    )
    ap.add_argument(
        "--mocap",
        metavar="SOURCE",
        help="with --autopilot: a motion-capture URL for `rhtl mocap-bridge` (natnet://HOST, "
        "vicon://HOST?object=NAME, qualisys://..., optitrack://..., vrpn://...) or zenoh "
        "(poses already published)",
    )
    ap.add_argument(
        "--duration-s",
        type=positive_seconds,
        default=150.0,
        help="mission time before landing (default 150)",
    )
    ap.add_argument(
        "--speed",
        type=parse_speed,
        default=Speed(1.0),
        help="SITL real-time factor (default 1; 'max' as fast as possible)",
    )
    ap.add_argument(
        "--record", type=Path, metavar="DIR", help="run directory (default runs/<timestamp>)"
    )
    ap.add_argument("--heuristic", choices=("adaptive", "manhattan"), default="adaptive")
    ap.add_argument("--seed", type=seed, help="SITL seed")
    ap.add_argument(
        "--zenoh-listen",
        metavar="LOCATOR",
        default="tcp/0.0.0.0:7447",
        help="with --autopilot: where this process listens for the other processes",
    )
    ap.add_argument(
        "--zenoh-connect",
        metavar="LOCATOR",
        action="append",
        default=[],
        help="with --autopilot: also connect to these peers (the vehicle's camera publisher, "
        "a remote bridge, a zenoh router); the local children connect to them too",
    )
    ap.add_argument(
        "--camera",
        metavar="SOURCE",
        help="with --autopilot: start `rhtl camera` on this OpenCV source (device index, /dev/videoN, "
        "video file, URL; a GStreamer pipeline only with an OpenCV built with GStreamer) here; "
        "without it the frames come from a camera publisher elsewhere",
    )
    ap.add_argument(
        "--camera-intrinsics",
        metavar="FX,FY,CX,CY",
        help="with --camera: pinhole intrinsics in pixels",
    )
    ap.add_argument(
        "--camera-size", metavar="WxH", help="with --camera: resize frames to this size first"
    )
    ap.add_argument(
        "--no-vision-process",
        action="store_true",
        help="do not start `rhtl vision`; its observations come from elsewhere on zenoh",
    )
    ap.add_argument(
        "--lockstep",
        action="store_true",
        help="with --sitl: the SITL steps only when onboard and vision have answered "
        "(rhtl.lockstep): the same flight on a loaded or idle machine and at any --speed",
    )
    ap.add_argument("--signing-key", help="MAVLink 2 signing key (hex or passphrase)")
    ap.add_argument(
        "--insecure",
        action="store_true",
        help="fly a non-loopback autopilot link without MAVLink signing (warned on every start)",
    )
    ap.add_argument(
        "--gcs",
        metavar="URL",
        help="with --sitl: also send the SITL's GCS link here (udpout:127.0.0.1:14550 for "
        "QGroundControl); by default nothing is sent to a ground station",
    )
    ap.add_argument(
        "--camera-rate",
        type=rate_hz,
        default=CAMERA_RATE_HZ,
        metavar="HZ",
        help=f"SITL camera frames per simulated second (default {CAMERA_RATE_HZ:g})",
    )
    ap.add_argument(
        "--frame-every",
        type=int_in(0, 10**6, "a frame count"),
        default=10,
        help="record every N-th camera frame (default 10; 0 records none and does not subscribe to frames)",
    )
    ap.add_argument(
        "--startup-timeout-s",
        type=positive_seconds,
        default=60.0,
        help="wall seconds each child may take to become ready (default 60)",
    )
    ap.add_argument(
        "--onboard", choices=("child", "remote"), default="child",
        help="start the flight interface (`rhtl onboard`) as a child here (default), or use "
        "one already running next to the autopilot (remote: --autopilot is then its business)",
    )  # fmt: skip
    ap.add_argument(
        "--setpoint-on-pose", action="store_true",
        help="the onboard child computes a setpoint on each motion-capture pose",
    )  # fmt: skip
    ap.add_argument("--no-plot", action="store_true", help="skip DIR/trajectory.png")
    ap.add_argument(
        "--live",
        nargs="?",
        type=tcp_port,
        const=LIVE_PORT,
        metavar="PORT",
        help=f"serve the run over Foxglove WebSocket while flying (default port {LIVE_PORT})",
    )
    ap.add_argument("--json", action="store_true", help="also print summary.json on stdout")
    ap.add_argument("--quiet", action="store_true", help="no progress lines")
    return ap


@dataclass(frozen=True)
class RunArgs:
    mission_path: Path
    sitl: bool
    autopilot: str | None
    mocap: str | None
    duration_s: float
    speed: Speed
    record: Path
    heuristic: str
    seed: int | None
    zenoh_listen: str
    zenoh_connect: tuple[str, ...]
    vision_process: bool
    signing_key: str | None
    frame_every: int
    camera_rate_hz: float
    startup_timeout_s: float
    plot: bool
    quiet: bool
    camera: tuple[str, ...] = ()  # `rhtl camera` options, real flights only
    gcs: str | None = None  # the SITL's GCS link (with --sitl)
    live_port: int | None = None  # Foxglove WebSocket (--live)
    json: bool = False  # print the summary on stdout (--json)
    onboard: str = "child"  # child: start `rhtl onboard` here; remote: one runs elsewhere
    setpoint_on_pose: bool = False
    insecure: bool = False
    lockstep: bool = False  # --lockstep: the SITL waits for onboard and vision every step


def _is_fleet_file(path: Path) -> bool:
    """Whether ``path`` holds ``[[vehicles]]`` (an unreadable or invalid file: no; the
    mission loader reports it with its line and key)."""
    from rhtl.fleet import load_fleet
    from rhtl.mission import MissionError

    try:
        return load_fleet(path).is_fleet
    except MissionError:
        return False


def parse_args(argv: list[str]) -> RunArgs:
    """Parse and cross-check the command line; raises :class:`UsageError`."""
    ns = build_parser().parse_args(argv)  # SystemExit(2) with argparse's own message
    # a fleet file without --sitl flies the vehicles its [[vehicles]] name (link, mocap)
    real_fleet = ns.autopilot is None and not ns.sitl and _is_fleet_file(ns.mission)
    sitl = ns.autopilot is None and not real_fleet
    if real_fleet and (ns.mocap is not None or ns.camera is not None or ns.gcs is not None):
        raise UsageError(
            "--mocap, --camera and --gcs are per vehicle in a fleet file: each vehicle's "
            "[[vehicles]] link and mocap; its camera publisher runs on board"
        )
    if real_fleet and ns.speed != Speed(1.0):
        raise UsageError("--speed is for the SITL (--sitl); a real fleet flies in real time")
    if sitl and ns.mocap is not None:
        raise UsageError(
            "--mocap is for a real flight (--autopilot URL); the SITL publishes its own motion capture"
        )
    mocap = ns.mocap
    if not sitl and not real_fleet:
        if mocap is None:
            raise UsageError(
                "--autopilot needs --mocap URL (natnet://HOST, vicon://HOST?object=NAME, ...; "
                "or --mocap zenoh if poses are already published)"
            )
        if mocap != "zenoh":
            from rhtl.mocap_urls import MocapUrlError, parse_mocap_url, require_extra

            try:
                require_extra(parse_mocap_url(mocap))
            except MocapUrlError as exc:
                raise UsageError(str(exc)) from None
        from rhtl.links import LinkUrlError, parse_link_url

        try:
            parse_link_url(ns.autopilot)
        except LinkUrlError as exc:
            raise UsageError(str(exc)) from None
        if ns.speed != Speed(1.0):
            raise UsageError("--speed is for the SITL; a real flight runs in real time")
    if ns.lockstep and not sitl:
        raise UsageError("--lockstep is for the bundled SITL (--sitl)")
    if ns.lockstep and (ns.no_vision_process or ns.setpoint_on_pose or ns.onboard != "child"):
        raise UsageError(
            "--lockstep needs the stack's own vision and onboard children "
            "(not --no-vision-process, --setpoint-on-pose or --onboard remote)"
        )
    from rhtl.zenoh_config import ZenohEndpointError, make_config

    try:  # with --sitl only the syntax: the locators are chosen here (and follow security)
        make_config(
            listen=[ns.zenoh_listen],
            connect=list(ns.zenoh_connect),
            **({"security": None} if sitl else {}),
        )
    except ZenohEndpointError as exc:
        raise UsageError(str(exc)) from None
    camera: tuple[str, ...] = ()
    if ns.camera is not None:
        if sitl:
            raise UsageError(
                "--camera is for a real flight (--autopilot URL); the SITL renders its own camera"
            )
        if not ns.camera_intrinsics:
            raise UsageError(
                "--camera needs --camera-intrinsics FX,FY,CX,CY (pixels of the published image)"
            )
        from vision.camera_publisher import check_source, parse_intrinsics, parse_size

        try:
            check_source(ns.camera)  # a GStreamer pipeline without GStreamer: refused here
            parse_intrinsics(ns.camera_intrinsics)
            if ns.camera_size:
                parse_size(ns.camera_size)
        except ValueError as exc:
            raise UsageError(
                str(exc)
                .replace("--intrinsics", "--camera-intrinsics")
                .replace("--size", "--camera-size")
                .replace("--source", "--camera")
            ) from None
        camera = (
            "--source",
            ns.camera,
            "--intrinsics",
            ns.camera_intrinsics,
            *(("--size", ns.camera_size) if ns.camera_size else ()),
        )
    elif ns.camera_intrinsics or ns.camera_size:
        raise UsageError("--camera-intrinsics and --camera-size go with --camera SOURCE")
    if ns.signing_key is not None and not ns.signing_key:
        raise UsageError("--signing-key: expected a key (hex or passphrase), got an empty string")
    if ns.gcs is not None:
        if not sitl:
            raise UsageError("--gcs is for the SITL; a real autopilot has its own GCS links")
        from sitl.mavlink_link import LinkUrlError as UdpUrlError
        from sitl.mavlink_link import UdpUrl

        try:
            UdpUrl.parse(ns.gcs, "--gcs")
        except UdpUrlError as exc:
            raise UsageError(str(exc)) from None
    if sitl and ns.zenoh_connect:
        raise UsageError(
            "--zenoh-connect is for a real flight (--autopilot URL); the SITL's endpoints are chosen here"
        )
    if ns.frame_every < 0:
        raise UsageError(f"--frame-every {ns.frame_every}: expected an integer >= 0")
    # a fleet's links are checked per vehicle (cli_run_fleet), which also refuses --autopilot
    if ns.autopilot is not None and not _is_fleet_file(ns.mission):
        from rhtl.link_policy import UnsignedLinkRefused, unsigned_link_warning
        from rhtl.security.environment import lab_signing_key_hex

        try:
            unsigned_link_warning(
                ns.autopilot, ns.signing_key or lab_signing_key_hex(), ns.insecure
            )
        except UnsignedLinkRefused as exc:
            raise UsageError(str(exc)) from None
    record = ns.record or Path("runs") / _dt.datetime.now().strftime("%Y%m%d-%H%M%S")
    return RunArgs(
        mission_path=ns.mission,
        sitl=sitl,
        autopilot=ns.autopilot,
        mocap=mocap,
        duration_s=ns.duration_s,
        speed=ns.speed,
        record=record,
        heuristic=ns.heuristic,
        seed=ns.seed,
        zenoh_listen=ns.zenoh_listen,
        zenoh_connect=tuple(ns.zenoh_connect),
        vision_process=not ns.no_vision_process,
        signing_key=ns.signing_key,
        camera=camera,
        frame_every=ns.frame_every,
        camera_rate_hz=ns.camera_rate,
        startup_timeout_s=ns.startup_timeout_s,
        plot=not ns.no_plot,
        quiet=ns.quiet,
        gcs=ns.gcs,
        live_port=ns.live,
        json=ns.json,
        onboard=ns.onboard,
        setpoint_on_pose=ns.setpoint_on_pose,
        insecure=ns.insecure,
        lockstep=ns.lockstep,
    )
