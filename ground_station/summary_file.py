"""``DIR/summary.json``: written atomically, and rewritten periodically during a run.

Design decisions:

* Every write goes to ``summary.json.tmp`` and is renamed over ``summary.json``
  (``os.replace``), so a run killed mid-write leaves the previous complete summary, never a
  half file.
* :class:`PeriodicSummary` rewrites the summary every ``every_wall_s`` while the run
  flies, with ``status`` ``"running"``: a run killed with ``kill -9`` leaves a summary of
  what it had flown that does not say ``ok``. The final summary replaces it at the end.
  Its thread catches and logs everything (counted in ``errors``): a summary that cannot be
  built must not stop the flight.
"""

from __future__ import annotations

import json
import logging
import os
import threading
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

log = logging.getLogger(__name__)

SUMMARY_NAME = "summary.json"
RUNNING = "running"


def write_summary(path: Path, doc: Mapping[str, Any]) -> None:
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(doc, indent=2) + "\n")
    os.replace(tmp, path)


class PeriodicSummary:
    """Calls ``build()`` every ``every_wall_s`` and writes what it returns to ``path``."""

    def __init__(
        self, path: Path, build: Callable[[], Mapping[str, Any]], every_wall_s: float = 2.0
    ) -> None:
        self.path = path
        self.build = build
        self.every_wall_s = every_wall_s
        self.writes = 0
        self.errors = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._loop, name="summary-writer", daemon=True)

    def start(self) -> PeriodicSummary:
        self._thread.start()
        return self

    def _loop(self) -> None:
        while not self._stop.wait(self.every_wall_s):
            try:
                write_summary(self.path, self.build())
                self.writes += 1
            except Exception as exc:  # never the end of the flight
                self.errors += 1
                log.warning("periodic summary: %s", exc)

    def stop(self) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout=5.0)
