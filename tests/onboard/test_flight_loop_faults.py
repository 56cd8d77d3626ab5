"""The flight loop that cannot die (issue 13 item 1), against an in-process autopilot fake
on the wall clock: a step that raises, a loop that stops ticking, a disarm in flight, link
health from any message, latency, implausible poses. Each test fails on the code before
issue 13 (the loop thread died silently, heartbeats alone counted, disarms were "landed")."""

from __future__ import annotations

import dataclasses
import math
import threading
import time
from typing import Any

import pytest

from onboard.backend import Telemetry
from onboard.flight_interface import FlightAborted, FlightInterface, LatencyLimits
from onboard.safety import State
from rhtl.clock import WallClock
from rhtl.grid import Grid
from rhtl.messages import MocapPose

GRID = Grid(size=(4, 4), cell_m=1.0, origin_enu_m=(0.0, 0.0))
START = (1, 1)
CENTRE = (1.5, 1.5, 1.0)


class FakeAutopilot:
    """Just enough of :class:`onboard.backend.FlightBackend`: arms, flies, lands at once."""

    def __init__(self, clock: WallClock) -> None:
        self.clock = clock
        self.armed = False
        self.mode = "HOLD"
        self.heartbeat_s: float | None = None
        self.message_s: float | None = None
        self.heartbeats = True
        self.messages = True
        self.rtt_s: float | None = None
        self.raise_on_setpoint: int | None = None  # raise on the n-th setpoint
        self.raise_kind: type[Exception] = RuntimeError
        self.block_on_setpoint: int | None = None  # block for ever on the n-th setpoint
        self.setpoints = 0
        self.landed_calls = 0
        self.pos_ned_m: tuple[float, float, float] | None = None

    def connect(self, timeout_s: float = 10.0) -> None: ...
    def wait_ready(self, health: Any = None, timeout_s: float = 20.0) -> Telemetry:
        return self.telemetry()

    def arm(self, timeout_s: float = 5.0) -> None:
        self.armed = True

    def take_off(self, altitude_m: float, timeout_s: float = 20.0) -> None: ...
    def start_offboard(self, timeout_s: float = 5.0) -> None:
        self.mode = "OFFBOARD"

    def set_mode(self, mode: str, timeout_s: float = 5.0) -> None:
        self.mode = mode

    def set_velocity(self, vel_ned_mps: Any, yaw_ned_rad: float) -> None:
        self.setpoints += 1
        if self.raise_on_setpoint is not None and self.setpoints == self.raise_on_setpoint:
            raise self.raise_kind("Set changed size during iteration")
        if self.block_on_setpoint is not None and self.setpoints == self.block_on_setpoint:
            threading.Event().wait(3.0)

    def land(self, timeout_s: float = 30.0) -> None:
        self.landed_calls += 1
        self.mode = "LAND"

    def disarm(self, timeout_s: float = 5.0) -> None:
        self.armed = False

    def telemetry(self) -> Telemetry:
        now = self.clock.now_s()
        if self.heartbeats:
            self.heartbeat_s = now
        if self.messages:
            self.message_s = now
        return Telemetry(
            t_s=now, connected=True, autopilot="px4", armed=self.armed, mode=self.mode,
            offboard=self.mode == "OFFBOARD", pos_ned_m=self.pos_ned_m,
            last_heartbeat_s=self.heartbeat_s, last_message_s=self.message_s, rtt_s=self.rtt_s,
        )  # fmt: skip

    def send_vision_pose(self, pose: Any) -> None: ...
    def close(self) -> None: ...


class Poses:
    """The vehicle at the centre of the start cell, one pose per call at clock time."""

    def __init__(self, clock: WallClock) -> None:
        self.clock = clock
        self.seq = 0
        self.offset = (0.0, 0.0)
        self.seq_jump = 0

    def latest(self) -> MocapPose:
        self.seq += 1
        x, y, z = CENTRE
        return MocapPose(
            self.clock.now_s(),
            (x + self.offset[0], y + self.offset[1], z),
            (1.0, 0.0, 0.0, 0.0),
            self.seq + self.seq_jump,
        )


def _fly(**kw: Any) -> tuple[FlightInterface, FakeAutopilot, Poses]:
    clock = WallClock()
    ap = FakeAutopilot(clock)
    poses = Poses(clock)
    fi = FlightInterface(ap, GRID, 1.0, clock, poses, forward_mocap=False, move_timeout_s=5.0, **kw)
    fi.take_off()
    return fi, ap, poses


def _kinds(fi: FlightInterface) -> list[str]:
    return [str(f["kind"]) for f in fi.stats.failsafes]


def test_an_exception_in_a_setpoint_step_holds_then_lands() -> None:
    fi, ap, _ = _fly()
    ap.raise_on_setpoint = ap.setpoints + 10
    with pytest.raises(FlightAborted, match="Set changed size"):
        fi.hold(3.0)
    fi.land()
    assert "loop_died" in _kinds(fi)
    assert ap.landed_calls == 1 and fi.state == State.DISARMED
    assert ap.setpoints > ap.raise_on_setpoint  # the zero-velocity hold after the error


def test_a_failed_autopilot_link_is_an_emergency_with_its_failsafe_entry() -> None:
    """An outside review: a BackendError in the loop ended the flight without a failsafe
    entry, so the run said 'aborted' instead of naming the link."""
    from onboard.backend import BackendError

    fi, ap, _ = _fly()
    ap.raise_kind = BackendError
    ap.raise_on_setpoint = ap.setpoints + 10
    with pytest.raises(FlightAborted, match="autopilot link failed"):
        fi.hold(3.0)
    assert "link_failed" in _kinds(fi) and fi.state == State.EMERGENCY
    assert ap.landed_calls == 0  # nothing sent arrives: the autopilot's own failsafe lands


def test_the_watchdog_lands_a_loop_that_stops_ticking() -> None:
    fi, ap, _ = _fly(watchdog_s=0.3)
    ap.block_on_setpoint = ap.setpoints + 5
    t0 = time.monotonic()
    with pytest.raises(FlightAborted, match="no setpoint for"):
        fi.hold(5.0)
    assert time.monotonic() - t0 < 2.0
    fi.land()  # joins the landing the watchdog started
    assert "loop_stalled" in _kinds(fi) and ap.landed_calls == 1


def test_link_health_counts_any_message_not_only_heartbeats() -> None:
    fi, ap, _ = _fly()
    ap.heartbeats = False  # heartbeats lost, telemetry still arriving
    fi.hold(2.5)  # beyond link_lost_s (1.5 s) of heartbeat silence
    assert "link_lost" not in _kinds(fi)
    ap.messages = False
    with pytest.raises(FlightAborted, match="link to the autopilot lost"):
        fi.hold(3.0)
    fi.land()


def test_a_disarm_in_flight_is_not_a_landing() -> None:
    fi, ap, _ = _fly()
    ap.pos_ned_m = (1.5, 1.5, -1.0)
    ap.armed = False  # e.g. a forged or mistaken force-disarm: the vehicle falls
    with pytest.raises(FlightAborted, match="disarmed in flight"):
        fi.hold(2.0)
    fi.land()
    assert _kinds(fi)[-1] == "disarmed_in_flight"
    assert ap.landed_calls == 0  # nothing to land
    reasons = [t["reason"] for t in fi.stats.transitions]
    assert any("fell" in r for r in reasons) and not any(r == "on the ground" for r in reasons)


def test_latency_slows_the_vehicle_then_holds_then_lands() -> None:
    fi, ap, _ = _fly(latency=LatencyLimits(land_after_s=0.5))
    ap.rtt_s = 0.4  # 200 ms one way: slow down to half speed
    fi.hold(0.3)
    assert fi.speed_scale == pytest.approx(0.5)
    assert "latency" in _kinds(fi)
    ap.rtt_s = 2.0  # 1 s one way: hold, then land
    with pytest.raises(FlightAborted, match="latency too high"):
        fi.hold(3.0)
    assert _kinds(fi)[-2:] == ["latency_hold", "latency_land"]


@pytest.mark.parametrize(
    ("fault", "kind"),
    [("teleport", "too_fast"), ("interleave", "seq_backwards"), ("estimate", "estimate_disagrees")],
)
def test_implausible_poses_are_a_mocap_fault(fault: str, kind: str) -> None:
    fi, ap, poses = _fly()
    ap.pos_ned_m = (CENTRE[1], CENTRE[0], -CENTRE[2])  # the autopilot agrees with mocap
    fi.hold(0.5)
    if fault == "teleport":
        poses.offset = (0.6, 0.0)  # forged +0.6 m in one sample
    elif fault == "interleave":
        poses.seq_jump = -1000  # a second publisher's counter
    else:
        ap.pos_ned_m = (CENTRE[1], CENTRE[0] - 0.6, -CENTRE[2])  # the estimate moved, not mocap
    with pytest.raises(FlightAborted, match="motion capture fault"):
        fi.hold(3.0)
    fs = [f for f in fi.stats.failsafes if f["kind"] == "mocap_fault"]
    assert fs and str(fs[0]["detail"]).startswith(kind)
    assert ap.landed_calls == 1
    assert math.isfinite(float(str(fs[0]["t_s"])))


def test_no_fault_on_a_quiet_flight() -> None:
    fi, ap, _ = _fly()
    ap.pos_ned_m = (CENTRE[1], CENTRE[0], -CENTRE[2])
    ap.rtt_s = 0.02
    fi.hold(1.5)
    fi.land()
    assert _kinds(fi) == [] and fi.state == State.DISARMED
    assert dataclasses.asdict(fi.latency_limits)["slow_above_s"] == 0.1


class _RecordingAutopilot(FakeAutopilot):
    def __init__(self, clock: WallClock) -> None:
        super().__init__(clock)
        self.sent: list[tuple[float, float, float]] = []

    def set_velocity(self, vel_ned_mps: Any, yaw_ned_rad: float) -> None:
        super().set_velocity(vel_ned_mps, yaw_ned_rad)
        self.sent.append(tuple(vel_ned_mps))


@pytest.mark.parametrize("command_first", [True, False])
def test_lockstep_a_tick_with_a_decision_sends_the_slot_then_the_move(command_first: bool) -> None:
    """``--lockstep``: the setpoint loop's setpoint owed at a tick and a move taken at that
    tick come from two threads; whichever runs first, the tick carries the hold (the move
    before) and then the new move's first setpoint. Before, the order followed the race
    (2 of 6 paper runs differed from the rest at one decision)."""
    clock = WallClock()
    ap = _RecordingAutopilot(clock)
    fi = FlightInterface(
        ap, GRID, 1.0, clock, Poses(clock), forward_mocap=False, move_timeout_s=5.0
    )
    fi.take_off()
    fi.hold(0.1)
    loop = fi._loop_thread
    assert loop is not None
    fi._stop_loop.set()  # the test is the loop from here: it decides who goes first
    loop.join(2.0)
    fi._stop_loop.clear()
    fi.lockstep = True
    fi.setpoint_due_s = clock.now_s() - 0.001  # the slot of this tick is due, not sent
    n = len(ap.sent)
    if command_first:
        fi.start_move((2, 1))
        assert len(ap.sent) == n  # left to the loop: the slot goes out first
        with fi._step_lock:
            assert fi._slot_step()
    else:
        with fi._step_lock:
            assert fi._slot_step()
        fi.start_move((2, 1))
    (hold_n, hold_e, _), (move_n, move_e, _) = ap.sent[n:]
    assert math.hypot(hold_n, hold_e) < 0.05  # at the centre of (1, 1): holding
    assert move_e > 0.2 and abs(move_n) < 0.05  # towards (2, 1), east
    fi._stop_loop.set()
    fi.land()
