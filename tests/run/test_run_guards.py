"""Children watched the whole flight; a second Ctrl-C during the landing does not abandon it
(issue 13: a killed vision process was "no observation within 5 s", a second Ctrl-C exited
130 with the vehicle still landing and said nothing)."""

from __future__ import annotations

import os
import signal
import sys
import threading
import time

import pytest

from ground_station.run_guards import ChildWatch, finish_landing_on_interrupt
from rhtl.processes import ProcessSupervisor


def test_a_child_killed_in_flight_is_named_at_once(tmp_path) -> None:
    with ProcessSupervisor(log_dir=tmp_path) as sup:
        child = sup.start("vision", [sys.executable, "-c", "import time; time.sleep(60)"])
        died = threading.Event()
        reasons: list[str] = []
        watch = ChildWatch(sup, lambda why: (reasons.append(why), died.set()), period_s=0.05)
        watch.start()
        time.sleep(0.2)
        assert watch.death is None
        t0 = time.monotonic()
        os.kill(child.pid, signal.SIGKILL)
        assert died.wait(5.0)
        assert time.monotonic() - t0 < 1.0
        assert reasons[0].startswith("vision exited unexpectedly") and "-9" in reasons[0]
        watch.stop()


def test_one_more_ctrl_c_finishes_the_landing_two_abandon_it() -> None:
    said: list[str] = []
    abandoned: list[bool] = []
    with finish_landing_on_interrupt(say=said.append, on_abandon=lambda: abandoned.append(True)):
        os.kill(os.getpid(), signal.SIGINT)
        time.sleep(0.05)  # the handler runs: a notice, no exception
    assert "landing in progress" in said[0] and not abandoned
    guard = finish_landing_on_interrupt(say=said.append, on_abandon=lambda: abandoned.append(1))
    with pytest.raises(KeyboardInterrupt), guard:
        os.kill(os.getpid(), signal.SIGTERM)
        time.sleep(0.05)
        os.kill(os.getpid(), signal.SIGINT)
        time.sleep(0.5)
    assert abandoned and "abandoned" in said[-1]
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler


def test_the_clean_up_after_a_flight_is_not_cut_short_by_ctrl_c_or_sigterm() -> None:
    from ground_station.run_guards import ignore_interrupts

    said: list[str] = []
    with ignore_interrupts("writing summary.json", say=said.append):
        for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGINT):
            os.kill(os.getpid(), sig)
            time.sleep(0.05)  # the handler runs: a notice, no exception, no exit
    assert len(said) == 3 and all("ignored: writing summary.json" in s for s in said)
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler
