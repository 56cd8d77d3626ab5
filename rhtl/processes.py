"""Child processes of a run: start them, wait until they are ready, stop them all.

Design decisions:

* Every child runs in its **own process group** (``start_new_session``), so a Ctrl-C in the
  terminal reaches only ``rhtl run``, which then stops the children in order, and stopping a
  child stops everything it spawned (``killpg``). On Linux the child also gets
  ``PR_SET_PDEATHSIG = SIGTERM``, so even a ``kill -9`` of ``rhtl run`` leaves no orphans.
* Stopping is SIGINT, then SIGTERM, then SIGKILL, each with a bounded wall-time grace.
* Readiness is awaited on an event (a line on the child's stdout matching a predicate, or
  any condition the caller waits on), never with a blind sleep; every wait has a timeout
  and fails with the child's last stderr lines, which usually say why.
* stdout/stderr are drained by threads so a chatty child never blocks on a full pipe; the
  lines can also be tee'd to log files in the run directory.
"""

from __future__ import annotations

import collections
import contextlib
import ctypes
import json
import logging
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import IO, Any

from rhtl.errors import RhtlError

log = logging.getLogger(__name__)

_PR_SET_PDEATHSIG = 1


class ChildError(RhtlError, RuntimeError):
    """A child process failed to start, exited early or did not become ready in time."""


def _resolve_prctl() -> Callable[..., int] | None:
    if not sys.platform.startswith("linux"):
        return None
    try:
        prctl: Callable[..., int] = ctypes.CDLL("libc.so.6", use_errno=True).prctl
        return prctl
    except (OSError, AttributeError):
        return None


def _child_setup(nice: int = 0) -> Callable[[], None] | None:
    """A ``preexec_fn`` asking the kernel to SIGTERM the child when we die, and lowering its
    priority by ``nice``. libc is resolved here, in the parent, so the child only calls a
    function pointer and a syscall between fork and exec (no dlopen, no locks taken in a
    process that may have other threads)."""
    prctl = _resolve_prctl()
    if prctl is None and nice == 0:
        return None

    def setup() -> None:
        if prctl is not None:
            prctl(_PR_SET_PDEATHSIG, int(signal.SIGTERM))
        if nice:
            os.nice(nice)

    return setup


def free_tcp_port() -> int:
    """A TCP port on 127.0.0.1 that was free a moment ago."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def free_udp_port() -> int:
    """A UDP port on 127.0.0.1 that was free a moment ago."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


class ChildProcess:
    """One supervised child process in its own process group."""

    def __init__(
        self,
        name: str,
        argv: Sequence[str],
        *,
        log_dir: Path | None = None,
        env: dict[str, str] | None = None,
        keep_lines: int = 200,
        nice: int = 0,
    ) -> None:
        self.name = name
        self.argv = list(argv)
        self._stdout_lines: collections.deque[str] = collections.deque(maxlen=keep_lines)
        self._stderr_lines: collections.deque[str] = collections.deque(maxlen=keep_lines)
        self._cond = threading.Condition()
        self._all_stdout: list[str] = []
        self._logs: list[IO[str]] = []
        log.info("starting %s: %s", name, " ".join(self.argv))
        try:
            self.proc = subprocess.Popen(
                self.argv,
                stdin=subprocess.DEVNULL,
                stdout=subprocess.PIPE,
                stderr=subprocess.PIPE,
                text=True,
                bufsize=1,
                start_new_session=True,
                preexec_fn=_child_setup(nice),
                env={**os.environ, **(env or {})},
            )
        except OSError as exc:
            raise ChildError(f"{name}: cannot start {self.argv[0]!r} ({exc})") from None
        out_log = err_log = None
        if log_dir is not None:
            log_dir.mkdir(parents=True, exist_ok=True)
            out_log = open(log_dir / f"{name}.stdout.log", "w", encoding="utf-8")  # noqa: SIM115
            err_log = open(log_dir / f"{name}.stderr.log", "w", encoding="utf-8")  # noqa: SIM115
            self._logs = [out_log, err_log]
        self._readers = [
            threading.Thread(
                target=self._drain,
                args=(self.proc.stdout, self._stdout_lines, out_log, True),
                name=f"{name}-stdout",
                daemon=True,
            ),
            threading.Thread(
                target=self._drain,
                args=(self.proc.stderr, self._stderr_lines, err_log, False),
                name=f"{name}-stderr",
                daemon=True,
            ),
        ]
        for t in self._readers:
            t.start()

    @property
    def pid(self) -> int:
        return self.proc.pid

    def _drain(
        self,
        stream: IO[str] | None,
        ring: collections.deque[str],
        sink: IO[str] | None,
        is_stdout: bool,
    ) -> None:
        if stream is None:
            return
        for line in stream:
            text = line.rstrip("\n")
            if sink is not None:
                with contextlib.suppress(ValueError):
                    sink.write(line)
                    sink.flush()
            with self._cond:
                ring.append(text)
                if is_stdout:
                    self._all_stdout.append(text)
                self._cond.notify_all()
        with self._cond:
            self._cond.notify_all()

    def poll(self) -> int | None:
        return self.proc.poll()

    def stderr_tail(self, n: int = 10) -> str:
        with self._cond:
            return "\n".join(list(self._stderr_lines)[-n:])

    def stdout_lines(self) -> list[str]:
        with self._cond:
            return list(self._all_stdout)

    def wait_for_line(self, predicate: Callable[[str], bool], timeout_s: float) -> str:
        """The first stdout line satisfying ``predicate``; waits up to ``timeout_s`` of wall
        time. Raises :class:`ChildError` on timeout or if the child exits first."""
        deadline = time.monotonic() + timeout_s
        seen = 0
        with self._cond:
            while True:
                while seen < len(self._all_stdout):
                    line = self._all_stdout[seen]
                    seen += 1
                    if predicate(line):
                        return line
                if self.proc.poll() is not None and not self._readers[0].is_alive():
                    break
                left = deadline - time.monotonic()
                if left <= 0:
                    raise ChildError(
                        f"{self.name} not ready after {timeout_s:.0f} s" + self.stderr_suffix()
                    )
                self._cond.wait(min(left, 0.2))
        self._readers[1].join(timeout=1.0)  # let the stderr reader catch the last words
        raise ChildError(
            f"{self.name} exited with status {self.proc.returncode} before it was ready"
            + self.stderr_suffix()
        )

    def wait_for_json_event(self, event: str, timeout_s: float) -> dict[str, Any]:
        """The first stdout line that is a JSON object with ``"event": event``."""

        def is_event(line: str) -> bool:
            return _json_event(line) == event

        return json.loads(self.wait_for_line(is_event, timeout_s))

    def stderr_suffix(self) -> str:
        tail = self.stderr_tail(5)
        return f"; its last stderr lines:\n{tail}" if tail else ""

    def stop(self, grace_s: float = 5.0) -> int | None:
        """Stop the child's whole process group: SIGINT, then SIGTERM, then SIGKILL, waiting
        up to ``grace_s`` after each. Returns the exit status (None if it could not be reaped)."""
        for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGKILL):
            if self.proc.poll() is not None:
                break
            log.info("stopping %s (pid %d) with %s", self.name, self.pid, sig.name)
            with contextlib.suppress(ProcessLookupError, PermissionError):
                os.killpg(self.pid, sig)
            with contextlib.suppress(subprocess.TimeoutExpired):
                self.proc.wait(grace_s)
        # anything the child left behind in its group goes too
        with contextlib.suppress(ProcessLookupError, PermissionError):
            os.killpg(self.pid, signal.SIGKILL)
        for t in self._readers:
            t.join(timeout=2.0)
        for f in self._logs:
            f.close()
        return self.proc.poll()


def _json_event(line: str) -> str | None:
    line = line.strip()
    if not line.startswith("{"):
        return None
    try:
        doc = json.loads(line)
    except json.JSONDecodeError:
        return None
    return doc.get("event") if isinstance(doc, dict) else None


class ProcessSupervisor:
    """Owns the children of a run and stops them all (newest first) on :meth:`close`."""

    def __init__(self, log_dir: Path | None = None) -> None:
        self.log_dir = log_dir
        self.children: list[ChildProcess] = []

    def start(
        self, name: str, argv: Sequence[str], env: dict[str, str] | None = None, nice: int = 0
    ) -> ChildProcess:
        """Start a child; ``nice`` > 0 lowers its scheduling priority."""
        child = ChildProcess(name, argv, log_dir=self.log_dir, env=env, nice=nice)
        self.children.append(child)
        return child

    def manifest(self) -> list[dict[str, Any]]:
        """Name, pid (= process group id) and command line of every child, for the run log."""
        return [{"name": c.name, "pid": c.pid, "argv": c.argv} for c in self.children]

    def check_alive(self) -> None:
        """Raise :class:`ChildError` if any child has exited."""
        for c in self.children:
            status = c.poll()
            if status is not None:
                raise ChildError(
                    f"{c.name} exited unexpectedly with status {status}" + c.stderr_suffix()
                )

    def close(self, grace_s: float = 5.0) -> dict[str, int | None]:
        statuses: dict[str, int | None] = {}
        while self.children:
            c = self.children.pop()
            statuses[c.name] = c.stop(grace_s)
        return statuses

    def __enter__(self) -> ProcessSupervisor:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def rhtl_argv(*args: str) -> list[str]:
    """The command line of an ``rhtl`` subcommand run by this interpreter (works without
    the console script on PATH)."""
    return [sys.executable, "-m", "rhtl.cli", *args]


@contextlib.contextmanager
def terminate_on_sigterm() -> Iterator[None]:
    """Within the block, SIGTERM (and SIGHUP) raise KeyboardInterrupt in the main thread,
    so the same clean shutdown path serves Ctrl-C and ``kill``."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def handler(signum: int, _frame: object) -> None:
        raise KeyboardInterrupt(f"signal {signal.Signals(signum).name}")

    old = {s: signal.signal(s, handler) for s in (signal.SIGTERM, signal.SIGHUP)}
    try:
        yield
    finally:
        for s, h in old.items():
            signal.signal(s, h)
