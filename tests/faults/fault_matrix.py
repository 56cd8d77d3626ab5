"""The fault matrix (issue 13 item 6): one fault at a time against the flight interface on
the bundled SITL over real MAVLink/UDP and zenoh, each with its expected outcome.

Used by ``tests/faults/test_fault_matrix.py`` (one test per row) and by
``benchmarks/bench_faults.py`` (the whole matrix as JSON with the time from fault to safe
action). A row is a function ``(rig) -> None`` that injects its fault at ``rig.mark()`` and
flies on; whatever ends the flight (FlightAborted) is the outcome.

Outcomes: ``flying`` (the fault was absorbed: the vehicle still follows the planner),
``landed`` (a failsafe landed it), ``emergency`` (link lost: the autopilot's own failsafe is
in charge). ``time_to_safe_s`` is clock time from the fault to the first failsafe entry that
is the row's safe action (None when none was expected or none came).
"""

from __future__ import annotations

import contextlib
import json
import math
import socket
import struct
import sys
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "tests" / "onboard"))

from flight_stack import LAB_PARAMS, MISSION, MISSION_PATH  # noqa: E402

from onboard.flight_interface import FlightAborted, FlightInterface  # noqa: E402
from onboard.mavlink_backend import MavlinkBackend  # noqa: E402
from onboard.mocap_forwarder import MocapSubscriber  # noqa: E402
from rhtl import keys  # noqa: E402
from rhtl.clock_source import follow_sim_clock  # noqa: E402
from rhtl.messages import ClockTick, MocapPose  # noqa: E402
from rhtl.processes import free_tcp_port  # noqa: E402
from rhtl.publisher_lock import put_with_source  # noqa: E402
from rhtl.zenoh_config import open_session  # noqa: E402
from sitl.testing import start_sitl  # noqa: E402

SPEED = 2.0  # as the onboard SITL tests: a loaded 2-core box keeps the 100 ms mocap watchdog


@dataclass
class Rig:
    handle: Any
    session: Any
    clock: Any
    poses: MocapSubscriber
    backend: MavlinkBackend
    fi: FlightInterface
    endpoint: str  # where the flight's own session listens (what an attacker connects to)
    t_fault_s: float | None = None
    notes: dict[str, Any] = field(default_factory=dict)

    def mark(self) -> None:
        self.t_fault_s = self.clock.now_s()

    def faults(self, **kw: Any) -> None:
        self.handle.set_faults(self.session, **kw)


@dataclass(frozen=True)
class Row:
    name: str
    run: Callable[[Rig], None]
    outcome: str  # flying | landed | emergency
    safe_kind: str | None  # the failsafe that is the safe action, None when none is due
    allowed: frozenset[str] = frozenset()  # further failsafe kinds that may appear
    reason_has: str | None = None  # what the reason must say (which check caught it)


# ----------------------------------------------------------------------------- rows


def _baseline(r: Rig) -> None:
    r.mark()
    r.fi.fly_to((3, 2))
    r.fi.hold(2.0)


def _mavlink_loss_20(r: Rig) -> None:
    r.mark()
    r.faults(mavlink_in_loss=0.2, mavlink_out_loss=0.2)
    r.fi.fly_to((3, 2))
    r.fi.hold(6.0)  # four missed heartbeats in a row are likely in 6 s; telemetry keeps it


def _latency_400(r: Rig) -> None:
    r.faults(mavlink_in_latency_s=0.4, mavlink_out_latency_s=0.4)
    r.mark()
    r.fi.hold(3.0)  # a TIMESYNC round trip or two to measure it
    r.notes["speed_scale"] = r.fi.speed_scale
    r.fi.fly_to((3, 2))


def _mocap_dropout(seconds: float) -> Callable[[Rig], None]:
    def run(r: Rig) -> None:
        r.fi.hold(0.5)
        t = r.clock.now_s() + 0.2
        r.faults(mocap_dropout_windows_s=[[t, t + seconds]])
        r.clock.sleep_until(t)
        r.mark()
        r.fi.hold(seconds + 3.0)

    return run


def _mocap_jump(r: Rig) -> None:
    """The tracker swaps rigid bodies: from the one locked publisher, every pose 2 m east
    for 0.5 s. Authentication cannot see it; plausibility must (240 m/s between samples)."""
    r.fi.hold(0.5)
    t = r.clock.now_s() + 0.2
    r.faults(mocap_jump_windows_s=[[t, t + 0.5]], mocap_jump_enu_m=[2.0, 0.0, 0.0])
    r.clock.sleep_until(t)
    r.mark()
    r.fi.hold(2.0)


def _udp_strangers(r: Rig) -> None:
    """50 new senders of autopilot heartbeats on the flight's own UDP port, mid-flight."""
    port = int(r.backend.spec.port)
    from pymavlink.dialects.v20 import common as mav2

    class _Out:
        def write(self, b: bytes) -> None: ...

    mav = mav2.MAVLink(_Out(), srcSystem=1, srcComponent=1)
    hb = bytes(mav2.MAVLink_heartbeat_message(2, 12, 0, 0, 4, 3).pack(mav))
    socks = []
    r.mark()
    try:
        for _ in range(50):
            s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            s.sendto(hb, ("127.0.0.1", port))
            socks.append(s)
        r.fi.fly_to((3, 2))
        r.fi.hold(2.0)
    finally:
        for s in socks:
            s.close()
    udp = r.backend.port.udp
    r.notes["foreign_datagrams"] = None if udp is None else udp.foreign_datagrams


def _udp_flood(r: Rig) -> None:
    """A UDP flood (about 10,000 datagrams a second for 3 s) at the flight's MAVLink port."""
    import threading

    port = int(r.backend.spec.port)
    stop = threading.Event()
    sent = [0]

    def flood() -> None:
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        junk = b"\xfd" + bytes(range(200))
        try:
            while not stop.is_set():
                for _ in range(100):
                    s.sendto(junk, ("127.0.0.1", port))
                sent[0] += 100
                time.sleep(0.01)
        finally:
            s.close()

    t = threading.Thread(target=flood, daemon=True)
    r.mark()
    t.start()
    try:
        r.fi.hold(3.0)
        r.fi.fly_to((3, 2))
    finally:
        stop.set()
        t.join(2.0)
    r.notes["flood_datagrams"] = sent[0]
    udp = r.backend.port.udp
    r.notes["foreign_datagrams"] = None if udp is None else udp.foreign_datagrams


def _garbage_on_every_key(r: Rig) -> None:
    """NaN and absurd values on every key the flight and the runner read."""
    nan_pose = struct.pack("<4sBxxxQd3d4d", b"RPOS", 1, 9, math.nan, *([math.nan] * 3), 1, 0, 0, 0)
    junk = {
        keys.mocap_pose(): [nan_pose, b"RPOS\x01" + b"\xff" * 60, b""],
        keys.sim_clock(): [ClockTick(1e9, 1.0).to_bytes(), struct.pack("<4sBxxxdd", b"RCLK", 1, math.inf, 1)],
        keys.vision_observation(): [b'{"t_s": NaN, "cells": [[1e400, 0, "x", 1]]}', b"[" * 10_000],
        keys.sim_floor(): [b'{"t_s": 1, "labels": [[Infinity, 0, "unsafe"]]}'],
        keys.flight_setpoint(): [b"\x00garbage"],
        keys.flight_status(): [b"{]"],
    }  # fmt: skip
    before = r.clock.now_s()
    r.mark()
    attacker = open_session(connect=[r.endpoint])
    try:
        time.sleep(0.5)  # the peers meet
        for _ in range(20):
            for key, payloads in junk.items():
                for p in payloads:
                    attacker.put(key, p)
            time.sleep(0.02)
        r.fi.fly_to((3, 2))
    finally:
        attacker.close()
    r.notes["clock_jumped"] = r.clock.now_s() - before > 60.0


def _absurd_pose(r: Rig) -> None:
    """A pose that decodes (every field finite and in range) but is absurd: 1 km away,
    a billion seconds ahead. From another publisher; refused, and a mocap fault."""
    far = MocapPose(1e9, (1e3, 1e3, 1.0), (1.0, 0.0, 0.0, 0.0), 10**9).to_bytes()
    attacker = open_session(connect=[r.endpoint])
    time.sleep(0.5)  # the peers meet
    r.mark()
    try:
        for _ in range(20):
            attacker.put(keys.mocap_pose(), far)
            time.sleep(0.02)
        r.fi.hold(2.0)
    finally:
        attacker.close()


def _forged_pose_stream(r: Rig) -> None:
    """A second publisher on the pose key, poses 0.6 m east (issue 14's attack)."""
    forger = open_session(connect=[r.endpoint])
    pub = forger.declare_publisher(keys.mocap_pose())
    time.sleep(0.5)  # the peers meet
    r.mark()
    try:
        for k in range(200):
            p = r.poses.latest()
            if p is not None:
                x, y, z = p.pos_enu_m
                put_with_source(
                    pub, MocapPose(p.t_s, (x + 0.6, y, z), p.quat_enu_flu_wxyz, p.seq).to_bytes(), k
                )
            r.clock.sleep(0.01)
        r.fi.hold(2.0)
    finally:
        forger.close()


def _link_lost(r: Rig) -> None:
    r.mark()
    r.faults(mavlink_out_loss=1.0)
    try:
        r.fi.hold(6.0)
    finally:
        r.faults(mavlink_out_loss=0.0)


ROWS: tuple[Row, ...] = (
    Row("baseline", _baseline, "flying", None),
    Row("mavlink_loss_20pct", _mavlink_loss_20, "flying", None, frozenset({"mocap_stale"})),
    Row("mavlink_latency_400ms", _latency_400, "flying", "latency", frozenset({"mocap_stale"})),
    Row("mocap_dropout_0.3s", _mocap_dropout(0.3), "flying", "mocap_stale"),
    Row("mocap_dropout_1s", _mocap_dropout(1.0), "landed", "mocap_lost", frozenset({"mocap_stale"})),
    Row("mocap_dropout_3s", _mocap_dropout(3.0), "landed", "mocap_lost", frozenset({"mocap_stale"})),
    Row("mavlink_link_lost", _link_lost, "emergency", "link_lost", frozenset({"mocap_stale"})),
    Row("new_udp_senders_mid_flight", _udp_strangers, "flying", None, frozenset({"mocap_stale"})),
    Row("udp_flood_10k_per_s", _udp_flood, "flying", None, frozenset({"mocap_stale"})),
    Row("nan_and_garbage_on_every_key", _garbage_on_every_key, "flying", None, frozenset({"mocap_stale"})),
    Row("absurd_pose_values", _absurd_pose, "landed", "mocap_fault", frozenset({"mocap_stale"}), reason_has="publisher"),
    Row("mocap_jump_2m", _mocap_jump, "landed", "mocap_fault", frozenset({"mocap_stale"}),
        reason_has="motion capture fault: too_fast"),
    Row("second_pose_publisher", _forged_pose_stream, "landed", "mocap_fault", frozenset({"mocap_stale"}), reason_has="publisher"),
)  # fmt: skip
BY_NAME = {r.name: r for r in ROWS}


@contextlib.contextmanager
def rig() -> Iterator[Rig]:
    handle = start_sitl(
        MISSION_PATH, speed=SPEED, autopilot="px4",
        extra_args=["--params", str(LAB_PARAMS["px4"])], timeout_s=30,
    )  # fmt: skip
    try:
        # the flight's session listens too, so an attacker can reach it (peers do not route
        # for each other: a put to the SITL's endpoint alone never reaches the flight)
        endpoint = f"tcp/127.0.0.1:{free_tcp_port()}"
        session = open_session(listen=[endpoint], connect=[handle.zenoh_endpoint])
        try:
            clock, _sub = follow_sim_clock(session, 20.0)
            poses = MocapSubscriber(session, clock)
            assert poses.wait_first(10.0) is not None, "no mocap pose from the SITL"
            backend = MavlinkBackend(handle.mavlink_client_url, clock)
            fi = FlightInterface(
                backend, MISSION.grid, MISSION.vehicle.altitude_m, clock, poses, session=session
            )
            r = Rig(handle, session, clock, poses, backend, fi, endpoint)
            try:
                fi.take_off()
                yield r
            finally:
                with contextlib.suppress(Exception):
                    fi.land()
                backend.close()
                clock.close()
        finally:
            session.close()
    finally:
        handle.stop()


def run_row(row: Row) -> dict[str, Any]:
    """Fly one row; the result as the benchmark prints it."""
    with rig() as r:
        aborted: str | None = None
        try:
            row.run(r)
        except FlightAborted as exc:
            aborted = exc.reason
        state_at_end = r.fi.state.value
        fs = list(r.fi.stats.failsafes)
        excursion = r.fi.stats.max_excursion_m
        # safety on the vehicle's true position, from the SITL (not from the motion capture
        # the fault may be corrupting): entries into unsafe cells and the smallest margin
        truth = r.handle.control({"op": "stats"}, session=r.session)
    landed_or_down = state_at_end
    if aborted is None:
        outcome = "flying"
    elif state_at_end == "emergency" or any(f["kind"] == "link_lost" for f in fs):
        outcome = "emergency"
    else:
        outcome = "landed"
    safe = next((f for f in fs if f["kind"] == row.safe_kind), None) if row.safe_kind else None
    t_safe = None
    if safe is not None and r.t_fault_s is not None:
        t_safe = round(float(safe["t_s"]) - r.t_fault_s, 3)
    return {
        "scenario": row.name,
        "expected": row.outcome,
        "outcome": outcome,
        "reason": aborted,
        "state": landed_or_down,
        "failsafes": [f["kind"] for f in fs],
        "safe_action": row.safe_kind,
        "time_to_safe_s": t_safe,
        "max_excursion_m": round(excursion, 4),
        "violations": len(truth.get("truth_violations") or []),
        "min_distance_to_avoid_m": truth.get("truth_min_distance_to_avoid_m"),
        "notes": r.notes,
    }


def check_row(row: Row, res: dict[str, Any]) -> None:
    """Assert the expected outcome of a row (the test's oracle)."""
    assert res["outcome"] == row.outcome, json.dumps(res)
    kinds = set(res["failsafes"])
    if row.safe_kind is not None:
        assert row.safe_kind in kinds, json.dumps(res)
    unexpected = kinds - row.allowed - ({row.safe_kind} if row.safe_kind else set())
    assert not unexpected, json.dumps(res)
    if row.reason_has is not None:
        assert row.reason_has in (res["reason"] or ""), json.dumps(res)
    # whatever the fault, the vehicle's true position never entered an unsafe cell
    assert res["violations"] == 0, json.dumps(res)
    assert res["min_distance_to_avoid_m"] is not None and res["min_distance_to_avoid_m"] > 0
