"""The MAVLink link talks only to the autopilot it locked on to (issue 13): real UDP sockets,
a fake autopilot streaming heartbeats and LOCAL_POSITION_NED, and 300 strangers sending
autopilot heartbeats (same system id) while a thread sends setpoints as fast as it can.
With pymavlink's own ``udpin`` every stranger joined the send set (and received our
setpoints) and the sending thread died of "Set changed size during iteration"."""

from __future__ import annotations

import socket
import threading
import time

from pymavlink.dialects.v20 import common as mavlink2

from onboard.mavlink_port import MavlinkPort
from rhtl.clock import WallClock
from rhtl.processes import free_udp_port


class _Out:
    def write(self, b: bytes) -> None: ...


def _frame(sysid: int, msg: object) -> bytes:
    mav = mavlink2.MAVLink(_Out(), srcSystem=sysid, srcComponent=1)
    return bytes(msg.pack(mav))  # type: ignore[attr-defined]


def _heartbeat(sysid: int = 1) -> bytes:
    return _frame(
        sysid,
        mavlink2.MAVLink_heartbeat_message(
            mavlink2.MAV_TYPE_QUADROTOR, mavlink2.MAV_AUTOPILOT_PX4, 0, 0, 4, 3
        ),
    )


def _lpn(t_ms: int) -> bytes:
    return _frame(1, mavlink2.MAVLink_local_position_ned_message(t_ms, 1, 2, -1, 0, 0, 0))


def test_strangers_are_ignored_counted_bounded_and_never_sent_to() -> None:
    port_no = free_udp_port()
    clock = WallClock()
    port = MavlinkPort(f"udpin://127.0.0.1:{port_no}", clock)
    ap = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    ap.bind(("127.0.0.1", 0))
    ap.settimeout(0.01)
    stop = threading.Event()
    ap_rx: list[bytes] = []

    def autopilot() -> None:
        k = 0
        while not stop.is_set():
            if k % 10 == 0:
                ap.sendto(_heartbeat(), ("127.0.0.1", port_no))
            ap.sendto(_lpn(k), ("127.0.0.1", port_no))
            k += 1
            try:
                while True:
                    ap_rx.append(ap.recv(65535))
            except OSError:
                pass

    t_ap = threading.Thread(target=autopilot, daemon=True)
    t_ap.start()
    send_errors: list[BaseException] = []
    strangers: list[socket.socket] = []
    try:
        port.connect(timeout_s=5.0)

        def sender() -> None:
            msg = mavlink2.MAVLink_set_position_target_local_ned_message(
                0, 1, 1, 1, 2503, 0, 0, 0, 0.1, 0, 0, 0, 0, 0, 0, 0
            )
            try:
                for _ in range(3000):
                    port.send(msg)
            except BaseException as exc:  # what killed the old setpoint thread
                send_errors.append(exc)

        t_tx = threading.Thread(target=sender)
        t_tx.start()
        for _ in range(300):
            s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            s.bind(("127.0.0.1", 0))
            s.setblocking(False)
            s.sendto(_heartbeat(), ("127.0.0.1", port_no))  # spoofs the autopilot's system id
            strangers.append(s)
        t_tx.join(30.0)
        hb_before = port.heartbeat()
        time.sleep(0.3)
        assert send_errors == []
        assert port.rx_errors == 0 and port.failure is None
        leaked = 0
        for s in strangers:
            try:
                s.recv(65535)
                leaked += 1
            except OSError:
                pass
        assert leaked == 0, f"{leaked} strangers received our traffic"
        udp = port.udp
        assert udp is not None
        stats = udp.stats()
        assert stats["foreign_datagrams"] >= 300 and stats["foreign_senders"] <= 64
        assert ap_rx, "the autopilot received nothing"
        assert port.target == (1, 1) and hb_before is not None
        # link health from telemetry alone
        assert port.last_message_s() is not None
        assert clock.now_s() - port.last_message_s() < 0.5
    finally:
        stop.set()
        t_ap.join(2.0)
        port.close()
        ap.close()
        for s in strangers:
            s.close()


def test_with_a_key_unsigned_frames_never_keep_the_link_alive() -> None:
    """Issue 14.3: with signing, an unsigned heartbeat or telemetry frame from the locked
    autopilot's own address does not refresh link health (counted, ignored)."""
    key = bytes(range(32))
    port_no = free_udp_port()
    clock = WallClock()
    port = MavlinkPort(f"udpin://127.0.0.1:{port_no}", clock, signing_key=key)
    ap = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    ap.bind(("127.0.0.1", 0))
    signed = mavlink2.MAVLink(_Out(), srcSystem=1, srcComponent=1)
    signed.signing.secret_key = key
    signed.signing.sign_outgoing = True
    signed.signing.timestamp = int((time.time() - 1420070400) * 1e5)
    hb = mavlink2.MAVLink_heartbeat_message(
        mavlink2.MAV_TYPE_QUADROTOR, mavlink2.MAV_AUTOPILOT_PX4, 0, 0, 4, 3
    )
    stop = threading.Event()

    def send_signed() -> None:
        while not stop.is_set():
            ap.sendto(bytes(hb.pack(signed)), ("127.0.0.1", port_no))
            time.sleep(0.05)

    t = threading.Thread(target=send_signed, daemon=True)
    t.start()
    try:
        port.connect(timeout_s=5.0)
        stop.set()
        t.join(1.0)
        time.sleep(0.1)
        last = port.last_message_s()
        assert last is not None
        for k in range(40):  # unsigned, from the autopilot's own address and ids
            ap.sendto(_heartbeat(), ("127.0.0.1", port_no))
            ap.sendto(_lpn(k), ("127.0.0.1", port_no))
            time.sleep(0.01)
        time.sleep(0.2)
        assert port.last_message_s() == last
        assert port.unsigned_heartbeats_ignored >= 30
        assert port.latest("LOCAL_POSITION_NED") is None
    finally:
        stop.set()
        port.close()
        ap.close()
