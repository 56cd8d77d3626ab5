"""What watches a run while it flies: its children, and the operator's Ctrl-C during landing.

* :class:`ChildWatch` polls the :class:`rhtl.processes.ProcessSupervisor` for the whole
  flight (before issue 13 only until take-off): the first child that exits is named, the
  flight interface is told to land (``child_exited`` failsafe), and the run ends ``failed``
  (exit 1) with that child in the reason.
* :func:`finish_landing_on_interrupt`: while the vehicle lands after a Ctrl-C or SIGTERM, a
  further Ctrl-C/SIGTERM does not abandon the landing: it prints what is going on, and only
  another one within :data:`ABANDON_WINDOW_S` seconds raises ``KeyboardInterrupt`` (and says
  the vehicle may still be in the air). Signals are handled in the main thread only.
* :func:`ignore_interrupts`: once the flight is over, closing the children and the record
  and writing ``summary.json`` are bounded (each child has a grace period) and must not be
  cut short: a Ctrl-C or SIGTERM then prints what is going on and is ignored (an outside
  review found one during the clean-up skipping the summary, leaving "running").
"""

from __future__ import annotations

import contextlib
import logging
import signal
import sys
import threading
import time
from collections.abc import Callable, Iterator
from typing import Any

from rhtl.processes import ChildError

log = logging.getLogger(__name__)

ABANDON_WINDOW_S = 2.0


class ChildWatch:
    """Calls ``on_death(reason)`` once when a child of ``sup`` exits."""

    def __init__(self, sup: Any, on_death: Callable[[str], None], period_s: float = 0.2) -> None:
        self.sup = sup
        self.on_death = on_death
        self.period_s = period_s
        self.death: str | None = None
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="child-watch", daemon=True)

    def start(self) -> ChildWatch:
        self._thread.start()
        return self

    def _run(self) -> None:
        while not self._stop.wait(self.period_s):
            try:
                self.sup.check_alive()
            except ChildError as exc:
                self.death = str(exc).splitlines()[0]
                log.error("%s: landing", self.death)
                try:
                    self.on_death(self.death)
                except Exception:
                    log.exception("landing after a child exited")
                return
            except Exception:  # the watcher must not die silently
                log.exception("child watch")

    def check_now(self) -> str | None:
        """One check at once, in the caller's thread (the run may have ended on the
        consequences of a death before the next poll): the death, or None."""
        if self.death is None:
            try:
                self.sup.check_alive()
            except ChildError as exc:
                self.death = str(exc).splitlines()[0]
        return self.death

    def stop(self) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout=2.0)


INTERRUPTS = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)


@contextlib.contextmanager
def _interrupts_to(handler: Callable[[int, Any], None]) -> Iterator[None]:
    """Ctrl-C, SIGTERM and SIGHUP go to ``handler`` within the block, then back."""
    old = {s: signal.signal(s, handler) for s in INTERRUPTS}
    try:
        yield
    finally:
        for s, h in old.items():
            signal.signal(s, h)


@contextlib.contextmanager
def finish_landing_on_interrupt(
    say: Callable[[str], None] | None = None,
    on_abandon: Callable[[], None] | None = None,
    window_s: float = ABANDON_WINDOW_S,
) -> Iterator[None]:
    """Within the block (the landing), Ctrl-C/SIGTERM twice within ``window_s`` abandons it;
    once only prints a notice."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    out = say or (lambda line: print(line, file=sys.stderr, flush=True))
    last: list[float] = []

    def handler(signum: int, _frame: object) -> None:
        now = time.monotonic()
        if last and now - last[-1] <= window_s:
            out("rhtl run: landing abandoned: the vehicle may still be in the air")
            if on_abandon is not None:
                on_abandon()
            raise KeyboardInterrupt("landing abandoned")
        last.append(now)
        out(
            f"rhtl run: landing in progress; {signal.Signals(signum).name} again within "
            f"{window_s:.0f} s abandons it"
        )

    with _interrupts_to(handler):
        yield


@contextlib.contextmanager
def ignore_interrupts(notice: str, say: Callable[[str], None] | None = None) -> Iterator[None]:
    """Within the block, SIGINT/SIGTERM/SIGHUP print ``notice`` and are ignored (main
    thread only; elsewhere the block runs unguarded)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    out = say or (lambda line: print(line, file=sys.stderr, flush=True))

    def handler(signum: int, _frame: object) -> None:
        out(f"rhtl run: {signal.Signals(signum).name} ignored: {notice}")

    with _interrupts_to(handler):
        yield
