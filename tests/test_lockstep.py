"""The lockstep barrier (rhtl.lockstep): who must answer at which tick, timeouts, the ack."""

from __future__ import annotations

import threading
from types import SimpleNamespace
from typing import Any

import pytest

from rhtl.lockstep import (
    PLANNER_DONE_SEQ,
    LockstepAck,
    LockstepTimeout,
    PlannerAck,
    StepBarrier,
    StepTick,
    never_s,
)
from rhtl.messages import MessageError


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
    assert LockstepAck.from_bytes(LockstepAck(1.0, 1.02, 7).to_bytes()).awaiting_seq == 7
    with pytest.raises(MessageError, match="awaiting_seq = -2"):
        LockstepAck.from_bytes(LockstepAck(1.0, 1.02, -2).to_bytes())


def test_planner_ack_round_trip_and_hostile_bytes() -> None:
    a = PlannerAck(frame_seq=-1, command_seq=0)
    assert PlannerAck.from_bytes(a.to_bytes()) == a
    raw = PlannerAck(12, PLANNER_DONE_SEQ).to_bytes()
    assert PlannerAck.from_bytes(raw).command_seq == PLANNER_DONE_SEQ
    for bad in (raw[:-1], b"RLCK" + raw[4:], raw[:4] + b"\x02" + raw[5:], b""):
        with pytest.raises(MessageError):
            PlannerAck.from_bytes(bad)
    for frame, cmd in ((-2, 0), (0, -1), (0, 2**63 - 1)):
        with pytest.raises(MessageError):
            PlannerAck.from_bytes(PlannerAck(frame, cmd).to_bytes())


def test_planner_gate_while_the_vehicle_waits_for_a_decision() -> None:
    """The SITL waits for the planner on frames only while the onboard ack says a move has
    arrived and no newer command was taken; a taken command or a finished planner ends it,
    and a command the onboard ack does not show yet makes it wait for onboard."""
    b = StepBarrier(("onboard", "vision", "planner"))
    b.published(1e6, 10**6)  # the SITL published far ahead: only the gates are tested
    b.onboard_ack(LockstepAck(1.0, 1.02, awaiting_seq=-1))  # a move under way
    b.vision_observed(30)
    assert b.missing(1.004, 30) == ()  # not joined: never waited for
    b.planner_answered(PlannerAck(-1, 1))
    assert b.missing(1.004, 30) == ()  # joined, but nothing awaits a decision
    b.onboard_ack(LockstepAck(1.02, 1.04, awaiting_seq=1))  # command 1 has arrived
    assert b.missing(1.024, None) == ()  # no frame at this tick: nothing to decide on
    assert b.missing(1.024, 30) == ("planner",)
    b.planner_answered(PlannerAck(30, 1))  # frame 30 handled (not fit, or a hover)
    assert b.missing(1.024, 30) == ()
    b.vision_observed(31)
    assert b.missing(1.036, 31) == ("planner",)
    b.planner_answered(PlannerAck(29, 2))  # decided: command 2 taken (frame bookkeeping late)
    assert b.missing(1.036, 31) == ("onboard",)  # ... but the onboard ack still awaits 1
    b.onboard_ack(LockstepAck(1.02, 1.04, awaiting_seq=-1))  # the fresh answer, same tick
    assert b.missing(1.036, 31) == ()
    b.planner_answered(PlannerAck(0, 0))  # a reordered old answer moves nothing back
    assert b.missing(1.036, 31) == ()
    b.onboard_ack(LockstepAck(1.1, 1.12, awaiting_seq=2))
    b.vision_observed(40)
    assert b.missing(1.1, 40) == ("planner",)
    b.planner_answered(PlannerAck(31, PLANNER_DONE_SEQ))  # the planner finished: landing
    assert b.missing(1.1, 40) == ("onboard",)  # until the onboard ack says it lands
    b.onboard_ack(LockstepAck(1.1, 1.1, awaiting_seq=-1))
    assert b.missing(1.1, 40) == ()


def test_joins_hold_the_world_before_the_first_answers() -> None:
    """rhtl run: no step before the flight interface has answered; before the take-off
    (awaiting 0) every tick waits for a planner command, frame or not."""
    b = StepBarrier(("onboard", "planner"), join=("onboard", "planner"))
    b.published(1e6, 10**6)  # the SITL published far ahead: only the gates are tested
    assert b.missing(0.004, None) == ("onboard",)
    b.onboard_ack(LockstepAck(0.004, 0.004, awaiting_seq=-1))  # starting up
    assert b.missing(0.004, None) == ()
    assert b.missing(0.008, None) == ("onboard",)  # answered every tick
    b.onboard_ack(LockstepAck(2.0, 2.0, awaiting_seq=0))  # ready: waits for the take-off
    assert b.missing(2.0, None) == ("planner",)  # not joined yet, but expected
    b.planner_answered(PlannerAck(-1, 0))
    assert b.missing(2.0, None) == ("planner",)
    b.planner_answered(PlannerAck(-1, 1))  # take-off acknowledged by the onboard process
    assert b.missing(2.0, None) == ("onboard",)
    b.onboard_ack(LockstepAck(2.0, 2.0, awaiting_seq=-1))
    assert b.missing(2.0, None) == ()
    assert b.missing(2.004, None) == ("onboard",)


def test_onboard_gate_waits_only_when_something_is_due() -> None:
    b = StepBarrier(("onboard",))
    b.published(1e6, 10**6)  # the SITL published far ahead: only the gates are tested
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
    b.published(1e6, 10**6)  # the SITL published far ahead: only the gates are tested
    b.onboard_ack(LockstepAck(done_t_s=5.0, next_due_s=5.0))  # waiting for a decision
    assert b.missing(5.004, None) == ("onboard",)


def test_vision_gate_on_camera_ticks_only() -> None:
    b = StepBarrier(("onboard", "vision"))
    b.published(1e6, 10**6)  # the SITL published far ahead: only the gates are tested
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
    b.published(1e6, 10**6)  # the SITL published far ahead: only the gates are tested
    b.onboard_ack(LockstepAck(0.0, 0.02))
    with pytest.raises(LockstepTimeout) as exc:
        b.wait(0.02, 7, threading.Event())
    assert exc.value.missing == ("onboard", "vision")
    assert "onboard, vision did not answer the tick at t=0.020 s" in str(exc.value)


def test_wait_returns_when_the_answer_arrives_and_republishes_meanwhile() -> None:
    b = StepBarrier(("onboard",), timeout_wall_s=5.0)
    b.published(1e6, 10**6)  # the SITL published far ahead: only the gates are tested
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
        self.payload = SimpleNamespace(to_bytes=lambda: StepTick(t_s, -1, -1).to_bytes())


def test_responder_answers_only_after_the_due_setpoint_is_sent() -> None:
    from onboard.lockstep_responder import LockstepResponder

    s = _FakeSession()
    r = LockstepResponder(s)  # type: ignore[arg-type]
    s.on_tick(_Sample(0.004))
    assert s.pub.sent == [LockstepAck(0.004, 0.004)]  # every tick answered: nothing owed
    fi = SimpleNamespace(setpoint_due_s=0.008, on_schedule=None, awaiting_seq=-1, lockstep=False)
    awaiting = [-1]
    resent: list[float] = []
    r.attach(fi, lambda: awaiting[0], on_resent=lambda: resent.append(r.sim_clock.now_s()))  # type: ignore[arg-type]
    assert fi.lockstep is True  # attached: setpoints on the period grid
    s.on_tick(_Sample(0.008))  # the setpoint of 0.008 is due: no answer yet
    assert s.pub.sent[-1] == LockstepAck(0.004, 0.004)
    fi.setpoint_due_s = 0.028  # the loop sent it and scheduled the next
    fi.on_schedule()
    assert s.pub.sent[-1] == LockstepAck(0.008, 0.008)
    s.on_tick(_Sample(0.012))
    assert s.pub.sent[-1] == LockstepAck(0.012, 0.012)
    awaiting[0] = 3  # the move of command 3 arrived at the setpoint of 0.028
    fi.setpoint_due_s = 0.048
    s.on_tick(_Sample(0.028))
    assert s.pub.sent[-1] == LockstepAck(0.028, 0.028, awaiting_seq=3)
    n = len(s.pub.sent)
    assert resent == []  # new ticks are not "sent again"
    s.on_tick(_Sample(0.028))  # the SITL re-sent its tick: the answer goes out again
    assert len(s.pub.sent) == n + 1
    # ... and the server republishes its state: the world has stopped, and with it the
    # clock that paces the state, so a planner that subscribed late still hears it (seen
    # in CI: the SITL held at t=1.008 s for the planner, the planner waited 60 s for a state)
    assert resent == [0.028]


def test_responder_holds_the_tick_while_the_actor_is_awake() -> None:
    """A start-up or take-off script: the tick is answered only while its thread sleeps on
    the actor clock, and the thread, woken, waits for the autopilot's marker of the tick."""
    from onboard.lockstep_responder import ActorClock, LockstepResponder
    from rhtl.clock import ManualClock

    s = _FakeSession()
    r = LockstepResponder(s)  # type: ignore[arg-type]
    inner = ManualClock()
    clock = ActorClock(inner, r)  # type: ignore[arg-type]
    r.actor_pending()  # a command taken: its script has not started yet
    s.on_tick(_Sample(0.004))
    assert s.pub.sent == []
    parked = threading.Event()
    woke = threading.Event()
    marker = [0.0]
    r.marker_s = lambda: marker[0]

    def script() -> None:
        parked.set()
        clock.sleep(0.016)  # parks until 0.016
        woke.set()

    t = threading.Thread(target=lambda: (r.actor_claim(), script()))
    t.start()
    assert parked.wait(5)
    for _ in range(200):
        if s.pub.sent:
            break
        threading.Event().wait(0.005)
    assert s.pub.sent[-1] == LockstepAck(0.004, 0.004)  # parked: answered
    inner.set(0.02)
    s.on_tick(_Sample(0.02))
    assert s.pub.sent[-1].done_t_s == 0.004  # due at 0.02: awake, not answered
    assert not woke.wait(0.2)  # the marker of 0.02 has not been read yet
    marker[0] = 0.02
    assert woke.wait(5)
    t.join(5)
    r.actor_done()
    assert s.pub.sent[-1] == LockstepAck(0.02, 0.02)


def test_run_refuses_lockstep_where_it_cannot_hold() -> None:
    from ground_station.run_args import UsageError, parse_args

    with pytest.raises(UsageError, match="--lockstep needs the stack's own vision"):
        parse_args(["missions/paper.toml", "--lockstep", "--no-vision-process"])
    with pytest.raises(UsageError, match="--lockstep is for the bundled SITL"):
        parse_args(["missions/paper.toml", "--lockstep", "--autopilot", "udpin://0.0.0.0:14540",
                    "--mocap", "zenoh"])  # fmt: skip


def test_step_tick_round_trip_and_hostile_bytes() -> None:
    s = StepTick(t_s=1.004, pose_seq=120, frame_seq=-1)
    assert StepTick.from_bytes(s.to_bytes()) == s
    raw = s.to_bytes()
    for bad in (raw[:-1], b"RLPA" + raw[4:], raw[:4] + b"\x07" + raw[5:]):
        with pytest.raises(MessageError):
            StepTick.from_bytes(bad)
    for t, p, f in ((float("nan"), 0, 0), (-1.0, 0, 0), (1.0, -2, 0), (1.0, 0, -5)):
        with pytest.raises(MessageError):
            StepTick.from_bytes(StepTick(t, p, f).to_bytes())


def test_responder_applies_a_step_only_once_its_pose_is_handled() -> None:
    """zenoh runs each key's callbacks on its own thread (measured: 2455 of 20000 ticks of
    one publisher overtook the pose put before them), so the step waits for its pose: the
    clock does not move and the tick is not answered until the pose has been handled."""
    from onboard.lockstep_responder import LockstepResponder
    from rhtl.messages import MocapPose
    from rhtl.pose_stream import PoseStream

    s = _FakeSession()
    r = LockstepResponder(s)  # type: ignore[arg-type]
    poses = PoseStream()
    r.watch_poses(poses)
    handled: list[int] = []
    poses.add_listener(lambda p: handled.append(p.seq))  # the forwarder, say
    s.on_tick(
        SimpleNamespace(payload=SimpleNamespace(to_bytes=lambda: StepTick(0.004, 7, -1).to_bytes()))
    )
    assert s.pub.sent == [] and not r.sim_clock.wait_started(0)  # pose 7 not in yet
    poses.on_pose(MocapPose(0.003, (0.0, 0.0, 0.0), (1.0, 0.0, 0.0, 0.0), 6))
    assert s.pub.sent == []
    poses.on_pose(MocapPose(0.004, (0.0, 0.0, 0.0), (1.0, 0.0, 0.0, 0.0), 7))
    assert handled == [6, 7]
    assert s.pub.sent == [LockstepAck(0.004, 0.004)] and r.sim_clock.now_s() == 0.004


def test_answers_for_ticks_and_frames_not_published_are_refused() -> None:
    """An outside review: one onboard answer with done_t_s = 1e10 (or an observation of frame
    2**62) switched the wait off for good, since the barrier keeps the largest answers."""
    b = StepBarrier(("onboard", "vision", "planner"))
    b.published(1.0, 3)
    b.onboard_ack(LockstepAck(done_t_s=1.0, next_due_s=1.0, awaiting_seq=-1))  # joined
    b.vision_observed(3)
    b.onboard_ack(LockstepAck(done_t_s=1e10, next_due_s=1e10, awaiting_seq=-1))
    b.vision_observed(2**62)
    b.planner_answered(PlannerAck(frame_seq=2**62, command_seq=0))
    assert b.answers_refused == 3
    b.published(2.0, 4)
    assert "onboard" in b.missing(2.0, 4) and "vision" in b.missing(2.0, 4)
    b.onboard_ack(LockstepAck(done_t_s=2.0, next_due_s=2.0, awaiting_seq=-1))
    b.vision_observed(4)
    assert b.missing(2.0, 4) == ()
