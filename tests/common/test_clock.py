"""The injected clocks: no test here sleeps on wall time to wait for anything."""

import threading

import pytest

from rhtl.clock import ClockClosed, ClockStalled, FollowerClock, ManualClock, WallClock


def test_manual_clock_auto_advance_jumps_to_deadlines():
    c = ManualClock(auto_advance=True)
    c.sleep_until(5.0)
    assert c.now_s() == 5.0
    c.sleep(0.5)
    assert c.now_s() == 5.5


def test_manual_clock_wakes_sleepers_when_advanced():
    c = ManualClock()
    woke = threading.Event()

    def sleeper():
        c.sleep_until(1.0)
        woke.set()

    t = threading.Thread(target=sleeper)
    t.start()
    c.advance(0.5)
    assert not woke.wait(0.05)
    c.advance(0.6)
    assert woke.wait(2.0)
    t.join(2.0)


def test_follower_clock_follows_ticks_and_detects_stall():
    c = FollowerClock(stall_wall_s=0.2)
    c.update(10.0, speed=4.0)
    assert c.now_s() == 10.0 and c.speed == 4.0
    c.update(9.0)  # never goes backwards
    assert c.now_s() == 10.0
    with pytest.raises(ClockStalled):
        c.sleep_until(11.0)


def test_closing_wakes_waiters():
    for c in (ManualClock(), FollowerClock(stall_wall_s=10.0)):
        errors = []

        def sleeper(clock=c, errors=errors):
            try:
                clock.sleep_until(100.0)
            except ClockClosed as exc:
                errors.append(exc)

        t = threading.Thread(target=sleeper)
        t.start()
        c.close()
        t.join(2.0)
        assert errors and not t.is_alive()


def test_wall_clock_is_monotonic():
    c = WallClock()
    a = c.now_s()
    c.sleep(0.01)
    assert c.now_s() >= a + 0.01


def test_follower_clocks_refuse_jumps_backwards_and_far_forward():
    """One forged tick at t = 1e12 once sent every failsafe off (issue 13): refused now."""
    from rhtl.clock import ExtrapolatingFollowerClock, FollowerClock

    for clock in (FollowerClock(), ExtrapolatingFollowerClock()):
        clock.update(10.0, 0.0)
        clock.update(1e12, 0.0)
        clock.update(3.0, 0.0)
        assert clock.now_s() == 10.0
        clock.update(10.004, 0.0)
        clock.update(14.9, 0.0)
        assert clock.now_s() == 14.9
        assert clock.ticks_refused == 2
