"""Process supervision: readiness on a line, early exit, stubborn children, grandchildren,
and no orphans when the supervisor itself is killed."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from rhtl.processes import ChildError, ChildProcess, ProcessSupervisor, free_tcp_port

DUMMY = str(Path(__file__).with_name("dummy_child.py"))


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    # a zombie is dead for our purposes
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().split()[2] != "Z"
    except FileNotFoundError:
        return False


def _wait_dead(pid: int, timeout_s: float = 5.0) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if not _alive(pid):
            return True
        time.sleep(0.05)
    return False


def test_ready_line_and_clean_stop(tmp_path: Path) -> None:
    with ProcessSupervisor(log_dir=tmp_path) as sup:
        child = sup.start("dummy", [sys.executable, DUMMY, "ready"])
        ready = child.wait_for_json_event("ready", timeout_s=10)
        assert ready == {"event": "ready", "mode": "ready"}
        assert os.getpgid(child.pid) == child.pid  # its own process group
        sup.check_alive()
        statuses = sup.close()
    assert statuses["dummy"] == 0
    assert "bye" in (tmp_path / "dummy.stdout.log").read_text()


def test_early_exit_reports_stderr() -> None:
    child = ChildProcess("failing", [sys.executable, DUMMY, "fail"])
    try:
        with pytest.raises(ChildError, match=r"(?s)exited with status 3.*boom: bad mission"):
            child.wait_for_json_event("ready", timeout_s=10)
    finally:
        child.stop()


def test_timeout_when_never_ready() -> None:
    child = ChildProcess("silent", [sys.executable, "-c", "import time; time.sleep(60)"])
    try:
        with pytest.raises(ChildError, match="not ready after"):
            child.wait_for_line(lambda _line: True, timeout_s=0.5)
    finally:
        child.stop(grace_s=1.0)
    assert not _alive(child.pid)


def test_stubborn_child_is_killed() -> None:
    child = ChildProcess("stubborn", [sys.executable, DUMMY, "stubborn"])
    child.wait_for_json_event("ready", timeout_s=10)
    status = child.stop(grace_s=0.3)
    assert status == -signal.SIGKILL


def test_grandchildren_stopped_with_the_group(tmp_path: Path) -> None:
    pidfile = tmp_path / "grandchild.pid"
    child = ChildProcess("spawner", [sys.executable, DUMMY, "spawn", str(pidfile)])
    child.wait_for_json_event("ready", timeout_s=10)
    grandchild = int(pidfile.read_text())
    assert _alive(grandchild)
    child.stop(grace_s=2.0)
    assert _wait_dead(grandchild)


def test_no_orphans_when_supervisor_is_killed(tmp_path: Path) -> None:
    pidfile = tmp_path / "child.pid"
    script = textwrap.dedent(
        f"""
        import sys
        from rhtl.processes import ChildProcess
        c = ChildProcess("dummy", [sys.executable, {DUMMY!r}, "ready"])
        c.wait_for_json_event("ready", timeout_s=10)
        open({str(pidfile)!r}, "w").write(str(c.pid))
        print("up", flush=True)
        import threading; threading.Event().wait(600)
        """
    )
    sup = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE, text=True)
    try:
        assert sup.stdout is not None and sup.stdout.readline().strip() == "up"
        child_pid = int(pidfile.read_text())
        assert _alive(child_pid)
        sup.kill()
        sup.wait(5)
        assert _wait_dead(child_pid), "child survived its supervisor (orphan)"
    finally:
        sup.kill()


def test_free_port_is_bindable() -> None:
    import socket

    port = free_tcp_port()
    with socket.socket() as s:
        s.bind(("127.0.0.1", port))
