"""One publisher per stream: lock on to the first zenoh publisher of a key, refuse the rest.

zenoh delivers every ``put`` on a key to every subscriber, whoever published it; a forged
pose stream (+0.6 m) from a second process held a vehicle in an unsafe cell for 19 s
(issue 14). Authentication (``rhtl security init``: TLS and access rules) keeps strangers
off the key; this is the second line, for the case where a permitted process misbehaves
or two bridges run at once.

* Publishers of a locked stream put with ``source_info`` = (their publisher's entity id,
  the message's sequence number) — :func:`put_with_source` — so a subscriber can tell them
  apart (zenoh's ``Sample.source_info.source_id``: session id + entity id).
* :class:`PublisherLock` locks on to the first sample's source (or "anonymous", when the
  publisher set none) and refuses samples from any other source, counting them; the first
  sample from another source is reported once through ``on_second_publisher`` (the flight
  interface makes it a ``mocap_fault``: hold, then land). Sources are remembered in a
  bounded table.
"""

from __future__ import annotations

import collections
import logging
import threading
from collections.abc import Callable
from typing import Any

log = logging.getLogger(__name__)

ANONYMOUS = "anonymous"
MAX_SOURCES = 16


def publisher_id(sample: Any) -> str:
    """The publishing entity of a zenoh sample ("anonymous" without source info)."""
    info = getattr(sample, "source_info", None)
    sid = getattr(info, "source_id", None) if info is not None else None
    return ANONYMOUS if sid is None else str(sid)


def put_with_source(publisher: Any, payload: bytes, seq: int) -> None:
    """``publisher.put`` with this publisher as the source (falls back to a plain put on a
    zenoh without ``SourceInfo``)."""
    try:
        import zenoh

        info = zenoh.SourceInfo(publisher.id, int(seq) & 0xFFFFFFFF)
    except (ImportError, AttributeError, TypeError, ValueError):
        publisher.put(payload)
        return
    publisher.put(payload, source_info=info)


class PublisherLock:
    """Admits samples from the first publisher seen on a key only."""

    def __init__(self, what: str, on_second_publisher: Callable[[str], None] | None = None):
        self.what = what
        self.on_second_publisher = on_second_publisher
        self.locked: str | None = None
        self.refused = 0
        self.others: collections.OrderedDict[str, int] = collections.OrderedDict()
        self._lock = threading.Lock()

    def admit(self, sample: Any) -> bool:
        pid = publisher_id(sample)
        with self._lock:
            if self.locked is None:
                self.locked = pid
                return True
            if pid == self.locked:
                return True
            self.refused += 1
            first = pid not in self.others
            self.others[pid] = self.others.pop(pid, 0) + 1
            while len(self.others) > MAX_SOURCES:
                self.others.popitem(last=False)
        if first:
            why = (
                f"a second publisher on {self.what} ({pid}; locked on to {self.locked}): "
                "its samples are refused"
            )
            log.error(why)
            if self.on_second_publisher is not None:
                try:
                    self.on_second_publisher(why)
                except Exception:
                    log.exception("second-publisher handler")
        return False
