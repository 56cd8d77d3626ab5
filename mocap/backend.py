"""The small interface every motion-capture back-end implements for the bridge.

A back-end connects to its system (raising :class:`MocapConnectError` that says why when it
cannot) and then hands over the chosen rigid body's poses, in the system's own axes, as
:class:`RawPose`; the bridge (:mod:`mocap.bridge`) converts and publishes them. A frame in
which the body is not tracked gives no pose: the flight interface's motion-capture watchdog
must see the gap. Back-ends: :mod:`mocap.natnet_bridge` (OptiTrack NatNet, in-process) and
:mod:`mocap.motioncapture_source` (libmotioncapture, in a worker process).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

from mocap.errors import MocapError
from rhtl.frames import Quat, Vec3


class MocapConnectError(MocapError, RuntimeError):
    """The system cannot be reached or used; ``str()`` says why and what to check."""


@dataclass(frozen=True)
class RawPose:
    """One capture of the chosen body: reception time (UTC epoch seconds), position (m) and
    attitude (w, x, y, z) in the system's world axes, and the system's frame number."""

    t_s: float
    pos_m: Vec3
    q_wxyz: Quat
    seq: int


class MocapBackend(Protocol):
    description: str

    def connect(self, timeout_s: float) -> None: ...

    def next_pose(self, timeout_s: float) -> RawPose | None:
        """The next pose of the chosen body, or None when none came within ``timeout_s``.
        Raises :class:`MocapConnectError` when the back-end has failed."""
        ...

    def close(self) -> None: ...
