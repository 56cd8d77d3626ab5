"""The messages between the planner (``rhtl run``) and the flight interface (``rhtl onboard``).

* :class:`FlightCommand` (planner → onboard, :func:`rhtl.keys.planner_decision`): the
  planner's id, a sequence number, what to do (``take_off``, ``move``, ``land``), the next
  cell and the target cell the planner is heading for. The planner resends it until the
  onboard state acknowledges its sequence number; the onboard process ignores a sequence
  number it has seen (duplicate) or one older than the last it took (stale), and commands
  from any planner other than the first one it heard.
* :class:`PlannerHeartbeat` (planner → onboard, :func:`rhtl.keys.planner_heartbeat`): the
  planner is alive while it thinks or hovers. Silence (no command, no heartbeat) makes the
  onboard process hold the cell it is in, then land.
* :class:`OnboardState` (onboard → planner, :func:`rhtl.keys.onboard_state`, 10 Hz of the
  mission clock): safety state, cell, the last sequence number taken and finished, the abort
  reason if any, and (once a second and after landing) the flight statistics. It doubles as
  the onboard heartbeat: silence means the flight interface is lost.
* :class:`Arrival` (onboard → planner, :func:`rhtl.keys.onboard_arrival`): the cell
  reached, the clock time, the command's sequence number.

All are UTF-8 JSON (a few per second); ``from_bytes`` validates every field and raises
:class:`rhtl.messages.MessageError` for anything else, since input from the network is
hostile. ``sent_mono_s`` is the sender's ``time.monotonic()``: comparable across processes
on one Linux host only (``CLOCK_MONOTONIC`` is system-wide), used for latency figures.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Literal, cast

from rhtl.grid import Cell
from rhtl.messages import (
    MAX_TIME_S,
    MessageError,
    json_bytes,
    json_int,
    json_number,
    json_object,
)

CommandKind = Literal["take_off", "move", "land"]
COMMAND_KINDS: tuple[CommandKind, ...] = ("take_off", "move", "land")
MAX_ID_LEN = 64
# the flight interface's safety states (onboard.safety.State's values; a test keeps the two equal)
ONBOARD_STATES = (
    "disarmed", "arming", "taking_off", "flying", "holding", "landing", "landed", "emergency",
)  # fmt: skip


def _loads(data: bytes, what: str) -> dict[str, Any]:
    return json_object(data, what)


def _dumps(doc: dict[str, Any]) -> bytes:
    return json_bytes(doc)


def _int(doc: dict[str, Any], name: str, what: str, lo: int = 0) -> int:
    return json_int(doc.get(name), f"{what}: field {name!r}", lo, 2**53 - 1)


def _float(doc: dict[str, Any], name: str, what: str) -> float:
    """A time (mission ``t_s`` or a sender's ``sent_mono_s``): finite, within ±MAX_TIME_S."""
    return json_number(doc.get(name), f"{what}: field {name!r}", -MAX_TIME_S, MAX_TIME_S)


def _str(doc: dict[str, Any], name: str, what: str, optional: bool = False) -> str | None:
    v = doc.get(name)
    if v is None and optional:
        return None
    if not isinstance(v, str) or len(v) > (MAX_ID_LEN if name.endswith("id") else 1000):
        raise MessageError(f"{what}: field {name!r} expected a short string, got {v!r:.80}")
    return v


def _cell(doc: dict[str, Any], name: str, what: str, optional: bool = True) -> Cell | None:
    v = doc.get(name)
    if v is None and optional:
        return None
    if (
        not isinstance(v, list)
        or len(v) != 2
        or not all(isinstance(c, int) and not isinstance(c, bool) and 0 <= c < 10_000 for c in v)
    ):
        raise MessageError(f"{what}: field {name!r} expected a cell [x, y], got {v!r:.80}")
    return (v[0], v[1])


def _cell_json(c: Cell | None) -> list[int] | None:
    return None if c is None else [int(c[0]), int(c[1])]


@dataclass(frozen=True)
class FlightCommand:
    planner_id: str
    seq: int
    kind: CommandKind
    next_cell: Cell | None = None  # ``move``: the adjacent cell to fly to
    target_cell: Cell | None = None  # where the planner is heading (monitoring)
    sent_mono_s: float = 0.0

    def __post_init__(self) -> None:
        if self.kind == "move" and self.next_cell is None:
            raise MessageError("flight command: a move needs next_cell")

    def to_bytes(self) -> bytes:
        return _dumps({
            "planner_id": self.planner_id, "seq": self.seq, "kind": self.kind,
            "next_cell": _cell_json(self.next_cell), "target_cell": _cell_json(self.target_cell),
            "sent_mono_s": self.sent_mono_s,
        })  # fmt: skip

    @classmethod
    def from_bytes(cls, data: bytes) -> FlightCommand:
        w = "flight command"
        doc = _loads(data, w)
        kind = doc.get("kind")
        if kind not in COMMAND_KINDS:
            raise MessageError(
                f"{w}: field 'kind' expected one of {list(COMMAND_KINDS)}, got {kind!r:.40}"
            )
        return cls(
            planner_id=cast(str, _str(doc, "planner_id", w)), seq=_int(doc, "seq", w, 1),
            kind=cast(CommandKind, kind), next_cell=_cell(doc, "next_cell", w),
            target_cell=_cell(doc, "target_cell", w), sent_mono_s=_float(doc, "sent_mono_s", w),
        )  # fmt: skip


@dataclass(frozen=True)
class PlannerHeartbeat:
    planner_id: str
    last_seq: int
    sent_mono_s: float

    def to_bytes(self) -> bytes:
        return _dumps(
            {
                "planner_id": self.planner_id,
                "last_seq": self.last_seq,
                "sent_mono_s": self.sent_mono_s,
            }
        )

    @classmethod
    def from_bytes(cls, data: bytes) -> PlannerHeartbeat:
        w = "planner heartbeat"
        doc = _loads(data, w)
        return cls(
            cast(str, _str(doc, "planner_id", w)), _int(doc, "last_seq", w),
            _float(doc, "sent_mono_s", w),
        )  # fmt: skip


@dataclass(frozen=True)
class OnboardState:
    t_s: float
    state: str  # onboard.safety.State value
    cell: Cell | None
    acked_seq: int  # the last command taken (0: none)
    done_seq: int  # the last command finished (its arrival published)
    planner_id: str | None
    aborted: str | None = None  # why the flight ended early, once it has
    ready: bool = True  # connected to the autopilot, motion capture arriving
    stats: dict[str, Any] | None = field(default=None, compare=False)

    def to_bytes(self) -> bytes:
        return _dumps({
            "t_s": self.t_s, "state": self.state, "cell": _cell_json(self.cell),
            "acked_seq": self.acked_seq, "done_seq": self.done_seq, "planner_id": self.planner_id,
            "aborted": self.aborted, "ready": self.ready, "stats": self.stats,
        })  # fmt: skip

    @classmethod
    def from_bytes(cls, data: bytes) -> OnboardState:
        w = "onboard state"
        doc = _loads(data, w)
        stats = doc.get("stats")
        if stats is not None and not isinstance(stats, dict):
            raise MessageError(f"{w}: field 'stats' expected an object")
        ready = doc.get("ready", True)
        if not isinstance(ready, bool):
            raise MessageError(f"{w}: field 'ready' expected true or false")
        state = doc.get("state")
        if state not in ONBOARD_STATES:
            raise MessageError(
                f"{w}: field 'state' expected one of {list(ONBOARD_STATES)}, got {state!r:.40}"
            )
        return cls(
            t_s=_float(doc, "t_s", w), state=cast(str, state),
            cell=_cell(doc, "cell", w), acked_seq=_int(doc, "acked_seq", w),
            done_seq=_int(doc, "done_seq", w), planner_id=_str(doc, "planner_id", w, optional=True),
            aborted=_str(doc, "aborted", w, optional=True), ready=ready, stats=stats,
        )  # fmt: skip


@dataclass(frozen=True)
class Arrival:
    seq: int
    cell: Cell
    t_s: float

    def to_bytes(self) -> bytes:
        return _dumps({"seq": self.seq, "cell": _cell_json(self.cell), "t_s": self.t_s})

    @classmethod
    def from_bytes(cls, data: bytes) -> Arrival:
        w = "arrival"
        doc = _loads(data, w)
        cell = _cell(doc, "cell", w, optional=False)
        assert cell is not None
        return cls(_int(doc, "seq", w, 1), cell, _float(doc, "t_s", w))
