"""What ``rhtl run`` shows a person while it flies, and the few lines it leaves at the end.

Design decisions:

* On a terminal (``stream.isatty()``) a status block of at most ``width`` (80) columns is
  redrawn in place (ANSI: cursor up, erase line), at most ``redraw_s`` apart: the phase
  (starting, connecting, arming, take-off, flying, holding, landing, landed), mission time,
  the cell and the target, served counts by request, planner figures (last, p50, max ms),
  setpoint figures (rate over the last second of mission time, mode, speed) and failsafes.
  Not on a terminal, plain lines: one a phase change, one a decision, one a failsafe, each
  within ``width`` columns.
* The phase comes from the flight interface's own reports (``flight/status`` transitions,
  :mod:`onboard.safety` states), so the block is the same whether the flight interface runs
  in this process or in its own; setpoint figures from ``flight/setpoint``. Both are
  validated by :func:`ground_station.recording.decode_flight_doc`; garbage is ignored.
* The end is a short human summary (:func:`summary_lines`); the JSON lives in
  ``summary.json`` (``--json`` prints it on stdout).
"""

from __future__ import annotations

import threading
import time
from collections import Counter, deque
from collections.abc import Callable, Mapping
from typing import Any, TextIO

from rhtl import keys

PHASES = {
    "disarmed": "disarmed",
    "arming": "arming",
    "taking_off": "take-off",
    "flying": "flying",
    "holding": "holding",
    "landing": "landing",
    "landed": "landed",
    "emergency": "EMERGENCY",
}


def _fit(text: str, width: int) -> str:
    return text if len(text) <= width else text[: width - 1] + "…"


def _cell(c: Any) -> str:
    return "-" if not c else f"({c[0]},{c[1]})"


def _counts(served: Counter[str]) -> str:
    return " ".join(f"{r} {n}" for r, n in served.items()) or "none yet"


class RunConsole:
    """Feed with :meth:`phase`, :meth:`decision`, :meth:`on_status`, :meth:`on_setpoint`;
    thread-safe (zenoh callbacks and the runner call it)."""

    def __init__(
        self,
        stream: TextIO,
        *,
        tty: bool | None = None,
        width: int = 80,
        redraw_s: float = 0.2,
        wall: Callable[[], float] = time.monotonic,
    ) -> None:
        self.stream = stream
        self.tty = stream.isatty() if tty is None else tty
        self.width = width
        self.redraw_s = redraw_s
        self.wall = wall
        self._lock = threading.Lock()
        self._phase = "starting"
        self._detail = ""
        self._t_s: float | None = None
        self._cell: Any = None
        self._target: Any = None
        self._next: Any = None
        self._decisions = 0
        self._served: Counter[str] = Counter()
        self._plan_ms: list[float] = []
        self._setpoint_t: deque[float] = deque(maxlen=400)
        self._setpoint: dict[str, Any] = {}
        self._failsafes: list[str] = []
        self._drawn = 0
        self._last_draw = -1e9
        self._closed = False

    # -- inputs
    def phase(self, name: str, detail: str = "") -> None:
        with self._lock:
            if name == self._phase and detail == self._detail:
                return
            self._phase, self._detail = name, detail
            if not self.tty:
                self._line(f"{name}" + (f": {detail}" if detail else ""))
        self._draw(force=True)

    def decision(self, doc: Mapping[str, Any], t_rel_s: float | None = None) -> None:
        with self._lock:
            self._decisions += 1
            self._t_s = t_rel_s if t_rel_s is not None else doc.get("t_s")
            self._cell, self._next = doc.get("input_cell"), doc.get("next_cell")
            self._target = doc.get("target_cell")
            self._served.update(doc.get("serviced", []))
            if isinstance(doc.get("plan_ms"), int | float):
                self._plan_ms.append(float(doc["plan_ms"]))
            if not self.tty:
                t = f"{self._t_s:6.1f}s " if isinstance(self._t_s, int | float) else ""
                served = ",".join(doc.get("serviced", []))
                status = doc.get("status", "ok")
                self._line(
                    f"{t}step {doc.get('step', '?')} {_cell(self._cell)}->{_cell(self._next)} "
                    f"target {_cell(self._target)}"
                    + (f" served {served}" if served else "")
                    + ("" if status == "ok" else f" {status.upper()}: {doc.get('reason', '')}")
                )
        self._draw()

    def on_status(self, doc: Mapping[str, Any]) -> None:
        if isinstance(doc.get("transition"), dict):
            to = str(doc["transition"].get("to", ""))
            self.phase(PHASES.get(to, to), str(doc["transition"].get("reason", "")))
        elif isinstance(doc.get("failsafe"), dict):
            fs = doc["failsafe"]
            text = f"{fs.get('kind', 'failsafe')}: {fs.get('reason', fs.get('detail', ''))}"
            with self._lock:
                self._failsafes.append(text)
                if not self.tty:
                    self._line(f"FAILSAFE {text}")
            self._draw(force=True)

    def on_setpoint(self, doc: Mapping[str, Any]) -> None:
        with self._lock:
            t = float(doc["t_s"])
            self._setpoint_t.append(t)
            self._setpoint = dict(doc)
        self._draw()

    def zenoh_listeners(
        self, vehicle: str = keys.DEFAULT_VEHICLE
    ) -> dict[str, Callable[[Any], None]]:
        """Subscribers' callbacks for ``flight/status`` and ``flight/setpoint`` (key → cb)."""
        from ground_station.recording import SETPOINT_TOPIC, STATUS_TOPIC, decode_flight_doc
        from rhtl.messages import MessageError

        def cb(topic: str, fn: Callable[[Mapping[str, Any]], None]) -> Callable[[Any], None]:
            def on(sample: Any) -> None:
                try:
                    fn(decode_flight_doc(sample.payload.to_bytes(), topic))
                except (MessageError, ValueError, KeyError):
                    return

            return on

        return {
            keys.flight_status(vehicle): cb(STATUS_TOPIC, self.on_status),
            keys.flight_setpoint(vehicle): cb(SETPOINT_TOPIC, self.on_setpoint),
        }

    # -- output
    def _line(self, text: str) -> None:
        print(_fit(text, self.width), file=self.stream, flush=True)

    def block(self) -> list[str]:
        """The status block's lines (each within ``width``)."""
        with self._lock:
            t = f"{self._t_s:7.1f} s" if isinstance(self._t_s, int | float) else "     - s"
            head = f"rhtl run  {self._phase:<10} {t}" + (
                f"  {self._detail}" if self._detail else ""
            )
            rate = ""
            if len(self._setpoint_t) > 1:
                last = self._setpoint_t[-1]
                n = sum(1 for x in self._setpoint_t if x > last - 1.0)
                rate = f"{n} Hz"
            sp = self._setpoint
            v = sp.get("vel_ned_mps")
            speed = (
                f"{sum(c * c for c in v) ** 0.5:.2f} m/s"
                if isinstance(v, list) and all(isinstance(c, int | float) for c in v)
                else "-"
            )
            pm = sorted(self._plan_ms)
            planner = (
                f"last {self._plan_ms[-1]:.1f}  p50 {pm[len(pm) // 2]:.1f}  max {pm[-1]:.1f} ms"
                if pm
                else "-"
            )
            fs = f"{len(self._failsafes)}" + (
                f" (last {self._failsafes[-1]})" if self._failsafes else ""
            )
            lines = [
                head,
                f"  cell {_cell(self._cell)} -> {_cell(self._next)}  target {_cell(self._target)}"
                f"  decisions {self._decisions}",
                f"  served   {_counts(self._served)}",
                f"  planner  {planner}",
                f"  setpoint {rate or '-'}  {sp.get('mode', '-')}  {speed}",
                f"  failsafe {fs}",
            ]
        return [_fit(x, self.width) for x in lines]

    def _draw(self, force: bool = False) -> None:
        if not self.tty or self._closed:
            return
        now = self.wall()
        if not force and now - self._last_draw < self.redraw_s:
            return
        self._last_draw = now
        lines = self.block()
        out = (f"\x1b[{self._drawn}F" if self._drawn else "") + "".join(
            f"\x1b[2K{x}\n" for x in lines
        )
        with self._lock:
            self._drawn = len(lines)
            self.stream.write(out)
            self.stream.flush()

    def close(self) -> None:
        """Leave the last block on screen and stop redrawing."""
        self._draw(force=True)
        self._closed = True


def summary_lines(summary: Mapping[str, Any], run_dir: str, width: int = 80) -> list[str]:
    """The short human summary printed at the end of a run."""
    served = Counter(s["request"] for s in summary.get("served", []))
    pm = summary.get("planner_ms") or {}
    flight = summary.get("flight_s")
    mind = summary.get("min_distance_to_avoid_m")
    fs = summary.get("failsafes") or []
    kinds = Counter(f.get("kind", "?") if isinstance(f, dict) else str(f) for f in fs)
    lines = [
        f"rhtl run: {summary.get('status')}"
        + (f" ({summary.get('reason')})" if summary.get("reason") else "")
        + (f", {flight:.1f} s of flight" if isinstance(flight, int | float) else "")
        + f", {summary.get('decisions', 0)} decisions",
        f"  served    {_counts(served)}",
        f"  safety    {len(summary.get('violations', []))} violations"
        + (f", closest {mind:.2f} m to an avoided cell" if isinstance(mind, int | float) else ""),
        "  failsafes " + (", ".join(f"{k} {n}" for k, n in kinds.items()) or "none"),
        f"  planner   p50 {pm.get('p50')} ms, max {pm.get('max')} ms;"
        f" setpoints {summary.get('setpoint_hz')} Hz",
        f"  recorded  {run_dir}/ (summary.json, run.mcap)",
    ]
    return [_fit(x, width) for x in lines]
