"""OptiTrack over NatNet (``natnet://``): the ``natnet`` package's client, in-process.

Design decisions:

* ``natnet`` (extra ``rhtl[natnet]``) is pure Python: its connect has a timeout and cannot
  freeze the process, it supports unicast (keep-alives) and keeps untracked bodies with a
  ``tracking_valid`` flag, which is why it serves OptiTrack better than libmotioncapture's
  ``optitrack`` back-end (multicast only, untracked bodies vanish). Imported only here.
* Frames: Motive's own axes (Y up by default); the bridge converts them
  (:func:`rhtl.frames.mocap_pose_to_enu`). NatNet quaternions are (x, y, z, w); ours are
  (w, x, y, z).
* A body that Motive reports as not tracked gives no pose.
* Time: reception in UTC epoch seconds (the bridge's clock).
"""

from __future__ import annotations

import queue
from collections.abc import Sequence
from typing import Any

from mocap.backend import MocapConnectError, RawPose
from rhtl.clock import Clock
from rhtl.frames import mocap_pose_to_enu
from rhtl.messages import MocapPose
from rhtl.mocap_urls import MocapUrl


def natnet_to_pose(
    pos_m: Sequence[float], rot_xyzw: Sequence[float], t_s: float, seq: int, up_axis: str = "y"
) -> MocapPose:
    """A NatNet rigid-body position (m) and quaternion (x, y, z, w) as an ENU MocapPose."""
    x, y, z, w = (float(c) for c in rot_xyzw)
    pos, q = mocap_pose_to_enu(pos_m, (w, x, y, z), up_axis)
    return MocapPose(t_s=t_s, pos_enu_m=pos, quat_enu_flu_wxyz=q, seq=seq)


class NatNetSource:
    """The chosen rigid body of every NatNet frame, as :class:`mocap.backend.RawPose`."""

    def __init__(self, source: MocapUrl, clock: Clock, client: Any = None) -> None:
        self.source = source
        self.clock = clock
        self.rigid_body_id = int(source.body)
        self.description = f"NatNet {source.host} rigid body {source.body}"
        self._queue: queue.Queue[RawPose] = queue.Queue(maxsize=1000)
        self._client = client

    def on_frame(self, frame: Any) -> None:
        """NatNet's data-frame callback (its receiving thread)."""
        for rb in frame.rigid_bodies:
            if rb.id_num != self.rigid_body_id:
                continue
            if rb.tracking_valid is False:
                return
            x, y, z, w = (float(c) for c in rb.rot)
            raw = RawPose(
                t_s=self.clock.now_s(),
                pos_m=(float(rb.pos[0]), float(rb.pos[1]), float(rb.pos[2])),
                q_wxyz=(w, x, y, z),
                seq=int(frame.prefix.frame_number),
            )
            try:
                self._queue.put_nowait(raw)
            except queue.Full:  # nobody reads: keep the newest
                self._queue.get_nowait()
                self._queue.put_nowait(raw)
            return

    def connect(self, timeout_s: float) -> None:
        import natnet

        s = self.source
        if self._client is None:
            self._client = natnet.NatNetClient(
                server_ip_address=s.host, local_ip_address=s.local, use_multicast=not s.unicast
            )
        self._client.on_data_frame_received_event.handlers.append(self.on_frame)
        try:
            self._client.connect(timeout=timeout_s)
        except TimeoutError:
            raise MocapConnectError(
                f"NatNet server {s.host}: no answer within {timeout_s:g} s (is Motive running on "
                f"{s.host} with streaming on, its command port 1510 reachable, and local={s.local} "
                "this machine's address on that network?)"
            ) from None
        except (OSError, natnet.NatNetError) as exc:
            raise MocapConnectError(
                f"NatNet server {s.host}: {type(exc).__name__}: {exc or 'no reason given'} "
                f"(local={s.local} must be an address of this machine)"
            ) from None
        self._client.run_async()

    def next_pose(self, timeout_s: float) -> RawPose | None:
        try:
            return self._queue.get(timeout=timeout_s)
        except queue.Empty:
            return None

    def close(self) -> None:
        if self._client is not None:
            self._client.shutdown()
