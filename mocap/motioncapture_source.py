"""Vicon, Qualisys, OptiTrack, VRPN (and a mock) through libmotioncapture, in a worker process.

libmotioncapture's Python bindings (``motioncapture``, extra ``rhtl[motioncapture]``) cover
every system with one API, but ``motioncapture.connect`` for Vicon and OptiTrack loops
forever when no server answers **while holding the GIL**: a thread with a timeout would
freeze the whole bridge with it. So the library runs in :mod:`mocap.motioncapture_worker`, a
child process that dies with us; this side reads its lines on a reader thread, waits for
``connected`` at most ``timeout_s`` and otherwise kills it and says why. Whatever the
library reports when it gives up (Qualisys: "Error connecting QTM on address ...") is
passed on. A worker that dies later is reported by :meth:`next_pose` with its last words.

Body presence: Vicon, OptiTrack and VRPN drop untracked bodies from a frame rather than
flagging them, so "not in this frame" is simply no pose; when the body has never been seen
for a few seconds while others are, the warning names the bodies in the stream.
"""

from __future__ import annotations

import collections
import json
import logging
import queue
import subprocess
import sys
import threading
import time
from typing import IO, Any

from mocap.backend import MocapConnectError, RawPose
from rhtl.mocap_urls import MocapUrl
from rhtl.processes import _child_setup

log = logging.getLogger(__name__)

NAMES_WARNING_S = 3.0
HINTS = {
    "vicon": "is Vicon Tracker/Nexus running on {host} with the DataStream server on (port 801)?",
    "optitrack": "is Motive running on {host}, streaming with multicast (libmotioncapture needs "
    "multicast; natnet:// also does unicast)?",
    "qualisys": "is QTM running on {host} with its real-time server on (port 22222)?",
    "vrpn": "is a VRPN server running on {host} (port 3883)?",
    "mock": "",
}


def library_config(source: MocapUrl) -> dict[str, Any]:
    """The ``motioncapture.connect(type, cfg)`` arguments for a source (all values strings)."""
    s = source
    name = s.system.name
    hostport = f"{s.host}:{s.port}" if s.port is not None else s.host
    if name == "mock":
        x, y, z, qw, qx, qy, qz = s.pose
        bodies = f"{s.body}({x!r},{y!r},{z!r},{qw!r},{qx!r},{qy!r},{qz!r})"
        return {"type": "mock", "cfg": {"rigid_bodies": bodies, "frequency": str(s.rate_hz)}}
    if name == "qualisys":
        return {"type": name, "cfg": {"hostname": s.host, "port": str(s.port or 22222)}}
    if name == "optitrack":
        return {"type": name, "cfg": {"hostname": s.host}}
    return {"type": name, "cfg": {"hostname": hostport}}  # vicon, vrpn take HOST[:PORT]


class MotionCaptureSource:
    """The chosen body's poses from a libmotioncapture worker process."""

    def __init__(self, source: MocapUrl, body: str | None = None) -> None:
        """``body``: the rigid body to pick (default: the URL's object; the mock streams the
        URL's object whatever is picked)."""
        if source.system.name == "mock" and not all(c.isalnum() or c in "_-" for c in source.body):
            raise MocapConnectError(
                f"{source.url}: object {source.body!r}: letters, digits, _ and - only"
            )
        self.source = source
        where = f" {source.host}" if source.host else ""
        self.body = source.body if body is None else body
        self.description = f"{source.system.name}{where} object {self.body!r}"
        self._proc: subprocess.Popen[str] | None = None
        self._lines: queue.Queue[str | None] = queue.Queue(maxsize=2000)
        self._stderr: collections.deque[str] = collections.deque(maxlen=20)
        self._names: list[str] = []
        self._seen_body = False
        self._started = 0.0
        self._warned_names = False

    # ------------------------------------------------------------------ worker
    def _start(self) -> None:
        spec = {**library_config(self.source), "body": self.body}
        self._proc = subprocess.Popen(
            [sys.executable, "-m", "mocap.motioncapture_worker", json.dumps(spec)],
            stdin=subprocess.DEVNULL,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            bufsize=1,
            preexec_fn=_child_setup(),
        )
        assert self._proc.stdout is not None and self._proc.stderr is not None
        self._readers = [
            threading.Thread(target=self._read_out, args=(self._proc.stdout,), daemon=True),
            threading.Thread(target=self._read_err, args=(self._proc.stderr,), daemon=True),
        ]
        for t in self._readers:
            t.start()

    def _read_out(self, stream: IO[str]) -> None:
        for line in stream:
            try:
                self._lines.put_nowait(line.rstrip("\n"))
            except queue.Full:  # nobody reads: keep the newest
                self._lines.get_nowait()
                self._lines.put_nowait(line.rstrip("\n"))
        self._lines.put(None)  # end of stream: the worker is gone

    def _read_err(self, stream: IO[str]) -> None:
        for line in stream:
            if line.strip():
                self._stderr.append(line.strip())

    def _why(self) -> str:
        assert self._proc is not None
        for t in self._readers[1:]:
            t.join(timeout=2.0)
        last = self._stderr[-1] if self._stderr else f"exit status {self._proc.poll()}"
        return last

    def _hint(self) -> str:
        return HINTS[self.source.system.name].format(host=self.source.host)

    # ------------------------------------------------------------------ backend
    def connect(self, timeout_s: float) -> None:
        self._start()
        deadline = time.monotonic() + timeout_s
        name = self.source.system.name
        while True:
            left = deadline - time.monotonic()
            try:
                line = self._lines.get(timeout=max(0.0, left))
            except queue.Empty:
                self.close()
                raise MocapConnectError(
                    f"{name} server {self.source.host}: no answer within {timeout_s:g} s "
                    f"(libmotioncapture waits forever for a server, so it ran in a worker process, "
                    f"now stopped); {self._hint()}"
                ) from None
            if line is None:
                if self._proc is not None:
                    self._proc.wait(timeout=5.0)
                raise MocapConnectError(
                    f"{name} server {self.source.host or 'mock'}: {self._why()}"
                    + (f"; {self._hint()}" if self._hint() else "")
                )
            if line.startswith("{") and json.loads(line).get("event") == "connected":
                self._started = time.monotonic()
                return

    def next_pose(self, timeout_s: float) -> RawPose | None:
        deadline = time.monotonic() + timeout_s
        while True:
            try:
                line = self._lines.get(timeout=max(0.0, deadline - time.monotonic()))
            except queue.Empty:
                return None
            if line is None:
                raise MocapConnectError(
                    f"{self.description}: the libmotioncapture worker stopped: {self._why()}"
                )
            if line.startswith("P "):
                f = line.split()
                self._seen_body = True
                return RawPose(
                    t_s=float(f[2]),
                    pos_m=(float(f[3]), float(f[4]), float(f[5])),
                    q_wxyz=(float(f[6]), float(f[7]), float(f[8]), float(f[9])),
                    seq=int(f[1]),
                )
            if line.startswith("B "):
                self._names = [n for n in line[2:].split(",") if n]
                self._warn_if_absent()

    def _warn_if_absent(self) -> None:
        if self._seen_body or self._warned_names:
            return
        if time.monotonic() - self._started >= NAMES_WARNING_S:
            self._warned_names = True
            log.warning(
                "%s: not in the stream after %.0f s; bodies streamed: %s",
                self.description,
                NAMES_WARNING_S,
                ", ".join(self._names) or "none",
            )

    @property
    def bodies_seen(self) -> list[str]:
        return list(self._names)

    def close(self) -> None:
        if self._proc is None:
            return
        if self._proc.poll() is None:
            self._proc.kill()  # it may be stuck in C holding its GIL: no polite way out
        self._proc.wait(timeout=5.0)
