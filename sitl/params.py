"""The emulated autopilot's parameters: firmware defaults, reboot-required values, files.

Design decisions:

* Every parameter starts at the firmware's default (each dialect cites the ``module.yaml``
  / ``@Param`` table it takes them from), so a SITL that was not given a parameter set
  behaves like a vehicle fresh out of the box, and a test that forgets a parameter fails the
  way a real vehicle would.
* A parameter marked ``reboot_required`` (PX4's ``reboot_required: true``, ArduPilot's
  ``@RebootRequired: True``) has a *stored* value (what PARAM_VALUE reports and PARAM_SET
  changes) and an *active* value (what the emulated firmware uses); the two meet at boot and
  at MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN, as on the vehicle.
* ``int_bytewise``: INT32 values travel as their bytes in PARAM_VALUE's float field (PX4,
  MAVLink's PARAM_ENCODE_BYTEWISE); otherwise they are cast to float (ArduPilot,
  PARAM_ENCODE_C_CAST).
* Parameter files (``--params FILE``) are what a lab loads onto a vehicle once: one
  assignment a line in any of the common spellings — ``NAME VALUE`` / ``NAME,VALUE``
  (ArduPilot ``.parm``, MAVProxy ``param save``), ``param set NAME VALUE`` /
  ``param set-default NAME VALUE`` (PX4 airframe files), or QGroundControl's tab-separated
  ``SYSID COMPID NAME VALUE TYPE``; ``#`` starts a comment. An unknown name or a bad value is
  a :class:`ParamFileError` naming the file, the line and what was expected.
"""

from __future__ import annotations

import math
import re
import struct
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from pathlib import Path

from pymavlink.dialects.v20 import common as mavlink

from rhtl.mission_file import read_text_at_most
from sitl.errors import SitlError

MAX_PARAM_FILE_BYTES = 1 << 20  # a full PX4 parameter dump is tens of kB; /dev/zero is refused


class ParamFileError(SitlError, ValueError):
    """A parameter file or ``--param`` assignment that cannot be applied (one line)."""


@dataclass
class Param:
    name: str
    default: float
    is_int: bool = False
    minimum: float = -math.inf
    maximum: float = math.inf
    reboot_required: bool = False
    on_set: Callable[[float], None] | None = None  # called with the new *active* value

    def __post_init__(self) -> None:
        self.stored = float(self.default)
        self.active = float(self.default)


class ParamTable:
    """An ordered parameter set with stored and active values."""

    def __init__(self, params: Iterable[Param], int_bytewise: bool) -> None:
        self._params = {p.name: p for p in params}
        self._order = list(self._params)
        self.int_bytewise = int_bytewise
        self.on_change: Callable[[], None] | None = None  # after any active value changed

    def __len__(self) -> int:
        return len(self._order)

    def __contains__(self, name: str) -> bool:
        return name in self._params

    def names(self) -> list[str]:
        return list(self._order)

    def get(self, name: str) -> Param | None:
        return self._params.get(name)

    def index(self, name: str) -> int:
        return self._order.index(name)

    def by_index(self, i: int) -> Param | None:
        return self._params[self._order[i]] if 0 <= i < len(self._order) else None

    def value(self, name: str) -> float:
        """The value the firmware acts on (the active one)."""
        return self._params[name].active

    def int_value(self, name: str) -> int:
        return round(self._params[name].active)

    def pending_reboot(self) -> list[str]:
        """Reboot-required parameters whose stored value is not active yet."""
        return [p.name for p in self._params.values() if p.reboot_required and p.stored != p.active]

    def reboot(self) -> None:
        """Boot: every stored value becomes active."""
        for p in self._params.values():
            if p.active != p.stored:
                p.active = p.stored
                if p.on_set is not None:
                    p.on_set(p.active)
        if self.on_change is not None:
            self.on_change()

    def set(self, name: str, value: float, *, at_boot: bool = False) -> Param | None:
        """Store ``value`` (clamped to the parameter's range); it becomes active now unless
        the parameter needs a reboot (``at_boot``: this *is* the boot)."""
        p = self._params.get(name)
        if p is None or not math.isfinite(value):
            return p
        v = float(round(value)) if p.is_int else float(value)
        p.stored = min(max(v, p.minimum), p.maximum)
        if at_boot or not p.reboot_required:
            p.active = p.stored
            if p.on_set is not None:
                p.on_set(p.active)
            if self.on_change is not None:
                self.on_change()
        return p

    def encode(self, p: Param) -> tuple[float, int]:
        """(param_value field, MAV_PARAM_TYPE) of the stored value."""
        if not p.is_int:
            return float(p.stored), mavlink.MAV_PARAM_TYPE_REAL32
        if self.int_bytewise:
            raw = struct.unpack("<f", struct.pack("<i", int(p.stored)))[0]
            return raw, mavlink.MAV_PARAM_TYPE_INT32
        return float(int(p.stored)), mavlink.MAV_PARAM_TYPE_INT32

    def set_from_wire(self, name: str, raw: float, param_type: int) -> Param | None:
        p = self._params.get(name)
        if p is None:
            return None
        int_types = (mavlink.MAV_PARAM_TYPE_INT32, mavlink.MAV_PARAM_TYPE_UINT32)
        if p.is_int and self.int_bytewise and param_type in int_types:
            value = float(struct.unpack("<i", struct.pack("<f", raw))[0])
        else:
            value = float(raw)
        return self.set(name, value)


# ----------------------------------------------------------------------------- files

_QGC_RE = re.compile(r"^\d+\s+\d+\s+(\S+)\s+(\S+)\s+\d+$")


def parse_assignment(line: str) -> tuple[str, str] | None:
    """(name, value text) of one parameter-file line, None for a blank or comment line;
    raises ValueError for anything else."""
    text = line.split("#", 1)[0].strip()
    if not text:
        return None
    m = _QGC_RE.match(text)
    if m:
        return m.group(1), m.group(2)
    words = text.replace(",", " ").split()
    if words[:2] in (["param", "set"], ["param", "set-default"]):
        words = words[2:]
    if len(words) != 2:
        raise ValueError(
            "expected NAME VALUE, NAME,VALUE, 'param set NAME VALUE' or QGroundControl's "
            "SYSID COMPID NAME VALUE TYPE"
        )
    return words[0], words[1]


def _number(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise ValueError(f"value {text!r} is not a number") from None
    if not math.isfinite(v):
        raise ValueError(f"value {text!r} is not finite")
    return v


def load_assignments(
    table: ParamTable, lines: Iterable[tuple[str, int, str]]
) -> list[tuple[str, float]]:
    """Apply ``(source, line number, text)`` lines to ``table`` at boot (active at once).
    Returns what was set; raises :class:`ParamFileError` naming the source and line."""
    applied: list[tuple[str, float]] = []
    for source, lineno, text in lines:
        where = f"{source}:{lineno}" if lineno else source
        try:
            parsed = parse_assignment(text)
            if parsed is None:
                continue
            name, value_text = parsed
            value = _number(value_text)
        except ValueError as exc:
            raise ParamFileError(f"{where}: {exc}") from None
        p = table.get(name)
        if p is None:
            raise ParamFileError(f"{where}: unknown parameter {name!r} for this autopilot")
        if not p.minimum <= value <= p.maximum:
            raise ParamFileError(
                f"{where}: {name} = {value:g} is outside {p.minimum:g}..{p.maximum:g}"
            )
        if p.is_int and value != round(value):
            raise ParamFileError(f"{where}: {name} is an integer parameter, got {value:g}")
        table.set(name, value, at_boot=True)
        applied.append((name, value))
    return applied


def read_param_file(path: str | Path) -> list[tuple[str, int, str]]:
    """The numbered lines of a parameter file; raises :class:`ParamFileError`."""
    p = Path(path)
    try:
        text = read_text_at_most(p, MAX_PARAM_FILE_BYTES)
    except UnicodeDecodeError as exc:
        raise ParamFileError(f"--params {p}: not UTF-8 text ({exc.reason})") from None
    except OSError as exc:
        raise ParamFileError(f"--params {p}: cannot read ({exc.strerror or exc})") from None
    return [(str(p), i, line) for i, line in enumerate(text.splitlines(), start=1)]


def assignment_lines(assignments: Iterable[str]) -> list[tuple[str, int, str]]:
    """``--param NAME=VALUE`` options as parameter-file lines."""
    out = []
    for a in assignments:
        name, sep, value = a.partition("=")
        if not sep or not name.strip() or not value.strip():
            raise ParamFileError(f"--param {a!r}: expected NAME=VALUE")
        out.append((f"--param {a}", 0, f"{name.strip()} {value.strip()}"))
    return out
