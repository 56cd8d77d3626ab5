"""The planner's side of ``--lockstep`` (the protocol: :mod:`rhtl.lockstep`).

:class:`PlannerLockstep` publishes :class:`rhtl.lockstep.PlannerAck` on
:func:`rhtl.keys.lockstep_planner`: which observations the mission loop has handled
(:meth:`frame_handled`, called by :class:`ground_station.mission_runner.MissionRunner`) and
which commands the onboard process has acknowledged (:meth:`command_acked`, hooked to
:attr:`rhtl.onboard_client.OnboardClient.on_command_acked`). Both only grow; an answer
equal to the last one is not sent again. It answers once when made (the SITL waits for a
planner only after its first answer, and this one goes out before the take-off), and
:meth:`finish` says "never wait for me again" before the landing.

While the vehicle waits for a decision the SITL stops on every frame until this answer
says the frame is handled, or that the decision's command has been taken; while a move is
under way it does not wait for the planner at all.
"""

from __future__ import annotations

import logging
import threading
from typing import Any

from rhtl import keys
from rhtl.lockstep import PLANNER_DONE_SEQ, PlannerAck
from rhtl.publisher_lock import put_with_source

log = logging.getLogger(__name__)


class PlannerLockstep:
    def __init__(self, session: Any, vehicle: str = keys.DEFAULT_VEHICLE) -> None:
        import zenoh

        self._lock = threading.Lock()
        self._frame_seq = -1
        self._command_seq = 0
        self._last: PlannerAck | None = None
        self.answers_sent = 0
        self._pub = session.declare_publisher(
            keys.lockstep_planner(vehicle),
            congestion_control=zenoh.CongestionControl.BLOCK,
            express=True,
        )
        self._send()

    def frame_handled(self, frame_seq: int) -> None:
        """The loop is done with the observation of frame ``frame_seq`` (and every earlier)."""
        with self._lock:
            self._frame_seq = max(self._frame_seq, frame_seq)
            self._send()

    def command_acked(self, command_seq: int) -> None:
        """The onboard process has taken command ``command_seq``."""
        with self._lock:
            self._command_seq = max(self._command_seq, command_seq)
            self._send()

    def finish(self) -> None:
        """The loop has ended: the SITL must not wait for it any more (landing)."""
        self.command_acked(PLANNER_DONE_SEQ)

    def _send(self) -> None:
        ack = PlannerAck(self._frame_seq, self._command_seq)
        if ack == self._last:
            return
        self._last = ack
        put_with_source(self._pub, ack.to_bytes(), self.answers_sent)
        self.answers_sent += 1

    def undeclare(self) -> None:
        self._pub.undeclare()
