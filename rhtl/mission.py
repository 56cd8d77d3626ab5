"""Mission files: the TOML a user writes, validated into a frozen :class:`Mission`.

A mission names the grid environment E = (C, S, L_s, D, L_d(t)) of the paper (Sec. III),
the vehicle (start cell, sensing window, altitude), the global LTL formula over static
requests, the local specification (avoid set and service priorities) and the schedule
on which dynamic requests appear on the floor.

Every error is a :class:`MissionError` whose message names the file, the key and what
was expected; the CLI prints it on one line and exits with status 2.

This module is pure apart from :func:`load_mission`, which reads one file.
"""

from __future__ import annotations

import math
import re
import sys
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from rhtl.grid import Cell, Grid

if sys.version_info >= (3, 11):
    import tomllib
else:  # Python 3.10 (Ubuntu 22.04, ROS 2 Humble): the same parser from PyPI
    import tomli as tomllib

RGB = tuple[int, int, int]

PROPOSITION_RE = re.compile(r"^[a-z][a-z0-9_]*$")
RESERVED_NAMES = frozenset(
    {"end", "true", "false", "free", "unknown", "U", "V", "R", "X", "G", "F"}
)

# The paper's projector colours (Sec. V-A), as RGB 0..255.
DEFAULT_COLORS_RGB: Mapping[str, RGB] = {
    "photo": (0, 200, 0),
    "upload": (0, 0, 230),
    "unsafe": (240, 220, 0),
    "extinguish": (220, 0, 0),
    "assist": (0, 220, 220),
}
FREE_COLOR_RGB: RGB = (235, 235, 235)
# Spare, well separated projector colours for requests the paper has no colour for.
EXTRA_COLORS_RGB: tuple[RGB, ...] = (
    (230, 0, 230),
    (255, 128, 0),
    (120, 0, 255),
    (0, 140, 70),
    (140, 70, 0),
)


class MissionError(ValueError):
    """A mission file is not valid. ``str()`` is a one-line message for the user."""

    def __init__(self, source: str, key: str, expected: str) -> None:
        self.source = source
        self.key = key
        self.expected = expected
        where = f"{source}: {key}: " if key else f"{source}: "
        super().__init__(where + expected)


@dataclass(frozen=True)
class AtStep:
    """Present from planner step ``step`` on (grid runs without physics only)."""

    step: int


@dataclass(frozen=True)
class AfterVisit:
    """Present from the step after the vehicle first reaches ``cell``."""

    cell: Cell


@dataclass(frozen=True)
class AtTime:
    """Present from mission time ``t_s`` (seconds after take-off) on (timed runs)."""

    t_s: float


Appear = AtStep | AfterVisit | AtTime | None


@dataclass(frozen=True)
class DynamicRequest:
    request: str
    cells: tuple[Cell, ...]
    appear: Appear = None  # None: present from the start


@dataclass(frozen=True)
class Vehicle:
    start: Cell
    sensing: tuple[int, int]
    altitude_m: float = 1.0


@dataclass(frozen=True)
class Spec:
    global_formula: str
    avoid: tuple[str, ...] = ()
    service: tuple[tuple[str, int], ...] = ()  # (request, priority); lower is served first

    @property
    def priority(self) -> dict[str, int]:
        return dict(self.service)


@dataclass(frozen=True)
class Mission:
    name: str
    grid: Grid
    static: tuple[tuple[str, tuple[Cell, ...]], ...]  # request -> cells, file order
    vehicle: Vehicle
    spec: Spec
    dynamic: tuple[DynamicRequest, ...] = ()
    colors_rgb: tuple[tuple[str, RGB], ...] = field(
        default_factory=lambda: tuple(DEFAULT_COLORS_RGB.items())
    )
    source: str = "<string>"

    @property
    def static_requests(self) -> tuple[str, ...]:
        return tuple(name for name, _ in self.static)

    @property
    def static_label(self) -> dict[Cell, str]:
        """L_s: cell -> static request."""
        return {cell: name for name, cells in self.static for cell in cells}

    @property
    def dynamic_requests(self) -> tuple[str, ...]:
        return tuple(dict.fromkeys((*self.spec.avoid, *(r for r, _ in self.spec.service))))

    @property
    def color_table(self) -> dict[str, RGB]:
        return dict(self.colors_rgb)


def require_flight_triggers(mission: Mission) -> None:
    """Refuse ``at_step`` triggers for a timed run (SITL, ``rhtl run``, ``rhtl fly``): a
    step means something only in ``rhtl plan``'s grid world. Raises :class:`MissionError`."""
    for i, d in enumerate(mission.dynamic):
        if isinstance(d.appear, AtStep):
            raise MissionError(
                mission.source,
                f"[[dynamic]] #{i + 1}.appear",
                "{ at_step = k } only means something in `rhtl plan`; a flight needs "
                "{ at_s = t } or { after_visit = [x, y] }",
            )


# ----------------------------------------------------------------------------- parsing


def load_mission(path: str | Path) -> Mission:
    """Read and validate a mission file. Raises :class:`MissionError`."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise MissionError(str(p), "", "no such file") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise MissionError(str(p), "", f"cannot read the file ({exc})") from None
    return parse_mission(text, source=str(p), default_name=p.stem)


def parse_mission(text: str, source: str = "<string>", default_name: str = "mission") -> Mission:
    """Validate mission TOML text. Raises :class:`MissionError`."""
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise MissionError(source, "", f"not valid TOML ({exc})") from None
    return _Parser(source).mission(doc, default_name)


class _Parser:
    def __init__(self, source: str) -> None:
        self.source = source

    def fail(self, key: str, expected: str) -> MissionError:
        return MissionError(self.source, key, expected)

    # -- generic field readers
    def table(self, doc: Mapping[str, Any], key: str, path: str, required: bool = True) -> dict:
        if key not in doc:
            if required:
                raise self.fail(path, "missing section")
            return {}
        value = doc[key]
        if not isinstance(value, dict):
            raise self.fail(path, f"expected a table, got {_kind(value)}")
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
            raise self.fail(path, f"expected an integer, got {_kind(value)}")
        if minimum is not None and value < minimum:
            raise self.fail(path, f"expected an integer >= {minimum}, got {value}")
        return value

    def number(self, value: Any, path: str, positive: bool = False) -> float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise self.fail(path, f"expected a number, got {_kind(value)}")
        x = float(value)
        if not math.isfinite(x):
            raise self.fail(path, f"expected a finite number, got {value}")
        if positive and x <= 0:
            raise self.fail(path, f"expected a positive number, got {value}")
        return x

    def pair(self, value: Any, path: str, of: str = "integer") -> tuple[Any, Any]:
        if not isinstance(value, list) or len(value) != 2:
            raise self.fail(path, f"expected a pair [a, b] of {of}s, got {_short(value)}")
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
                path, f"expected a non-empty list of cells [[x, y], ...], got {_short(value)}"
            )
        out = tuple(self.cell(v, f"{path}[{i}]", grid) for i, v in enumerate(value))
        if len(set(out)) != len(out):
            raise self.fail(path, "a cell is listed twice")
        return out

    def name(self, value: Any, path: str) -> str:
        if not isinstance(value, str) or not PROPOSITION_RE.match(value) or value in RESERVED_NAMES:
            raise self.fail(
                path,
                f"expected a request name in lower case ([a-z][a-z0-9_]*, not a reserved word), got {_short(value)}",
            )
        return value

    # -- sections
    def mission(self, doc: Mapping[str, Any], default_name: str) -> Mission:
        self.unknown_keys(
            doc, {"name", "grid", "static", "vehicle", "spec", "dynamic", "colors"}, ""
        )
        name = doc.get("name", default_name)
        if not isinstance(name, str) or not name.strip():
            raise self.fail("name", f"expected a non-empty string, got {_short(name)}")
        grid = self.grid(self.table(doc, "grid", "[grid]"))
        static = self.static(self.table(doc, "static", "[static]"), grid)
        vehicle = self.vehicle(self.table(doc, "vehicle", "[vehicle]"), grid)
        spec = self.spec(self.table(doc, "spec", "[spec]"), {n for n, _ in static})
        dynamic = self.dynamic(doc.get("dynamic", []), grid, spec, static)
        for i, d in enumerate(dynamic):
            if d.appear is None and d.request in spec.avoid and vehicle.start in d.cells:
                raise self.fail(
                    f"[[dynamic]] #{i + 1}.cells",
                    f"the start cell {list(vehicle.start)} holds avoidance request '{d.request}' from the start",
                )
        colors = self.colors(self.table(doc, "colors", "[colors]", required=False), spec, static)
        return Mission(
            name=name,
            grid=grid,
            static=static,
            vehicle=vehicle,
            spec=spec,
            dynamic=dynamic,
            colors_rgb=colors,
            source=self.source,
        )

    def grid(self, t: dict) -> Grid:
        self.unknown_keys(t, {"size", "cell_m", "origin_enu_m"}, "[grid]")
        if "size" not in t:
            raise self.fail("[grid].size", "missing key (expected [cells along x, cells along y])")
        size = self.pair(t["size"], "[grid].size")
        if size[0] < 1 or size[1] < 1:
            raise self.fail("[grid].size", f"expected positive sizes, got {list(size)}")
        cell_m = self.number(t.get("cell_m", 0.6), "[grid].cell_m", positive=True)
        origin = self.pair(t.get("origin_enu_m", [0.0, 0.0]), "[grid].origin_enu_m", of="number")
        return Grid(size=size, cell_m=cell_m, origin_enu_m=origin)

    def static(self, t: dict, grid: Grid) -> tuple[tuple[str, tuple[Cell, ...]], ...]:
        out: list[tuple[str, tuple[Cell, ...]]] = []
        owner: dict[Cell, str] = {}
        for key, value in t.items():
            path = f"[static].{key}"
            name = self.name(key, path)
            cells = self.cells(value, path, grid)
            for c in cells:
                if c in owner:
                    raise self.fail(
                        path,
                        f"cell {list(c)} already holds static request '{owner[c]}' (one request per cell)",
                    )
                owner[c] = name
            out.append((name, cells))
        return tuple(out)

    def vehicle(self, t: dict, grid: Grid) -> Vehicle:
        self.unknown_keys(t, {"start", "sensing", "altitude_m"}, "[vehicle]")
        for key in ("start", "sensing"):
            if key not in t:
                raise self.fail(f"[vehicle].{key}", "missing key")
        start = self.cell(t["start"], "[vehicle].start", grid)
        sensing = self.pair(t["sensing"], "[vehicle].sensing")
        for axis, n in zip("xy", sensing, strict=True):
            if n <= 1 or n % 2 == 0:
                raise self.fail(
                    "[vehicle].sensing", f"expected odd window sizes > 1, got {n} along {axis}"
                )
        altitude = self.number(t.get("altitude_m", 1.0), "[vehicle].altitude_m", positive=True)
        return Vehicle(start=start, sensing=sensing, altitude_m=altitude)

    def spec(self, t: dict, static_names: set[str]) -> Spec:
        self.unknown_keys(t, {"global", "avoid", "service"}, "[spec]")
        if "global" not in t:
            raise self.fail(
                "[spec].global", "missing key (expected an LTL formula over the static requests)"
            )
        formula = t["global"]
        if not isinstance(formula, str) or not formula.strip():
            raise self.fail(
                "[spec].global", f"expected an LTL formula as a string, got {_short(formula)}"
            )
        avoid_raw = t.get("avoid", [])
        if not isinstance(avoid_raw, list):
            raise self.fail(
                "[spec].avoid", f"expected a list of request names, got {_kind(avoid_raw)}"
            )
        avoid = tuple(self.name(v, f"[spec].avoid[{i}]") for i, v in enumerate(avoid_raw))
        if len(set(avoid)) != len(avoid):
            raise self.fail("[spec].avoid", "a request is listed twice")
        service_raw = t.get("service", {})
        if not isinstance(service_raw, dict):
            raise self.fail(
                "[spec].service", f"expected a table request = priority, got {_kind(service_raw)}"
            )
        service: list[tuple[str, int]] = []
        for key, value in service_raw.items():
            path = f"[spec].service.{key}"
            name = self.name(key, path)
            if isinstance(value, bool) or not isinstance(value, int):
                raise self.fail(
                    path,
                    f"expected an integer priority (lower is served first), got {_short(value)}",
                )
            if value < 0:
                raise self.fail(path, f"expected a non-negative priority, got {value}")
            if name in avoid:
                raise self.fail(path, f"request '{name}' is both avoided and serviced")
            service.append((name, value))
        for name in (*avoid, *(n for n, _ in service)):
            if name in static_names:
                raise self.fail(
                    "[spec]",
                    f"request '{name}' is static (in [static]) and dynamic (in [spec]) at once",
                )
        return Spec(global_formula=formula, avoid=avoid, service=tuple(service))

    def dynamic(
        self, value: Any, grid: Grid, spec: Spec, static: tuple[tuple[str, tuple[Cell, ...]], ...]
    ) -> tuple[DynamicRequest, ...]:
        if not isinstance(value, list):
            raise self.fail(
                "[[dynamic]]", f"expected an array of tables [[dynamic]], got {_kind(value)}"
            )
        known = set(spec.avoid) | {n for n, _ in spec.service}
        static_cells = {c: n for n, cells in static for c in cells}
        out: list[DynamicRequest] = []
        for i, entry in enumerate(value):
            path = f"[[dynamic]] #{i + 1}"
            if not isinstance(entry, dict):
                raise self.fail(path, f"expected a table, got {_kind(entry)}")
            self.unknown_keys(entry, {"request", "cells", "appear"}, path)
            if "request" not in entry:
                raise self.fail(f"{path}.request", "missing key")
            if "cells" not in entry:
                raise self.fail(f"{path}.cells", "missing key")
            request = self.name(entry["request"], f"{path}.request")
            if request not in known:
                raise self.fail(
                    f"{path}.request",
                    f"request '{request}' is neither in [spec].avoid nor in [spec].service",
                )
            cells = self.cells(entry["cells"], f"{path}.cells", grid)
            for c in cells:
                if c in static_cells:
                    raise self.fail(
                        f"{path}.cells",
                        f"cell {list(c)} holds static request '{static_cells[c]}'; dynamic requests go on other cells",
                    )
            appear = self.appear(entry.get("appear"), f"{path}.appear", grid)
            out.append(DynamicRequest(request=request, cells=cells, appear=appear))
        return tuple(out)

    def appear(self, value: Any, path: str, grid: Grid) -> Appear:
        if value is None:
            return None
        triggers = "{ at_step = k }, { after_visit = [x, y] } or { at_s = t }"
        if not isinstance(value, dict) or len(value) != 1:
            raise self.fail(path, f"expected exactly one trigger: {triggers}, got {_short(value)}")
        ((key, v),) = value.items()
        if key == "at_step":
            return AtStep(self.integer(v, f"{path}.at_step", minimum=0))
        if key == "after_visit":
            return AfterVisit(self.cell(v, f"{path}.after_visit", grid))
        if key == "at_s":
            t = self.number(v, f"{path}.at_s")
            if t < 0:
                raise self.fail(f"{path}.at_s", f"expected a time >= 0, got {v}")
            return AtTime(t)
        raise self.fail(path, f"unknown trigger '{key}' (expected {triggers})")

    def colors(
        self, t: dict, spec: Spec, static: tuple[tuple[str, tuple[Cell, ...]], ...]
    ) -> tuple[tuple[str, RGB], ...]:
        requests = [n for n, _ in static] + list(spec.avoid) + [n for n, _ in spec.service]
        table: dict[str, RGB] = {}
        for key, value in t.items():
            path = f"[colors].{key}"
            name = key if key == "free" else self.name(key, path)
            if name != "free" and name not in requests:
                raise self.fail(
                    path,
                    f"'{name}' is not a request of this mission (expected one of: {', '.join(requests)}, free)",
                )
            table[name] = self.rgb(value, path)
        # requests without a colour take the paper's, then spare projector colours in order
        spare = [c for c in EXTRA_COLORS_RGB if c not in table.values()]
        for name in requests:
            if name not in table:
                default = DEFAULT_COLORS_RGB.get(name)
                if default is None or default in table.values():
                    if not spare:
                        raise self.fail(
                            "[colors]",
                            f"request '{name}' has no colour (add {name} = \"#rrggbb\" to [colors])",
                        )
                    default = spare.pop(0)
                table[name] = default
        free = table.pop("free", FREE_COLOR_RGB)
        used = {n: table[n] for n in dict.fromkeys(requests)}
        seen: dict[RGB, str] = {free: "free"}
        for name, rgb in used.items():
            if rgb in seen:
                raise self.fail(f"[colors].{name}", f"same colour as '{seen[rgb]}'")
            seen[rgb] = name
        return (*used.items(), ("free", free))

    def rgb(self, value: Any, path: str) -> RGB:
        if isinstance(value, str) and re.fullmatch(r"#[0-9a-fA-F]{6}", value):
            return (int(value[1:3], 16), int(value[3:5], 16), int(value[5:7], 16))
        if (
            isinstance(value, list)
            and len(value) == 3
            and all(isinstance(v, int) and not isinstance(v, bool) and 0 <= v <= 255 for v in value)
        ):
            return (value[0], value[1], value[2])
        raise self.fail(path, f'expected "#rrggbb" or [r, g, b] with 0..255, got {_short(value)}')


def _kind(value: Any) -> str:
    return {
        bool: "a boolean",
        int: "an integer",
        float: "a number",
        str: "a string",
        list: "a list",
        dict: "a table",
    }.get(type(value), type(value).__name__)


def _short(value: Any) -> str:
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."
