"""Typed readers for the fields of a mission file, shared by every section's parser.

Each reader checks one TOML value against what the section expects and returns it typed,
or raises :class:`MissionError` naming the file, the key path (``[grid].size[0]``) and what
was expected. :mod:`rhtl.mission` parses the planner's sections with them,
:mod:`rhtl.colors` the ``[colors]`` table and :mod:`rhtl.camera_model` the ``[camera]``.
"""

from __future__ import annotations

import math
import re
from collections.abc import Mapping
from typing import Any

from rhtl.errors import RhtlError
from rhtl.grid import Cell, Grid

RGB = tuple[int, int, int]
PROPOSITION_RE = re.compile(r"^[a-z][a-z0-9_]*$")
RESERVED_NAMES = frozenset(
    {"end", "true", "false", "free", "unknown", "U", "V", "R", "X", "G", "F"}
)


class MissionError(RhtlError, ValueError):
    """A mission file is not valid. ``str()`` is a one-line message for the user."""

    def __init__(self, source: str, key: str, expected: str) -> None:
        self.source = source
        self.key = key
        self.expected = expected
        where = f"{source}: {key}: " if key else f"{source}: "
        super().__init__(where + expected)


class FieldReader:
    """Readers of typed fields for one source file; every failure is a :class:`MissionError`."""

    def __init__(self, source: str) -> None:
        self.source = source

    def fail(self, key: str, expected: str) -> MissionError:
        return MissionError(self.source, key, expected)

    def table(self, doc: Mapping[str, Any], key: str, path: str, required: bool = True) -> dict:
        if key not in doc:
            if required:
                raise self.fail(path, "missing section")
            return {}
        value = doc[key]
        if not isinstance(value, dict):
            raise self.fail(path, f"expected a table, got {kind(value)}")
        return value

    def unknown_keys(self, doc: Mapping[str, Any], allowed: set[str], path: str) -> None:
        for key in doc:
            if key not in allowed:
                where = f"{path}.{key}" if path else key
                raise self.fail(
                    where, f"unknown key (expected one of: {', '.join(sorted(allowed))})"
                )

    def integer(self, value: Any, path: str, minimum: int | None = None) -> int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise self.fail(path, f"expected an integer, got {kind(value)}")
        if minimum is not None and value < minimum:
            raise self.fail(path, f"expected an integer >= {minimum}, got {value}")
        return value

    def number(
        self, value: Any, path: str, positive: bool = False, at_most: float | None = None
    ) -> float:
        """A finite number (``positive``: above 0; ``at_most``: its absolute value at most
        that, for magnitudes that the SITL, the camera model or the autopilot cannot take)."""
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise self.fail(path, f"expected a number, got {kind(value)}")
        if isinstance(value, int) and abs(value) > 1e300:  # float() of it would overflow
            raise self.fail(path, f"expected a finite number, got {value:.3g}")
        x = float(value)
        if not math.isfinite(x):
            raise self.fail(path, f"expected a finite number, got {value}")
        if positive and x <= 0:
            raise self.fail(path, f"expected a positive number, got {value}")
        if at_most is not None and abs(x) > at_most:
            sign = "" if positive else "±"
            raise self.fail(path, f"expected a number within {sign}{at_most:g}, got {value:g}")
        return x

    def numbers(
        self, value: Any, path: str, n: int | tuple[int, ...], what: str
    ) -> tuple[float, ...]:
        """A list of ``n`` finite numbers (``n`` may list the lengths allowed)."""
        allowed = (n,) if isinstance(n, int) else n
        if not isinstance(value, list) or len(value) not in allowed:
            count = " or ".join(str(k) for k in allowed)
            raise self.fail(path, f"expected a list of {count} numbers {what}, got {short(value)}")
        return tuple(self.number(v, f"{path}[{i}]") for i, v in enumerate(value))

    def pair(self, value: Any, path: str, of: str = "integer") -> tuple[Any, Any]:
        if not isinstance(value, list) or len(value) != 2:
            raise self.fail(path, f"expected a pair [a, b] of {of}s, got {short(value)}")
        if of == "integer":
            return (self.integer(value[0], f"{path}[0]"), self.integer(value[1], f"{path}[1]"))
        return (self.number(value[0], f"{path}[0]"), self.number(value[1], f"{path}[1]"))

    def cell(self, value: Any, path: str, grid: Grid) -> Cell:
        c = self.pair(value, path)
        if not grid.contains(c):
            raise self.fail(
                path,
                f"cell {list(c)} is outside the grid (x in 0..{grid.size[0] - 1}, y in 0..{grid.size[1] - 1})",
            )
        return c

    def cells(self, value: Any, path: str, grid: Grid) -> tuple[Cell, ...]:
        if not isinstance(value, list) or not value:
            raise self.fail(
                path, f"expected a non-empty list of cells [[x, y], ...], got {short(value)}"
            )
        out = tuple(self.cell(v, f"{path}[{i}]", grid) for i, v in enumerate(value))
        if len(set(out)) != len(out):
            raise self.fail(path, "a cell is listed twice")
        return out

    def name(self, value: Any, path: str) -> str:
        if not isinstance(value, str) or not PROPOSITION_RE.match(value) or value in RESERVED_NAMES:
            raise self.fail(
                path,
                f"expected a request name in lower case ([a-z][a-z0-9_]*, not a reserved word), got {short(value)}",
            )
        return value

    def rgb(self, value: Any, path: str) -> RGB:
        if isinstance(value, str) and re.fullmatch(r"#[0-9a-fA-F]{6}", value):
            return (int(value[1:3], 16), int(value[3:5], 16), int(value[5:7], 16))
        if (
            isinstance(value, list)
            and len(value) == 3
            and all(isinstance(v, int) and not isinstance(v, bool) and 0 <= v <= 255 for v in value)
        ):
            return (value[0], value[1], value[2])
        raise self.fail(path, f'expected "#rrggbb" or [r, g, b] with 0..255, got {short(value)}')


def kind(value: Any) -> str:
    return {
        bool: "a boolean",
        int: "an integer",
        float: "a number",
        str: "a string",
        list: "a list",
        dict: "a table",
    }.get(type(value), type(value).__name__)


def short(value: Any) -> str:
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."
