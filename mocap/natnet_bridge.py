"""``rhtl mocap-bridge``: an Optitrack NatNet stream → the same zenoh MocapPose the SITL sends.

    rhtl mocap-bridge --server 192.168.1.10 --local 192.168.1.20 --rigid-body 1 \\
        --zenoh-listen tcp/0.0.0.0:7447 [--unicast] [--up-axis y|z] [--vehicle quad]

Design decisions:

* NatNet comes from the ``natnet`` package (optional dependency ``rhtl[natnet]``), imported
  only when the bridge runs; without it the command says how to install it (exit 1).
* Frames: Motive streams Y-up by default (x, y up, z); with ``--up-axis y`` a point maps to
  ENU as ``(x, -z, y)``, with ``--up-axis z`` (Motive's Z-up streaming) as ``(x, y, z)``.
  The rigid body's own axes are assumed to have been aligned with the world's when the
  body was created in Motive with the vehicle facing +x, so the same axis map turns the
  streamed orientation into ``quat_enu_flu_wxyz``. NatNet quaternions are (x, y, z, w);
  ours are (w, x, y, z).
* Time: ``t_s`` is UTC epoch seconds (:class:`rhtl.clock.EpochClock`) at reception, the
  same base as ``rhtl camera``'s frames, so the vision process can interpolate poses to frame
  times across processes and machines (synchronise them with NTP/PTP); the runner measures
  staleness from arrival, so its own clock need not agree.
* A body that Motive reports as not tracked is not published: the flight interface's
  motion-capture watchdog must see the gap.
"""

from __future__ import annotations

import argparse
import logging
import sys
import threading
from collections.abc import Sequence
from typing import Any

import numpy as np

from rhtl.frames import matrix_to_quat, quat_to_matrix
from rhtl.messages import MocapPose

log = logging.getLogger(__name__)

# Motive axes -> ENU, by up axis.
AXES_TO_ENU = {
    "y": np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]]),
    "z": np.eye(3),
}


def natnet_to_pose(
    pos_m: Sequence[float], rot_xyzw: Sequence[float], t_s: float, seq: int, up_axis: str = "y"
) -> MocapPose:
    """A NatNet rigid-body position (m) and quaternion (x, y, z, w) as an ENU MocapPose."""
    m = AXES_TO_ENU[up_axis]
    p = m @ np.asarray(pos_m, dtype=float)
    x, y, z, w = (float(c) for c in rot_xyzw)
    r = m @ quat_to_matrix((w, x, y, z)) @ m.T
    q = matrix_to_quat(r)
    return MocapPose(
        t_s=t_s, pos_enu_m=(float(p[0]), float(p[1]), float(p[2])), quat_enu_flu_wxyz=q, seq=seq
    )


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="rhtl mocap-bridge", description="Bridge Optitrack NatNet rigid-body poses to zenoh."
    )
    p.add_argument("--server", default="127.0.0.1", help="Motive (NatNet server) IP address")
    p.add_argument(
        "--local", default="127.0.0.1", help="this machine's IP address on the Motive network"
    )
    p.add_argument("--unicast", action="store_true", help="unicast instead of multicast")
    p.add_argument(
        "--rigid-body", type=int, default=1, help="streaming ID of the vehicle's rigid body"
    )
    p.add_argument("--up-axis", choices=("y", "z"), default="y", help="Motive's up axis")
    p.add_argument("--vehicle", default="quad", help="vehicle name in the zenoh key")
    p.add_argument(
        "--zenoh-listen", action="append", default=[], help="zenoh endpoint to listen on"
    )
    p.add_argument(
        "--zenoh-connect", action="append", default=[], help="zenoh endpoint to connect to"
    )
    return p


class NatNetBridge:
    """Publishes the chosen rigid body of every NatNet frame on zenoh."""

    def __init__(
        self, session: Any, clock: Any, rigid_body_id: int, vehicle: str, up_axis: str
    ) -> None:
        from rhtl import keys

        self.clock = clock
        self.rigid_body_id = rigid_body_id
        self.up_axis = up_axis
        self.published = 0
        self._pub = session.declare_publisher(keys.mocap_pose(vehicle), express=True)

    def on_frame(self, frame: Any) -> None:
        for rb in frame.rigid_bodies:
            if rb.id_num != self.rigid_body_id:
                continue
            if rb.tracking_valid is False:
                return
            pose = natnet_to_pose(
                rb.pos, rb.rot, self.clock.now_s(), frame.prefix.frame_number, self.up_axis
            )
            self._pub.put(pose.to_bytes())
            self.published += 1
            return


def main(argv: Sequence[str]) -> int:
    args = _parser().parse_args(list(argv))
    try:
        import natnet
    except ImportError:
        print(
            "rhtl mocap-bridge: the 'natnet' package is not installed (pip install 'rhtl[natnet]')",
            file=sys.stderr,
        )
        return 1
    from rhtl.clock import EpochClock
    from rhtl.zenoh_config import open_session

    try:
        session = open_session(listen=args.zenoh_listen, connect=args.zenoh_connect)
    except ValueError as exc:
        print(f"rhtl mocap-bridge: {exc}", file=sys.stderr)
        return 2
    clock = EpochClock()
    bridge = NatNetBridge(session, clock, args.rigid_body, args.vehicle, args.up_axis)
    client = natnet.NatNetClient(
        server_ip_address=args.server, local_ip_address=args.local, use_multicast=not args.unicast
    )
    client.on_data_frame_received_event.handlers.append(bridge.on_frame)
    stop = threading.Event()
    try:
        with client:
            print(
                f"mocap-bridge: NatNet {args.server} rigid body {args.rigid_body} -> zenoh",
                flush=True,
            )
            client.run_async()
            while not stop.wait(1.0):
                log.info("published %d poses", bridge.published)
    except KeyboardInterrupt:
        pass
    except (OSError, natnet.NatNetError) as exc:
        print(
            f"rhtl mocap-bridge: NatNet server {args.server}: {type(exc).__name__}: {exc or 'no answer'}",
            file=sys.stderr,
        )
        return 1
    finally:
        session.close()
    return 0
