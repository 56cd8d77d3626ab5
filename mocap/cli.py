"""``rhtl mocap-bridge URL``: a lab's motion-capture system -> the zenoh MocapPose the SITL sends.

    rhtl mocap-bridge "natnet://192.168.1.10?rigid_body=1&local=192.168.1.20" \\
        --zenoh-listen tcp/0.0.0.0:7447 [--vehicle quad] [--connect-timeout-s 10]
    rhtl mocap-bridge "vicon://192.168.1.5?object=quad" --zenoh-connect tcp/GROUND:7447

The URL grammar, the systems and their axis conventions are :mod:`rhtl.mocap_urls`'s;
``natnet://`` runs :mod:`mocap.natnet_bridge` in-process, the others
:mod:`mocap.motioncapture_source` (libmotioncapture in a worker process). Exit status 2 for
a bad URL or a missing extra (naming the ``pip install``), before anything connects; 1 when
the system cannot be reached (the message says why and what to check) or fails later.
"""

from __future__ import annotations

import argparse
import logging
import signal
import sys
import threading
from collections.abc import Sequence

from mocap.backend import MocapBackend, MocapConnectError
from rhtl import keys
from rhtl.cli_options import add_vehicle_option, add_zenoh_options, positive_seconds
from rhtl.mocap_urls import MocapUrl, MocapUrlError, parse_mocap_url, require_extra

log = logging.getLogger(__name__)

DEFAULT_URL = "natnet://127.0.0.1"


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # type: ignore[override]
        raise MocapUrlError(message)


def _parser() -> argparse.ArgumentParser:
    p = _Parser(
        prog="rhtl mocap-bridge",
        description="Bridge a motion-capture system (OptiTrack, Vicon, Qualisys, VRPN) to zenoh poses.",
    )
    p.add_argument(
        "url",
        nargs="?",
        default=DEFAULT_URL,
        help="natnet://HOST?rigid_body=N, vicon://HOST?object=NAME, qualisys://..., "
        f"optitrack://..., vrpn://..., mock://?object=NAME&pose=... (default {DEFAULT_URL})",
    )
    add_vehicle_option(p)
    p.add_argument(
        "--connect-timeout-s",
        type=positive_seconds,
        default=10.0,
        help="give up on the system after this many seconds (default 10)",
    )
    add_zenoh_options(p)
    return p


def make_backend(source: MocapUrl) -> MocapBackend:
    if source.system.name == "natnet":
        from mocap.natnet_bridge import NatNetSource
        from rhtl.clock import EpochClock

        return NatNetSource(source, EpochClock())
    from mocap.motioncapture_source import MotionCaptureSource

    return MotionCaptureSource(source)


def main(argv: Sequence[str]) -> int:
    try:
        args = _parser().parse_args(list(argv))
        source = parse_mocap_url(args.url, "URL")
        require_extra(source, "URL")
        if not args.connect_timeout_s > 0:
            raise MocapUrlError(f"--connect-timeout-s {args.connect_timeout_s}: expected > 0")
        keys.mocap_pose(args.vehicle)
    except (MocapUrlError, ValueError) as exc:
        print(f"rhtl mocap-bridge: {exc}", file=sys.stderr)
        return 2
    from mocap.bridge import MocapBridge
    from rhtl.zenoh_config import open_session

    session = open_session(listen=args.zenoh_listen, connect=args.zenoh_connect)
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    backend: MocapBackend | None = None
    bridge: MocapBridge | None = None
    try:
        backend = make_backend(source)
        backend.connect(args.connect_timeout_s)
        bridge = MocapBridge(session, backend, source.up_axis, args.vehicle)
        print(
            f"rhtl mocap-bridge: {backend.description} (up axis {source.up_axis}) -> "
            f"{keys.mocap_pose(args.vehicle)}",
            flush=True,
        )
        bridge.run(stop)
    except MocapConnectError as exc:
        print(f"rhtl mocap-bridge: {exc}", file=sys.stderr)
        return 1
    finally:
        if bridge is not None:
            bridge.close()
            log.info("published %d poses", bridge.stats.published)
        if backend is not None:
            backend.close()
        session.close()
    return 0
