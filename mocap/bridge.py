"""The bridge: poses from any back-end (:mod:`mocap.backend`) -> ENU/FLU -> zenoh.

Every pose is converted with :func:`rhtl.frames.mocap_pose_to_enu` for the source's up axis
(:mod:`rhtl.mocap_urls` documents each system's convention) and published as the same
:class:`rhtl.messages.MocapPose` the SITL sends, on :func:`rhtl.keys.mocap_pose`, stamped
with the reception time in UTC epoch seconds (as ``rhtl camera`` stamps frames). Poses
with a non-finite value or a zero quaternion (an occluded Qualisys body) are dropped.

**Up-axis check.** A vehicle is level and above the floor when the bridge starts. With the
wrong up axis its height and a horizontal coordinate swap, and a turn about the real up
axis looks like a pitch or roll: if the first pose is more than 45 degrees from level or
more than 0.25 m below the floor, the bridge says so on stderr once, naming the ``up_axis``
to try (Motive's default is Y up).
"""

from __future__ import annotations

import logging
import math
import threading
from dataclasses import dataclass
from typing import Any

from mocap.backend import MocapBackend, RawPose
from rhtl import keys
from rhtl.frames import mocap_pose_to_enu, quat_to_matrix
from rhtl.messages import MocapPose
from rhtl.publisher_lock import put_with_source

log = logging.getLogger(__name__)

TILT_WARNING_DEG = 45.0
BELOW_FLOOR_M = 0.25
SILENCE_WARNING_S = 2.0


@dataclass
class BridgeStats:
    published: int = 0
    dropped_invalid: int = 0
    silences: int = 0


class MocapBridge:
    """Publishes one back-end's poses of one body on zenoh (session opened by ``main``)."""

    def __init__(self, session: Any, backend: MocapBackend, up_axis: str, vehicle: str) -> None:
        self.backend = backend
        self.up_axis = up_axis
        self.stats = BridgeStats()
        self.warnings: list[str] = []
        self._checked_tilt = False
        self._pub = session.declare_publisher(keys.mocap_pose(vehicle), express=True)

    def convert(self, raw: RawPose) -> MocapPose | None:
        vals = (*raw.pos_m, *raw.q_wxyz)
        if not all(map(math.isfinite, vals)) or sum(c * c for c in raw.q_wxyz) < 1e-12:
            self.stats.dropped_invalid += 1
            return None
        pos, q = mocap_pose_to_enu(raw.pos_m, raw.q_wxyz, self.up_axis)
        return MocapPose(t_s=raw.t_s, pos_enu_m=pos, quat_enu_flu_wxyz=q, seq=raw.seq)

    def publish(self, raw: RawPose) -> MocapPose | None:
        pose = self.convert(raw)
        if pose is None:
            return None
        if not self._checked_tilt:
            self._checked_tilt = True
            self._check_up(pose)
        put_with_source(self._pub, pose.to_bytes(), pose.seq)
        self.stats.published += 1
        return pose

    def _check_up(self, pose: MocapPose) -> None:
        up_z = float(quat_to_matrix(pose.quat_enu_flu_wxyz)[2, 2])
        tilt = math.degrees(math.acos(max(-1.0, min(1.0, up_z))))
        z = pose.pos_enu_m[2]
        if tilt > TILT_WARNING_DEG or z < -BELOW_FLOOR_M:
            other = "z" if self.up_axis == "y" else "y"
            looks = (
                f"tilted {tilt:.0f} degrees"
                if tilt > TILT_WARNING_DEG
                else f"{-z:.2f} m below the floor"
            )
            msg = (
                f"the vehicle looks {looks} with up_axis={self.up_axis}: is the stream's up "
                f"axis {other}? (Motive streams Y up unless set to Z; try up_axis={other} in the "
                "URL, or check the rigid body's orientation and the system's origin)"
            )
            self.warnings.append(msg)
            log.warning("%s", msg)

    def run(self, stop: threading.Event, poll_s: float = 0.5) -> None:
        """Publish until ``stop``; a back-end failure raises
        :class:`mocap.backend.MocapConnectError`."""
        quiet_s = 0.0
        while not stop.is_set():
            raw = self.backend.next_pose(poll_s)
            if raw is None:
                quiet_s += poll_s
                if quiet_s >= SILENCE_WARNING_S and quiet_s - poll_s < SILENCE_WARNING_S:
                    self.stats.silences += 1
                    log.warning(
                        "%s: no pose of the rigid body for %.0f s (not tracked, or not streaming)",
                        self.backend.description,
                        quiet_s,
                    )
                continue
            quiet_s = 0.0
            self.publish(raw)

    def close(self) -> None:
        self._pub.undeclare()
