"""A Foxglove WebSocket client written from the protocol specification (foxglove/ws-protocol
``docs/spec.md``) and RFC 6455, on a plain socket: no WebSocket library and nothing of the
SDK, so it checks the server from the outside as Foxglove does.

Handshake (RFC 6455 §4.1: ``Sec-WebSocket-Key``, the server's ``Sec-WebSocket-Accept`` =
base64(SHA-1(key + GUID)), the subprotocol the server selected); frames (§5.2: FIN, opcode,
masked client payloads, 7/16/64-bit lengths, ping answered with pong, continuation frames
joined); the protocol's ``serverInfo``, ``advertise`` (channels with their schema),
``subscribe`` and binary *Message Data* (opcode 0x01, uint32 subscription id, uint64 log
time ns, little endian, then the payload).
"""

from __future__ import annotations

import base64
import contextlib
import hashlib
import json
import os
import socket
import struct
import time
from dataclasses import dataclass, field
from typing import Any

GUID = "258EAFA5-E914-47DA-95CA-C5AB0DC85B11"


class HandshakeRefused(ConnectionError):
    pass


@dataclass
class Advertised:
    id: int
    topic: str
    encoding: str
    schema_name: str
    schema_encoding: str
    schema: bytes  # decoded: base64 for binary schema encodings, UTF-8 text otherwise


@dataclass
class FoxgloveWsClient:
    host: str
    port: int
    subprotocol: str = "foxglove.websocket.v1"
    timeout_s: float = 10.0
    sock: socket.socket | None = None
    selected_subprotocol: str | None = None
    server_info: dict[str, Any] | None = None
    channels: dict[int, Advertised] = field(default_factory=dict)
    _buf: bytearray = field(default_factory=bytearray)
    _pos: int = 0
    _subs: dict[int, int] = field(default_factory=dict)  # subscription id -> channel id

    # -- RFC 6455
    def connect(self) -> None:
        s = socket.create_connection((self.host, self.port), timeout=self.timeout_s)
        key = base64.b64encode(os.urandom(16)).decode()
        req = (
            "GET / HTTP/1.1\r\n"
            f"Host: {self.host}:{self.port}\r\n"
            "Upgrade: websocket\r\nConnection: Upgrade\r\n"
            f"Sec-WebSocket-Key: {key}\r\nSec-WebSocket-Version: 13\r\n"
            f"Sec-WebSocket-Protocol: {self.subprotocol}\r\n\r\n"
        )
        s.sendall(req.encode())
        head = b""
        while b"\r\n\r\n" not in head:
            chunk = s.recv(4096)
            if not chunk:
                raise HandshakeRefused(f"connection closed during the handshake: {head!r}")
            head += chunk
        head, rest = head.split(b"\r\n\r\n", 1)
        self._buf, self._pos = bytearray(rest), 0
        lines = head.decode("latin-1").split("\r\n")
        if " 101 " not in lines[0] + " ":
            s.close()
            raise HandshakeRefused(lines[0])
        headers = {k.strip().lower(): v.strip() for k, v in (ln.split(":", 1) for ln in lines[1:])}
        want = base64.b64encode(hashlib.sha1((key + GUID).encode()).digest()).decode()
        if headers.get("sec-websocket-accept") != want:
            raise HandshakeRefused("bad Sec-WebSocket-Accept")
        self.selected_subprotocol = headers.get("sec-websocket-protocol")
        self.sock = s

    def _recv_exact(self, n: int) -> bytes:
        assert self.sock is not None
        while len(self._buf) - self._pos < n:
            chunk = self.sock.recv(1 << 20)
            if not chunk:
                raise ConnectionError("server closed the connection")
            if self._pos > 1 << 20:  # compact now and then, never per frame
                del self._buf[: self._pos]
                self._pos = 0
            self._buf += chunk
        out = bytes(self._buf[self._pos : self._pos + n])
        self._pos += n
        return out

    def _send_frame(self, opcode: int, payload: bytes) -> None:
        assert self.sock is not None
        mask = os.urandom(4)
        n = len(payload)
        if n < 126:
            head = struct.pack("!BB", 0x80 | opcode, 0x80 | n)
        elif n < 1 << 16:
            head = struct.pack("!BBH", 0x80 | opcode, 0x80 | 126, n)
        else:
            head = struct.pack("!BBQ", 0x80 | opcode, 0x80 | 127, n)
        masked = bytes(b ^ mask[i % 4] for i, b in enumerate(payload))
        self.sock.sendall(head + mask + masked)

    def _frame(self) -> tuple[int, bytes]:
        """One whole message (continuations joined); answers pings."""
        opcode0, parts = None, []
        while True:
            b0, b1 = self._recv_exact(2)
            fin, opcode = b0 & 0x80, b0 & 0x0F
            n = b1 & 0x7F
            if n == 126:
                (n,) = struct.unpack("!H", self._recv_exact(2))
            elif n == 127:
                (n,) = struct.unpack("!Q", self._recv_exact(8))
            mask = self._recv_exact(4) if b1 & 0x80 else None
            data = self._recv_exact(n)
            if mask:
                data = bytes(b ^ mask[i % 4] for i, b in enumerate(data))
            if opcode == 0x9:
                self._send_frame(0xA, data)
                continue
            if opcode == 0xA:
                continue
            if opcode == 0x8:
                raise ConnectionError(f"server closed: {data!r}")
            if opcode != 0:
                opcode0 = opcode
            parts.append(data)
            if fin:
                assert opcode0 is not None
                return opcode0, b"".join(parts)

    # -- the Foxglove protocol
    def send_json(self, doc: dict[str, Any]) -> None:
        self._send_frame(0x1, json.dumps(doc).encode())

    def subscribe(self, channel_ids: list[int]) -> dict[int, int]:
        subs = []
        for cid in channel_ids:
            sid = len(self._subs) + 1
            self._subs[sid] = cid
            subs.append({"id": sid, "channelId": cid})
        self.send_json({"op": "subscribe", "subscriptions": subs})
        return dict(self._subs)

    def _on_text(self, doc: dict[str, Any]) -> None:
        if doc.get("op") == "serverInfo":
            self.server_info = doc
        elif doc.get("op") == "advertise":
            for ch in doc["channels"]:
                enc = ch.get("schemaEncoding", "")
                raw = ch.get("schema", "")
                schema = (
                    base64.b64decode(raw) if enc in ("protobuf", "flatbuffer") else raw.encode()
                )
                self.channels[ch["id"]] = Advertised(
                    ch["id"], ch["topic"], ch["encoding"], ch.get("schemaName", ""), enc, schema
                )
        elif doc.get("op") == "unadvertise":
            for cid in doc.get("channelIds", []):
                self.channels.pop(cid, None)

    def pump(self, until: Any, timeout_s: float) -> list[tuple[int, int, bytes]]:
        """Read until ``until(messages)`` is true; returns (channel id, log time ns, payload)
        of every Message Data received."""
        assert self.sock is not None
        got: list[tuple[int, int, bytes]] = []
        deadline = time.monotonic() + timeout_s
        while not until(got):
            if time.monotonic() > deadline:
                raise TimeoutError(f"no match within {timeout_s} s ({len(got)} messages)")
            self.sock.settimeout(max(0.05, deadline - time.monotonic()))
            opcode, data = self._frame()
            if opcode == 0x1:
                self._on_text(json.loads(data))
            elif opcode == 0x2 and data[:1] == b"\x01":
                sid, log_ns = struct.unpack_from("<IQ", data, 1)
                got.append((self._subs.get(sid, -1), log_ns, data[13:]))
        return got

    def close(self) -> None:
        if self.sock is not None:
            with contextlib.suppress(OSError):
                self._send_frame(0x8, struct.pack("!H", 1000))
            self.sock.close()
            self.sock = None


def protobuf_decoder(ch: Advertised):
    """A decoder for a channel from its advertised FileDescriptorSet (protobuf's own
    dynamic messages, as Foxglove builds them)."""
    from google.protobuf.descriptor_pb2 import FileDescriptorSet
    from google.protobuf.descriptor_pool import DescriptorPool
    from google.protobuf.message_factory import GetMessageClass

    pool = DescriptorPool()
    for fd in FileDescriptorSet.FromString(ch.schema).file:
        pool.Add(fd)
    cls = GetMessageClass(pool.FindMessageTypeByName(ch.schema_name))
    return cls.FromString
