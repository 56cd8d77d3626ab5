"""One MAVLink 2 link to one autopilot over pymavlink: identity, signing, trust, commands,
parameters, message intervals, the latest message of each kind.

This is the transport under :class:`onboard.mavlink_backend.MavlinkBackend`, ``rhtl
preflight`` and ``rhtl signing setup``; it knows no flight logic.

Design decisions:

* rhtl's own identity (:class:`onboard.identity.MavIdentity`) in every frame and in its 1 Hz
  heartbeat (clock seconds), never QGroundControl's.
* Trust. The autopilot is the first component whose heartbeat names a real autopilot (not a
  GCS, not an onboard controller). With a signing key, only *signed* heartbeats count — for
  the link's liveness, the mode and the armed flag; unsigned ones are counted and ignored
  (PX4 and ArduPilot both pass unsigned heartbeats through, so the check has to be ours);
  every other unsigned message is dropped by the parser. Signatures are checked hash first
  (:mod:`rhtl.mavlink_signing`).
* A COMMAND_ACK is ours only when it comes from the autopilot and is addressed to our
  (system, component), or carries no address at all (old firmware); with QGroundControl on
  the same link its acknowledgements are not taken for ours.
* Commands are COMMAND_LONG, retried with an incremented confirmation; IN_PROGRESS extends
  the wait. :meth:`command` raises :class:`onboard.backend.BackendError` naming the command
  and the MAV_RESULT; :meth:`command_result` returns the result.
* Parameters: PARAM_REQUEST_READ / PARAM_SET confirmed by the PARAM_VALUE echo; INT32
  values travel byte-wise on PX4 (``int_bytewise``), cast on ArduPilot.
* ``tlog_path``: every frame in and out as a .tlog (8-byte big-endian Unix microseconds +
  the frame) that ``mavlogdump.py`` and MAVExplorer read; SETUP_SIGNING is never logged
  (the MAVLink signing guide).
* Every wait is measured on the injected clock.
* One peer (issue 13). On UDP the socket is :class:`onboard.mavlink_udp.PeerLockedUdp`:
  locked to the sender of the first trusted autopilot heartbeat (``udpin``) or to the
  destination (``udpout``); other senders are dropped before parsing and counted. Frames
  from other systems or components are not used either.
* Link health from any valid message of the locked autopilot (``last_message_s``), not
  from heartbeats alone: at 20 % loss LOCAL_POSITION_NED at 30 Hz keeps the link alive
  while three heartbeats in a row may be lost. With a key only signed frames reach
  ``_handle`` (unsigned heartbeats are counted and ignored), so an unsigned sender cannot
  keep a lost link looking alive.
* Latency: a TIMESYNC request (``tc1`` 0, ``ts1`` our clock in ns) every second from the
  heartbeat thread; the autopilot's answer echoes ``ts1`` (PX4 ``Timesync::
  handle_message``, src/modules/mavlink/mavlink_timesync.cpp; ArduPilot
  ``GCS_MAVLINK::handle_timesync``), so the round trip is measured on our clock alone.
  ``rtt_s()`` is the latest round trip, ``loss()`` the share of requests unanswered. It
  cannot go stale: up to :data:`TIMESYNC_PENDING` requests are remembered (a round trip of
  a minute is still measured), and once :data:`TIMESYNC_SILENT_RUN` requests in a row are
  unanswered the round trip is at least the age of the oldest of them (an uplink that
  stalls while telemetry flows would otherwise keep the last good figure for ever).
* Only the locked autopilot's (system, component) is used, for every message kind (a
  companion computer or a camera of the same system is not the autopilot), and its
  position telemetry only when finite and sane (:data:`TELEMETRY_FIELDS`), the rest
  counted in ``bad_telemetry_ignored``.
* Threads that cannot die: the reader and heartbeat threads catch every exception per
  iteration, log it and go on (counted in ``rx_errors``/``tx_errors``); only ``close``
  ends them.
"""

from __future__ import annotations

import collections
import logging
import math
import socket
import struct
import threading
import time
from collections.abc import Callable
from typing import Any

from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from onboard.backend import BackendError
from onboard.dialect import AutopilotDialect
from onboard.dialects import dialect_for
from onboard.identity import DEFAULT_IDENTITY, MavIdentity
from onboard.mavlink_udp import PeerLockedUdp
from rhtl.clock import Clock, ClockClosed
from rhtl.links import parse_link_url
from rhtl.mavlink_signing import use_reference_signature_check

log = logging.getLogger(__name__)

HEARTBEAT_LIVE_S = 3.0
# the autopilot's telemetry fields the flight logic reads, which must be finite and sane
# (PX4 publishes LOCAL_POSITION_NED only with a valid estimate; a NaN here is a fault, not
# a value: it once became a "mocap fault" and hid a fall from the landing check)
TELEMETRY_FIELDS: dict[str, tuple[str, ...]] = {
    "LOCAL_POSITION_NED": ("x", "y", "z", "vx", "vy", "vz"),
    "HOME_POSITION": ("x", "y", "z"),
}
MAX_TELEMETRY_ABS = 1e5  # metres or metres per second: far beyond any vehicle we fly
TIMESYNC_PENDING = 64  # requests remembered (1 Hz): a round trip of up to a minute is measured
# unanswered requests in a row after which the link's latency is taken to be at least the
# age of the oldest of them: at 20 % loss each way (36 % of round trips lost) a run of 10
# happens once in ~27 000 requests, while a stalled uplink reaches it in 10 s
TIMESYNC_SILENT_RUN = 10
_INT_TYPES = {
    mavlink2.MAV_PARAM_TYPE_INT8, mavlink2.MAV_PARAM_TYPE_UINT8, mavlink2.MAV_PARAM_TYPE_INT16,
    mavlink2.MAV_PARAM_TYPE_UINT16, mavlink2.MAV_PARAM_TYPE_INT32, mavlink2.MAV_PARAM_TYPE_UINT32,
}  # fmt: skip
_NOT_AUTOPILOTS = (mavlink2.MAV_TYPE_GCS, mavlink2.MAV_TYPE_ONBOARD_CONTROLLER)


def result_name(result: int) -> str:
    e = mavlink2.enums["MAV_RESULT"]
    return e[result].name if result in e else str(result)


def _sane(msg: Any, fields: tuple[str, ...]) -> bool:
    """Every one of ``fields`` of ``msg`` a finite number within :data:`MAX_TELEMETRY_ABS`."""
    for f in fields:
        v = getattr(msg, f, None)
        if not isinstance(v, int | float) or not math.isfinite(v) or abs(v) > MAX_TELEMETRY_ABS:
            return False
    return True


def _text(msg: Any) -> str:
    t = msg.text if isinstance(msg.text, str) else bytes(msg.text).decode("utf-8", "replace")
    return t.rstrip("\x00")


class MavlinkPort:
    def __init__(
        self,
        url: str,
        clock: Clock,
        identity: MavIdentity = DEFAULT_IDENTITY,
        signing_key: bytes | None = None,
        tlog_path: str | None = None,
    ) -> None:
        self.spec = parse_link_url(url)
        self.clock = clock
        self.identity = identity
        self._key = signing_key
        self._tlog_path = tlog_path
        self._conn: Any = None
        self._send_lock = threading.Lock()
        self._tlog_lock = threading.Lock()
        self._tlog: Any = None
        self._stop = threading.Event()
        self._threads: list[threading.Thread] = []
        self.cond = threading.Condition()
        self.target = (1, 1)
        self.dialect: AutopilotDialect | None = None
        self.mav_autopilot: int | None = None
        self._latest: dict[str, tuple[Any, float]] = {}
        self._hb: tuple[Any, float] | None = None
        self._acks: dict[int, Any] = {}
        self._params: dict[str, tuple[float, int]] = {}
        self.texts: collections.deque[str] = collections.deque(maxlen=16)
        self.rx_count = 0
        # --lockstep (onboard.lockstep_responder): the SITL ends each step's MAVLink with a
        # SYSTEM_TIME of the step's time; its latest value, and whether frames are stamped
        # with it rather than with the clock
        self.marker_s: float | None = None
        self.stamp_on_marker = False
        self.tx_count = 0
        self.unsigned_heartbeats_ignored = 0
        self.foreign_acks_ignored = 0
        self.foreign_frames_ignored = 0
        self.bad_telemetry_ignored = 0
        self.rx_errors = 0
        self.tx_errors = 0
        self.failure: str | None = None  # why a thread died, if one did
        self.udp: PeerLockedUdp | None = None
        self._last_msg_s: float | None = None
        self._timesync_sent: dict[int, float] = {}  # ts1 (ns) -> clock s, the last few
        self.timesync_sent = 0
        self.timesync_answered = 0
        self._rtt_s: float | None = None

    # ------------------------------------------------------------------ link
    @property
    def signing(self) -> bool:
        return self._key is not None

    def open(self) -> None:
        """Open the link and start the reader and heartbeat threads (idempotent)."""
        if self._conn is not None:
            return
        ident = self.identity
        kwargs: dict[str, Any] = dict(
            source_system=ident.sysid, source_component=ident.compid, autoreconnect=True
        )
        if self.spec.scheme == "serial":
            kwargs["baud"] = self.spec.baud
        try:
            conn = mavutil.mavlink_connection(self.spec.pymavlink_device(), **kwargs)
        except OSError as exc:
            raise BackendError(f"cannot open autopilot link {self.spec}: {exc}") from None
        # MAVLink 2 from the first byte (signing needs it), without touching the process env
        conn.mav = mavlink2.MAVLink(conn, srcSystem=ident.sysid, srcComponent=ident.compid)
        conn.mav.robust_parsing = True
        conn.WIRE_PROTOCOL_VERSION = "2.0"
        conn.first_byte = False
        use_reference_signature_check(conn.mav)
        if self.spec.scheme in ("udpin", "udpout"):
            peer = None
            if self.spec.scheme == "udpout":
                host, port = conn.destination_addr
                try:
                    peer = (socket.gethostbyname(host), int(port))
                except OSError as exc:
                    conn.close()
                    raise BackendError(f"cannot resolve {self.spec}: {exc}") from None
            self.udp = PeerLockedUdp(conn, peer)
        if self._key is not None:
            conn.setup_signing(
                self._key, sign_outgoing=True, allow_unsigned_callback=_allow_unsigned
            )
            use_reference_signature_check(conn.mav)
        if self._tlog_path:
            self._tlog = open(self._tlog_path, "wb")  # noqa: SIM115 - closed in close()
        self._conn = conn
        for target, name in ((self._reader, "mavlink-rx"), (self._heartbeats, "mavlink-hb")):
            t = threading.Thread(target=target, name=name, daemon=True)
            t.start()
            self._threads.append(t)

    def connect(self, timeout_s: float = 10.0) -> AutopilotDialect:
        """Open the link and wait for a trusted heartbeat from an autopilot rhtl can fly."""
        self.open()
        try:
            self.wait(
                lambda: self._hb is not None,
                timeout_s,
                f"a heartbeat from the autopilot on {self.spec}",
            )
        except BackendError as exc:
            if self.signing and self.unsigned_heartbeats_ignored:
                raise BackendError(
                    f"{exc}: {self.unsigned_heartbeats_ignored} unsigned heartbeats ignored; is the "
                    "key installed on the autopilot (rhtl signing setup)?"
                ) from None
            raise
        if self.dialect is None:
            raise BackendError(
                f"the autopilot on {self.spec} is MAV_AUTOPILOT {self.mav_autopilot}: rhtl flies "
                "PX4 (12) and ArduPilot (3)"
            )
        self._send_heartbeat()  # now that the link knows the autopilot's address: at once
        log.info("autopilot %s (sys %d comp %d) on %s as %s", self.dialect.name, *self.target,
                 self.spec, self.identity)  # fmt: skip
        return self.dialect

    def close(self) -> None:
        self._stop.set()
        for t in self._threads:
            t.join(timeout=2.0)
        self._threads.clear()
        if self._conn is not None:
            self._conn.close()
            self._conn = None
        with self._tlog_lock:
            if self._tlog is not None:
                self._tlog.close()
                self._tlog = None

    def send(self, msg: Any) -> None:
        conn = self._conn
        if conn is None:
            raise BackendError("autopilot link is not connected")
        with self._send_lock:
            conn.mav.send(msg)
            self.tx_count += 1
        if msg.get_type() != "SETUP_SIGNING":  # never log a key
            self._log_frame(msg)

    def send_named(self, name: str, fields: dict[str, Any]) -> None:
        """Send the message ``name`` (e.g. "ODOMETRY") with ``fields``."""
        cls = getattr(mavlink2, f"MAVLink_{name.lower()}_message")
        self.send(cls(**fields))

    def _log_frame(self, msg: Any) -> None:
        if self._tlog is None:
            return
        with self._tlog_lock:
            if self._tlog is not None:
                self._tlog.write(struct.pack(">Q", int(time.time() * 1e6)) + msg.get_msgbuf())

    def _reader(self) -> None:
        while not self._stop.is_set():
            conn = self._conn
            if conn is None:
                return
            try:
                msg = conn.recv_match(blocking=True, timeout=0.05)
                if msg is None or msg.get_type() == "BAD_DATA":
                    continue
                self._log_frame(msg)
                self.rx_count += 1
                self._handle(msg)
            except Exception as exc:  # never dies: count, log, go on (telemetry says the rest)
                if self._stop.is_set():
                    return
                self.rx_errors += 1
                if self.rx_errors <= 3 or self.rx_errors % 1000 == 0:
                    log.warning("MAVLink receive error %d: %s: %s", self.rx_errors,
                                type(exc).__name__, exc)  # fmt: skip
                time.sleep(0.001)

    def _send_heartbeat(self) -> None:
        self.send(
            mavlink2.MAVLink_heartbeat_message(
                self.identity.mav_type, mavlink2.MAV_AUTOPILOT_INVALID, 0, 0,
                mavlink2.MAV_STATE_ACTIVE, 3,
            )
        )  # fmt: skip

    def _send_timesync(self) -> None:
        if self.dialect is None:
            return
        ts1 = int(self.clock.now_s() * 1e9)
        with self.cond:
            self._timesync_sent[ts1] = self.clock.now_s()
            while len(self._timesync_sent) > TIMESYNC_PENDING:
                self._timesync_sent.pop(next(iter(self._timesync_sent)))
        self.timesync_sent += 1
        self.send(mavlink2.MAVLink_timesync_message(0, ts1))

    def _heartbeats(self) -> None:
        while not self._stop.is_set():
            try:
                self._send_heartbeat()
                self._send_timesync()
                self.clock.sleep(1.0)
            except ClockClosed:
                return
            except Exception as exc:  # never dies: a stalled clock or a send error, go on
                if self._stop.is_set():
                    return
                self.tx_errors += 1
                self.failure = f"heartbeat sender: {type(exc).__name__}: {exc}"
                if self.tx_errors <= 3 or self.tx_errors % 100 == 0:
                    log.warning("heartbeat sender error %d: %s", self.tx_errors, self.failure)
                self._stop.wait(0.2)

    def _handle(self, msg: Any) -> None:
        kind = msg.get_type()
        # --lockstep: stamped with the SITL's step marker (the tick before the message was
        # sent), not with when this thread got to it
        t = (
            self.marker_s
            if self.stamp_on_marker and self.marker_s is not None
            else self.clock.now_s()
        )
        src = (msg.get_srcSystem(), msg.get_srcComponent())
        with self.cond:
            if kind == "HEARTBEAT":
                if msg.type in _NOT_AUTOPILOTS or msg.autopilot == mavlink2.MAV_AUTOPILOT_INVALID:
                    return
                if self.signing and not msg.get_signed():
                    self.unsigned_heartbeats_ignored += 1
                    return
                if self._hb is None:
                    self.target = src
                    self.mav_autopilot = int(msg.autopilot)
                    self.dialect = dialect_for(int(msg.autopilot))
                    if self.udp is not None:
                        self.udp.lock(self.udp.last_rx_addr)
                if src != self.target:
                    self.foreign_frames_ignored += 1
                    return
                self._hb = (msg, t)
            elif self._hb is None or src != self.target:
                self.foreign_frames_ignored += 1
                return  # another system's or component's (a second vehicle, a companion)
            elif kind in TELEMETRY_FIELDS and not _sane(msg, TELEMETRY_FIELDS[kind]):
                self.bad_telemetry_ignored += 1
                return
            elif kind == "SYSTEM_TIME":
                self.marker_s = msg.time_boot_ms / 1000.0
            elif kind == "TIMESYNC":
                sent = self._timesync_sent.get(int(msg.ts1))
                if msg.tc1 != 0 and sent is not None:
                    self.timesync_answered += 1
                    self._rtt_s = max(0.0, t - sent)
                    # answers come in order: what was sent before this one is lost
                    for k in [k for k, v in self._timesync_sent.items() if v <= sent]:
                        del self._timesync_sent[k]
            elif kind == "COMMAND_ACK":
                ts = getattr(msg, "target_system", 0)
                tc = getattr(msg, "target_component", 0)
                ours = (ts, tc) in ((self.identity.sysid, self.identity.compid), (0, 0))
                if not ours or src != self.target:
                    self.foreign_acks_ignored += 1
                    return
                self._acks[msg.command] = msg
            elif kind == "PARAM_VALUE":
                self._params[_param_id(msg.param_id)] = (
                    float(msg.param_value),
                    int(msg.param_type),
                )
            elif kind == "STATUSTEXT":
                text = _text(msg)
                self.texts.append(text)
                log.info("autopilot says: %s", text)
            if src == self.target:
                self._last_msg_s = t
            self._latest[kind] = (msg, t)
            self.cond.notify_all()

    # ------------------------------------------------------------------ state
    def wait(self, pred: Callable[[], bool], timeout_s: float, what: str) -> None:
        deadline = self.clock.now_s() + timeout_s
        while True:
            with self.cond:
                if pred():
                    return
            if self.clock.now_s() >= deadline:
                raise BackendError(f"timed out after {timeout_s:.1f} s waiting for {what}")
            self.clock.sleep(0.02)

    def latest(self, kind: str, max_age_s: float = math.inf) -> Any:
        """The latest ``kind`` message from the autopilot, or None (also if older)."""
        with self.cond:
            got = self._latest.get(kind)
        if got is None or self.clock.now_s() - got[1] > max_age_s:
            return None
        return got[0]

    def heartbeat(self) -> tuple[Any, float] | None:
        """The latest trusted heartbeat and its clock time."""
        with self.cond:
            return self._hb

    def last_message_s(self) -> float | None:
        """Clock time of the latest valid message (any kind) from the locked autopilot."""
        with self.cond:
            return self._last_msg_s

    def rtt_s(self) -> float | None:
        """The TIMESYNC round trip on our clock: the latest answer's, or, once
        :data:`TIMESYNC_SILENT_RUN` requests in a row are unanswered, at least the age of
        the oldest of them; None before the first answer."""
        with self.cond:
            rtt = self._rtt_s
            pending = list(self._timesync_sent.values())
        if rtt is None or len(pending) < TIMESYNC_SILENT_RUN:
            return rtt
        return max(rtt, self.clock.now_s() - min(pending))

    def link_stats(self) -> dict[str, Any]:
        """Counters for the summary: what was received, ignored, lost and how late."""
        d: dict[str, Any] = {
            "rx": self.rx_count, "tx": self.tx_count, "rx_errors": self.rx_errors,
            "tx_errors": self.tx_errors, "foreign_frames_ignored": self.foreign_frames_ignored,
            "bad_telemetry_ignored": self.bad_telemetry_ignored,
            "unsigned_heartbeats_ignored": self.unsigned_heartbeats_ignored,
            "foreign_acks_ignored": self.foreign_acks_ignored,
            "timesync_sent": self.timesync_sent, "timesync_answered": self.timesync_answered,
            "rtt_ms": None if (rtt := self.rtt_s()) is None else round(rtt * 1000, 1),
            # the share of requests unanswered (the latest may still be on its way: at
            # most 1/sent too high, never negative as the old (sent - 1) made it)
            "timesync_loss": None if self.timesync_sent < 2 else round(
                min(1.0, max(0.0, 1.0 - self.timesync_answered / self.timesync_sent)), 3),
        }  # fmt: skip
        if self.udp is not None:
            d.update(self.udp.stats())
        return d

    def connected(self) -> bool:
        return self.connected_within(HEARTBEAT_LIVE_S)

    def connected_within(self, age_s: float) -> bool:
        """A trusted heartbeat in the last ``age_s`` clock seconds."""
        hb = self.heartbeat()
        return hb is not None and self.clock.now_s() - hb[1] <= age_s

    def last_texts(self, n: int = 3) -> list[str]:
        with self.cond:
            return list(self.texts)[-n:]

    # ------------------------------------------------------------------ commands
    def command_result(
        self, command: int, params: tuple[float, ...], timeout_s: float = 3.0
    ) -> int | None:
        """Send a COMMAND_LONG (three tries) and return its MAV_RESULT, None without an ACK."""
        p = (list(params) + [0.0] * 7)[:7]
        for confirmation in range(3):
            with self.cond:
                self._acks.pop(command, None)
            self.send(
                mavlink2.MAVLink_command_long_message(*self.target, command, confirmation, *p)
            )
            deadline = self.clock.now_s() + timeout_s / 3.0
            while self.clock.now_s() < deadline:
                with self.cond:
                    ack = self._acks.get(command)
                if ack is not None and ack.result == mavlink2.MAV_RESULT_IN_PROGRESS:
                    deadline = self.clock.now_s() + timeout_s
                    with self.cond:
                        self._acks.pop(command, None)
                elif ack is not None:
                    return int(ack.result)
                self.clock.sleep(0.01)
        return None

    def command(
        self, command: int, params: tuple[float, ...], timeout_s: float = 3.0, what: str = ""
    ) -> None:
        """Send a command and raise :class:`BackendError` unless it is ACCEPTED."""
        name = what or mavlink2.enums["MAV_CMD"][command].name
        result = self.command_result(command, params, timeout_s)
        if result is None:
            raise BackendError(f"{name}: no COMMAND_ACK from the autopilot after 3 tries")
        if result != mavlink2.MAV_RESULT_ACCEPTED:
            texts = self.last_texts(1)
            why = f" ({texts[0]})" if texts else ""
            raise BackendError(f"{name} refused by the autopilot: {result_name(result)}{why}")

    def request_interval(self, kind: str, rate_hz: float) -> int | None:
        """MAV_CMD_SET_MESSAGE_INTERVAL for ``kind`` (rate 0: stop); the MAV_RESULT."""
        msg_id = getattr(mavlink2, f"MAVLINK_MSG_ID_{kind}")
        interval_us = -1.0 if rate_hz <= 0 else 1e6 / rate_hz
        return self.command_result(
            mavlink2.MAV_CMD_SET_MESSAGE_INTERVAL, (msg_id, interval_us, 0.0)
        )

    # ------------------------------------------------------------------ parameters
    def _decode(self, raw: float, ptype: int) -> float:
        if ptype in _INT_TYPES and self.dialect is not None and self.dialect.int_bytewise:
            return float(struct.unpack("<i", struct.pack("<f", raw))[0])
        return raw

    def param_read(self, name: str, timeout_s: float = 3.0) -> tuple[float, int] | None:
        """(value, MAV_PARAM_TYPE) of ``name``, None if the autopilot has no such parameter."""
        with self.cond:
            self._params.pop(name, None)
        for _ in range(3):
            self.send(mavlink2.MAVLink_param_request_read_message(*self.target, name.encode(), -1))
            try:
                self.wait(lambda: name in self._params, timeout_s / 3.0, f"PARAM_VALUE {name}")
            except BackendError:
                continue
            with self.cond:
                raw, ptype = self._params[name]
            return self._decode(raw, ptype), ptype
        return None

    def param_set(self, name: str, value: float, ptype: int, timeout_s: float = 3.0) -> float:
        """Set ``name`` and return the value the autopilot confirms (PARAM_VALUE echo)."""
        if ptype in _INT_TYPES and self.dialect is not None and self.dialect.int_bytewise:
            raw = struct.unpack("<f", struct.pack("<i", round(value)))[0]
        else:
            raw = float(value)
        for _ in range(3):
            with self.cond:
                self._params.pop(name, None)
            self.send(mavlink2.MAVLink_param_set_message(*self.target, name.encode(), raw, ptype))
            try:
                self.wait(lambda: name in self._params, timeout_s / 3.0, f"PARAM_VALUE {name}")
            except BackendError:
                continue
            with self.cond:
                got_raw, got_type = self._params[name]
            got = self._decode(got_raw, got_type)
            if abs(got - value) > 1e-4 * max(1.0, abs(value)):
                raise BackendError(f"PARAM_SET {name} = {value:g}: the autopilot kept {got:g}")
            return got
        raise BackendError(f"PARAM_SET {name}: no PARAM_VALUE from the autopilot after 3 tries")


def _allow_unsigned(mav: Any, msg_id: int) -> bool:
    """With signing on, only unsigned heartbeats get through the parser (to be counted and
    ignored, so that a missing key on the autopilot is reported as such)."""
    return msg_id == mavlink2.MAVLINK_MSG_ID_HEARTBEAT


def _param_id(raw: Any) -> str:
    if isinstance(raw, bytes):
        raw = raw.decode("ascii", "replace")
    return str(raw).split("\x00", 1)[0]
