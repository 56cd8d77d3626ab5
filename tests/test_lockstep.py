"""The lockstep barrier (rhtl.lockstep): who must answer at which tick, timeouts, the ack."""

from __future__ import annotations

import threading
from types import SimpleNamespace
from typing import Any

import pytest

from rhtl.lockstep import LockstepAck, LockstepTimeout, StepBarrier, never_s
from rhtl.messages import ClockTick, MessageError


class FakeMonotonic:
    def __init__(self) -> None:
        self.t = 0.0

    def __call__(self) -> float:
        self.t += 0.05  # every look at the clock costs 50 ms of "wall time"
        return self.t


def test_ack_round_trip_and_hostile_bytes() -> None:
    a = LockstepAck(done_t_s=1.25, next_due_s=1.27)
    assert LockstepAck.from_bytes(a.to_bytes()) == a
    assert LockstepAck.from_bytes(LockstepAck(0.0, float("inf")).to_bytes()).next_due_s == never_s()
    raw = a.to_bytes()
    for bad in (raw[:-1], b"XXXX" + raw[4:], raw[:4] + b"\x09" + raw[5:], b""):
        with pytest.raises(MessageError):
            LockstepAck.from_bytes(bad)
    nan = LockstepAck(float("nan"), 1.0).to_bytes()
    with pytest.raises(MessageError):
        LockstepAck.from_bytes(nan)


def test_onboard_gate_waits_only_when_something_is_due() -> None:
    b = StepBarrier(("onboard",))
    assert b.missing(0.0, None) == ()  # not joined yet: not waited for
    b.onboard_ack(LockstepAck(done_t_s=0.0, next_due_s=0.02))
    assert b.missing(0.004, None) == ()  # nothing due before 0.02
    assert b.missing(0.02, None) == ("onboard",)  # the setpoint of 0.02 is due
    b.onboard_ack(LockstepAck(done_t_s=0.02, next_due_s=0.04))
    assert b.missing(0.02, None) == ()
    assert b.missing(0.04, None) == ("onboard",)
    # a stale (reordered) ack never moves the answer backwards
    b.onboard_ack(LockstepAck(done_t_s=0.0, next_due_s=0.02))
    assert b.missing(0.024, None) == ()


def test_arrival_pending_blocks_every_tick() -> None:
    b = StepBarrier(("onboard",))
    b.onboard_ack(LockstepAck(done_t_s=5.0, next_due_s=5.0))  # waiting for a decision
    assert b.missing(5.004, None) == ("onboard",)


def test_vision_gate_on_camera_ticks_only() -> None:
    b = StepBarrier(("onboard", "vision"))
    b.onboard_ack(LockstepAck(0.0, never_s()))
    assert b.missing(0.1, None) == ()
    assert b.missing(0.1, 3) == ("vision",)
    b.vision_observed(3)
    assert b.missing(0.1, 3) == ()
    assert b.missing(0.2, 4) == ("vision",)


def test_timeout_names_who_did_not_answer() -> None:
    b = StepBarrier(
        ("onboard", "vision"),
        timeout_wall_s=1.0,
        join_timeout_wall_s=1.0,
        monotonic=FakeMonotonic(),
    )
    b.onboard_ack(LockstepAck(0.0, 0.02))
    with pytest.raises(LockstepTimeout) as exc:
        b.wait(0.02, 7, threading.Event())
    assert exc.value.missing == ("onboard", "vision")
    assert "onboard, vision did not answer the tick at t=0.020 s" in str(exc.value)


def test_wait_returns_when_the_answer_arrives_and_republishes_meanwhile() -> None:
    b = StepBarrier(("onboard",), timeout_wall_s=5.0)
    b.onboard_ack(LockstepAck(0.0, 0.02))
    calls: list[int] = []

    def republish() -> None:
        calls.append(1)
        if len(calls) == 2:
            b.onboard_ack(LockstepAck(0.02, 0.04))

    b.wait(0.02, None, threading.Event(), republish=republish)
    assert len(calls) == 2 and b.waits == 1


def test_unknown_participant_refused() -> None:
    with pytest.raises(ValueError, match="camera"):
        StepBarrier(("camera",))


class _FakePub:
    def __init__(self) -> None:
        self.sent: list[LockstepAck] = []

    def put(self, data: bytes) -> None:
        self.sent.append(LockstepAck.from_bytes(data))

    def undeclare(self) -> None:
        pass


class _FakeSession:
    def __init__(self) -> None:
        self.pub = _FakePub()
        self.on_tick: Any = None

    def declare_publisher(self, key: str, **_kw: Any) -> _FakePub:
        return self.pub

    def declare_subscriber(self, key: str, cb: Any) -> Any:
        self.on_tick = cb
        return self.pub


class _Sample:
    def __init__(self, t_s: float) -> None:
        self.payload = SimpleNamespace(to_bytes=lambda: ClockTick(t_s=t_s, speed=0.0).to_bytes())


def test_responder_answers_only_after_the_due_setpoint_is_sent() -> None:
    from onboard.lockstep_responder import LockstepResponder

    s = _FakeSession()
    r = LockstepResponder(s)  # type: ignore[arg-type]
    s.on_tick(_Sample(0.004))
    assert s.pub.sent == [LockstepAck(0.004, never_s())]  # nothing scheduled yet
    fi = SimpleNamespace(setpoint_due_s=0.008, on_schedule=None)
    r.attach(fi)  # type: ignore[arg-type]
    assert s.pub.sent[-1] == LockstepAck(0.004, 0.008)
    s.on_tick(_Sample(0.008))  # the setpoint of 0.008 is due: no answer yet
    assert s.pub.sent[-1] == LockstepAck(0.004, 0.008)
    fi.setpoint_due_s = 0.028  # the loop sent it and scheduled the next
    fi.on_schedule()
    assert s.pub.sent[-1] == LockstepAck(0.008, 0.028)
    n = len(s.pub.sent)
    s.on_tick(_Sample(0.012))
    assert s.pub.sent[-1] == LockstepAck(0.012, 0.028) and len(s.pub.sent) == n + 1


def test_run_refuses_lockstep_where_it_cannot_hold() -> None:
    from ground_station.run_args import UsageError, parse_args

    with pytest.raises(UsageError, match="--lockstep needs the stack's own vision"):
        parse_args(["missions/paper.toml", "--lockstep", "--no-vision-process"])
    with pytest.raises(UsageError, match="--lockstep is for the bundled SITL"):
        parse_args(["missions/paper.toml", "--lockstep", "--autopilot", "udpin://0.0.0.0:14540",
                    "--mocap", "zenoh"])  # fmt: skip
