"""What the MAVLink port takes from the autopilot it locked on to (an outside review of
issue 13): only that (system, component)'s frames, only finite position telemetry, and a
round trip that cannot stay at its last good figure while the answers stop.

Frames are packed by a pymavlink encoder with the sender's ids and decoded by a parser, as
they arrive off a socket, and handed to the port's receive handler; the clock is manual.
"""

from __future__ import annotations

import math
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from onboard.mavlink_port import TIMESYNC_SILENT_RUN, MavlinkPort
from rhtl.clock import ManualClock


class _Out:
    def write(self, b: bytes) -> None: ...


def _wire(msg: Any, sysid: int = 1, compid: int = 1) -> Any:
    """``msg`` as the port's reader gets it from (sysid, compid)."""
    enc = mavlink2.MAVLink(_Out(), srcSystem=sysid, srcComponent=compid)
    dec = mavlink2.MAVLink(_Out())
    return dec.parse_char(bytes(msg.pack(enc)))


def _heartbeat() -> Any:
    return mavlink2.MAVLink_heartbeat_message(
        mavlink2.MAV_TYPE_QUADROTOR, mavlink2.MAV_AUTOPILOT_PX4, 0, 0, 4, 3
    )


def _lpn(x: float, y: float, z: float) -> Any:
    return mavlink2.MAVLink_local_position_ned_message(1000, x, y, z, 0.0, 0.0, 0.0)


def _port() -> tuple[MavlinkPort, ManualClock, list[Any]]:
    clock = ManualClock(10.0)
    port = MavlinkPort("udpin://127.0.0.1:1", clock)
    sent: list[Any] = []
    port.send = sent.append  # type: ignore[method-assign]
    port._handle(_wire(_heartbeat()))  # locks on to (1, 1)
    assert port.target == (1, 1) and port.dialect is not None
    return port, clock, sent


def test_another_component_of_the_autopilots_system_is_not_the_autopilot() -> None:
    port, _clock, _ = _port()
    port._handle(_wire(_lpn(1.0, 2.0, -1.0)))
    port._handle(_wire(_lpn(5.0, 5.0, -1.0), compid=191))  # a companion computer
    lp = port.latest("LOCAL_POSITION_NED")
    assert (lp.x, lp.y, lp.z) == (1.0, 2.0, -1.0)
    assert port.foreign_frames_ignored == 1


def test_non_finite_or_absurd_position_telemetry_is_dropped_and_counted() -> None:
    port, _clock, _ = _port()
    port._handle(_wire(_lpn(1.0, 2.0, -1.0)))
    for bad in ((math.nan, 0.0, -1.0), (0.0, math.inf, -1.0), (1e30, 0.0, -1.0)):
        port._handle(_wire(_lpn(*bad)))
    lp = port.latest("LOCAL_POSITION_NED")
    assert (lp.x, lp.y, lp.z) == (1.0, 2.0, -1.0)
    assert port.bad_telemetry_ignored == 3
    assert port.link_stats()["bad_telemetry_ignored"] == 3


def _answer(port: MavlinkPort, request: Any) -> None:
    port._handle(_wire(mavlink2.MAVLink_timesync_message(123, request.ts1)))


def test_the_round_trip_cannot_stay_at_its_last_good_figure() -> None:
    port, clock, sent = _port()
    port._send_timesync()
    clock.advance(0.02)
    _answer(port, sent[-1])
    assert math.isclose(port.rtt_s() or 0.0, 0.02)
    # the uplink stalls, telemetry flows: requests go unanswered
    for _ in range(TIMESYNC_SILENT_RUN - 1):
        clock.advance(1.0)
        port._send_timesync()
        port._handle(_wire(_lpn(1.0, 2.0, -1.0)))
    assert math.isclose(port.rtt_s() or 0.0, 0.02)  # a run loss can explain: unchanged
    clock.advance(1.0)
    port._send_timesync()
    # at least the age of the oldest unanswered request (sent 9 s ago)
    assert math.isclose(port.rtt_s() or 0.0, TIMESYNC_SILENT_RUN - 1.0)
    # a round trip longer than the old memory of 8 requests is still measured
    first_silent = sent[1]
    _answer(port, first_silent)
    assert math.isclose(port.rtt_s() or 0.0, TIMESYNC_SILENT_RUN - 1.0)


def test_a_lost_request_before_an_answer_is_forgotten() -> None:
    """Answers come in order: an unanswered request older than an answered one was lost and
    never counts as latency (20 % loss must fly on)."""
    port, clock, sent = _port()
    for k in range(60):
        clock.advance(1.0)
        port._send_timesync()
        if k % 3 != 0:  # one in three lost
            clock.advance(0.02)
            _answer(port, sent[-1])
    assert (port.rtt_s() or 1.0) < 0.05
    assert len(port._timesync_sent) <= 1
