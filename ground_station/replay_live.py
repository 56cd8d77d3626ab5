"""``rhtl replay --live``: serve a recording over Foxglove's WebSocket protocol, paced.

Design decisions:

* The recording's channels are served as recorded (same topics, schemas and encodings,
  message bytes untouched) through the SDK's WebSocket server, so a viewer sees a replay
  exactly as it saw the live run. Every channel is created before the server starts (the SDK
  can refuse a subscription to a channel created while a client subscribes: "unknown
  channel"); streaming starts once a client has subscribed to every channel or to some and
  then no more for ``SUBSCRIBE_QUIET_S`` (or after ``wait_client_s`` without one), and is
  paced by log time divided by ``speed``.
* The server accepts the subprotocol the SDK speaks: foxglove-sdk 0.30 selects
  ``foxglove.sdk.v1`` and refuses a client offering only the older
  ``foxglove.websocket.v1`` (HTTP 400); current Foxglove apps offer both.
* :func:`check_port` binds the port once before a run starts, so ``--live`` on a port in
  use is refused at the door (exit 2) rather than after take-off.
"""

from __future__ import annotations

import socket
import threading
import time
from typing import Any, TextIO

from foxglove.websocket import ServerListener

from ground_station.recording_reader import Recording, raw_messages
from rhtl.mission import Mission

MAX_BACKLOG = 200_000
SUBSCRIBE_QUIET_S = 0.5


def check_port(port: int, host: str = "127.0.0.1") -> None:
    """Raise OSError if ``host:port`` cannot be bound now (0 always can)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        s.bind((host, port))


class _Subscribers(ServerListener):
    """Counts subscriptions (the SDK calls back from its own threads)."""

    def __init__(self) -> None:
        self.changed = threading.Condition()
        self.none_left = threading.Event()
        self.count = 0
        self.total = 0

    def on_subscribe(self, client: Any, channel: Any) -> None:
        with self.changed:
            self.count += 1
            self.total += 1
            self.none_left.clear()
            self.changed.notify_all()

    def on_unsubscribe(self, client: Any, channel: Any) -> None:
        with self.changed:
            self.count = max(0, self.count - 1)
            if self.count == 0:
                self.none_left.set()
            self.changed.notify_all()

    def wait_settled(self, channels: int, timeout_s: float, quiet_s: float) -> None:
        """Until a client has subscribed to every channel, or to some and then no more for
        ``quiet_s`` (a viewer subscribes to what its panels show, one request per panel),
        or ``timeout_s`` without any subscription."""
        with self.changed:
            if not self.changed.wait_for(lambda: self.total > 0, timeout_s):
                return
            while self.count < channels:
                seen = self.total
                if not self.changed.wait(quiet_s) or self.total == seen:
                    return


def serve_recording(
    rec: Recording,
    mission: Mission | None,
    port: int,
    *,
    host: str = "127.0.0.1",
    speed: float = 1.0,
    wait_client_s: float = 60.0,
    linger_s: float = 10.0,
    out: TextIO | None = None,
) -> int:
    """Stream ``rec`` to WebSocket clients; returns the number of messages sent. After the
    last message the server stays up until every client has unsubscribed (or
    ``linger_s``), so a viewer gets everything before the connection closes."""
    import foxglove
    from foxglove import Channel, Context, Schema

    msgs = raw_messages(rec.path)
    ctx = Context()
    channels: dict[str, Any] = {}
    for m in msgs:  # every channel before the server: none appears while a client subscribes
        if m.topic not in channels:
            schema = (
                Schema(name=m.schema.name, encoding=m.schema.encoding, data=m.schema.data)
                if m.schema is not None
                else None
            )
            channels[m.topic] = Channel(
                m.topic, schema=schema, message_encoding=m.encoding, context=ctx
            )
    listener = _Subscribers()
    server = foxglove.start_server(
        name="rhtl replay",
        host=host,
        port=port,
        context=ctx,
        server_listener=listener,
        message_backlog_size=min(MAX_BACKLOG, len(msgs) + 1024),  # a replay is not live
    )
    try:
        if out is not None:
            print(
                f"rhtl replay: Foxglove live on ws://{host}:{server.port} "
                f"({len(msgs)} messages, {len(channels)} channels); waiting for a client",
                file=out,
                flush=True,
            )
        listener.wait_settled(len(channels), wait_client_s, SUBSCRIBE_QUIET_S)
        if not msgs:
            return 0
        t0_log, t0_wall = msgs[0].log_time, time.monotonic()
        for m in msgs:
            due = t0_wall + (m.log_time - t0_log) * 1e-9 / speed
            delay = due - time.monotonic()
            if delay > 0:
                time.sleep(delay)  # pacing to the recording's own clock, not a readiness wait
            channels[m.topic].log(m.data, log_time=m.log_time)
        listener.none_left.wait(linger_s)
        return len(msgs)
    finally:
        server.stop()
