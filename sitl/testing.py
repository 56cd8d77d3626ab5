"""Start the SITL as a real process for tests: free ports, readiness on its ready line.

``start_sitl(mission)`` picks a free UDP port for the offboard link (and, if asked, for
the GCS link) and a free TCP port for zenoh, runs ``python -m rhtl.cli sitl ...`` in its own
process group, waits for the one JSON ready line on stdout (never a blind sleep), and
returns a :class:`SitlHandle`. Use it as a context manager: on exit the whole process group
gets SIGTERM, then SIGKILL if it has not gone after a grace period.

The SITL sends MAVLink to the chosen port (``udpout``, as PX4 SITL does), so a client
*listens* there: ``handle.mavlink_client_url`` is ``udpin://127.0.0.1:PORT`` (MAVSDK form),
``handle.pymavlink_url`` is ``udpin:127.0.0.1:PORT``. Zenoh peers connect to
``handle.zenoh_endpoint`` (``tcp/127.0.0.1:PORT``).
"""

from __future__ import annotations

import contextlib
import json
import os
import queue
import signal
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

from rhtl.processes import free_tcp_port, free_udp_port
from sitl.errors import SitlError


class SitlStartError(SitlError, RuntimeError):
    """The SITL did not become ready; the message includes its stderr."""


@dataclass
class SitlHandle:
    process: subprocess.Popen[str]
    ready: dict[str, Any]
    mavlink_port: int
    zenoh_port: int
    gcs_port: int | None
    stderr_path: Path
    _stderr_file: IO[str] | None = field(default=None, repr=False)
    _reader: threading.Thread | None = field(default=None, repr=False)

    @property
    def mavlink_client_url(self) -> str:
        """What a MAVSDK client opens (it listens; the SITL sends to it)."""
        return f"udpin://127.0.0.1:{self.mavlink_port}"

    @property
    def pymavlink_url(self) -> str:
        return f"udpin:127.0.0.1:{self.mavlink_port}"

    @property
    def gcs_client_url(self) -> str | None:
        return None if self.gcs_port is None else f"udpin://127.0.0.1:{self.gcs_port}"

    @property
    def zenoh_endpoint(self) -> str:
        return f"tcp/127.0.0.1:{self.zenoh_port}"

    def stderr_text(self) -> str:
        try:
            return self.stderr_path.read_text(encoding="utf-8", errors="replace")
        except OSError:
            return ""

    def alive(self) -> bool:
        return self.process.poll() is None

    def control(
        self, request: dict[str, Any], session: Any = None, timeout_s: float = 5.0
    ) -> dict[str, Any]:
        """Send a JSON request to the SITL's control queryable (``{"op": "truth"}``,
        ``{"op": "faults", "set": {...}}``, ``{"op": "stats"}``) and return its answer.
        Opens a short-lived zenoh session unless one is given."""
        from rhtl import keys
        from rhtl.zenoh_config import open_session

        own = session is None
        sess = open_session(connect=[self.zenoh_endpoint]) if own else session
        try:
            deadline_s = timeout_s
            # retry until the peers have met (the first get may race the connection)
            t0 = time.monotonic()
            while True:
                replies = list(
                    sess.get(keys.sim_control(), payload=json.dumps(request).encode(), timeout=2.0)
                )
                for r in replies:
                    if r.ok is not None:
                        return json.loads(r.ok.payload.to_bytes())
                    raise RuntimeError(f"SITL control error: {r.err.payload.to_bytes().decode()}")
                if time.monotonic() - t0 > deadline_s:
                    raise TimeoutError(
                        f"no answer from the SITL control queryable at {self.zenoh_endpoint}"
                    )
        finally:
            if own:
                sess.close()

    def truth(self, session: Any = None) -> dict[str, Any]:
        return self.control({"op": "truth"}, session)

    def set_faults(self, session: Any = None, **faults: Any) -> dict[str, Any]:
        return self.control({"op": "faults", "set": faults}, session)

    def stop(self, grace_s: float = 5.0) -> int | None:
        if self.process.poll() is None:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(self.process.pid, signal.SIGTERM)
            try:
                self.process.wait(grace_s)
            except subprocess.TimeoutExpired:
                with contextlib.suppress(ProcessLookupError):
                    os.killpg(self.process.pid, signal.SIGKILL)
                self.process.wait(grace_s)
        if self._reader is not None:
            self._reader.join(grace_s)  # the pipe is at EOF once the process is gone
        if self.process.stdout is not None:
            self.process.stdout.close()
        if self._stderr_file is not None:
            self._stderr_file.close()
            self._stderr_file = None
        return self.process.returncode

    def __enter__(self) -> SitlHandle:
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()


def start_sitl(
    mission_path: str | os.PathLike[str],
    *,
    speed: float | str = 1.0,
    autopilot: str = "px4",
    extra_args: Sequence[str] = (),
    timeout_s: float = 30.0,
    camera: bool = False,
    gcs: bool = False,
    env: dict[str, str] | None = None,
) -> SitlHandle:
    """Start ``rhtl sitl`` on free ports and wait (at most ``timeout_s`` wall seconds) for
    its ready line. ``camera`` False passes ``--no-camera`` (faster); ``gcs`` True opens the
    GCS link on another free port (otherwise ``--gcs none``)."""
    mav_port = free_udp_port()
    zenoh_port = free_tcp_port()
    gcs_port = free_udp_port() if gcs else None
    cmd = [
        sys.executable,
        "-m",
        "rhtl.cli",
        "sitl",
        str(mission_path),
        "--mavlink",
        f"udpout:127.0.0.1:{mav_port}",
        "--gcs",
        f"udpout:127.0.0.1:{gcs_port}" if gcs_port else "none",
        "--zenoh-listen",
        f"tcp/127.0.0.1:{zenoh_port}",
        "--autopilot",
        autopilot,
        "--speed",
        str(speed),
    ]
    if not camera:
        cmd.append("--no-camera")
    cmd.extend(extra_args)
    stderr_file = tempfile.NamedTemporaryFile(  # noqa: SIM115
        "w+", prefix="rhtl-sitl-", suffix=".log", delete=False
    )
    proc = subprocess.Popen(
        cmd,
        stdin=subprocess.DEVNULL,
        stdout=subprocess.PIPE,
        stderr=stderr_file,
        text=True,
        start_new_session=True,
        env={**os.environ, **(env or {})},
    )
    handle = SitlHandle(
        proc, {}, mav_port, zenoh_port, gcs_port, Path(stderr_file.name), stderr_file
    )
    lines: queue.Queue[str | None] = queue.Queue()

    def reader() -> None:
        assert proc.stdout is not None
        try:
            for line in proc.stdout:
                lines.put(line)
        except (ValueError, OSError):  # closed by stop()
            pass
        lines.put(None)

    handle._reader = threading.Thread(target=reader, name="sitl-stdout", daemon=True)
    handle._reader.start()
    try:
        line = lines.get(timeout=timeout_s)
    except queue.Empty:
        handle.stop()
        raise SitlStartError(
            f"SITL not ready within {timeout_s:.0f} s: {handle.stderr_text()[-2000:]}"
        ) from None
    if line is None:
        handle.stop()
        raise SitlStartError(f"SITL exited with {proc.returncode}: {handle.stderr_text()[-2000:]}")
    try:
        handle.ready = json.loads(line)
    except json.JSONDecodeError:
        handle.stop()
        raise SitlStartError(f"SITL printed {line!r} instead of its ready line") from None
    if handle.ready.get("event") != "ready":
        handle.stop()
        raise SitlStartError(f"unexpected first line from the SITL: {line!r}")
    return handle
