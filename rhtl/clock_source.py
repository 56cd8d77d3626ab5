"""Subscribing a clock to the SITL's published time (the zenoh edge of :mod:`rhtl.clock`)."""

from __future__ import annotations

from typing import Any

from rhtl import keys
from rhtl.clock import ExtrapolatingFollowerClock
from rhtl.messages import ClockTick, MessageError
from rhtl.publisher_lock import PublisherLock


def follow_sim_clock(
    session: Any, timeout_wall_s: float, stall_wall_s: float = 10.0
) -> tuple[ExtrapolatingFollowerClock, Any]:
    """An :class:`~rhtl.clock.ExtrapolatingFollowerClock` fed from the SITL's ClockTick
    messages on zenoh, and the subscriber feeding it (keep it referenced while the clock
    is used). Raises ``TimeoutError`` when no tick arrives within ``timeout_wall_s``."""
    clock = ExtrapolatingFollowerClock(stall_wall_s=stall_wall_s)
    source = PublisherLock(keys.sim_clock())  # one world: a second clock is refused

    def on_tick(sample: Any) -> None:
        if not source.admit(sample):
            return
        try:
            tick = ClockTick.from_bytes(sample.payload.to_bytes())
        except MessageError:
            return
        clock.update(tick.t_s, tick.speed)

    sub = session.declare_subscriber(keys.sim_clock(), on_tick)
    if not clock.wait_started(timeout_wall_s):
        sub.undeclare()
        raise TimeoutError(
            f"no SITL clock tick on {keys.sim_clock()} within {timeout_wall_s:.0f} s"
        )
    return clock, sub
