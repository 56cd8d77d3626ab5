"""Mission files: the TOML a user writes, validated into a frozen :class:`Mission`.

A mission names the grid environment E = (C, S, L_s, D, L_d(t)) of the paper (Sec. III),
the vehicle (start cell, sensing window, altitude), the global LTL formula over static
requests, the local specification (avoid set and service priorities) and the schedule
on which dynamic requests appear on the floor.

Every error is a :class:`MissionError` whose message names the file, the key and what
was expected; the CLI prints it on one line and exits with status 2.

The field readers are :mod:`rhtl.mission_fields`'s; ``[colors]`` is parsed by
:mod:`rhtl.colors` and ``[camera]`` by :mod:`rhtl.camera_model`. Colours and the camera are
demanded only where a camera is in the loop: :func:`require_camera` checks them for the
commands that render or classify frames (``rhtl run``, ``rhtl sitl``, ``rhtl vision``), so
``rhtl plan`` takes a mission with any number of requests.

This module is pure apart from :func:`load_mission`, which reads the file (and the camera
calibration file its ``[camera]`` names).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from rhtl.camera_model import CameraModel, CameraSpec, default_intrinsics
from rhtl.camera_table import parse_camera
from rhtl.colors import MissionColors, check_camera_colors, default_colors, parse_colors
from rhtl.grid import Cell, Grid
from rhtl.messages import MAX_POS_M, CameraIntrinsics
from rhtl.mission_fields import (
    PROPOSITION_RE,
    RESERVED_NAMES,
    RGB,
    FieldReader,
    MissionError,
    kind,
    short,
)
from rhtl.mission_file import (
    parse_toml,
    read_mission_text,
    read_toml_file,
)

__all__ = [
    "PROPOSITION_RE",
    "RESERVED_NAMES",
    "RGB",
    "AfterVisit",
    "AtStep",
    "AtTime",
    "DynamicRequest",
    "Mission",
    "MissionError",
    "Spec",
    "Vehicle",
    "load_mission",
    "parse_mission",
    "require_camera",
    "require_flight_triggers",
]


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
    colors: MissionColors = field(default_factory=lambda: default_colors(()))
    camera: CameraSpec = field(default_factory=CameraSpec)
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
    def requests(self) -> tuple[str, ...]:
        """Every request name, static first, in file order."""
        return tuple(dict.fromkeys((*self.static_requests, *self.dynamic_requests)))

    @property
    def color_table(self) -> dict[str, RGB]:
        """Nominal colour of every request and of ``free`` (what the projectors show)."""
        return dict(self.colors.nominal)

    def camera_model(self, width: int, height: int) -> CameraModel:
        """The camera for images of ``width`` x ``height``: the calibrated one resized, or
        the default (:func:`rhtl.camera_model.default_intrinsics`)."""
        if self.camera.model is not None:
            return self.camera.model.resized(width, height)
        v = self.vehicle
        return CameraModel(
            default_intrinsics(width, height, v.altitude_m, v.sensing, self.grid.cell_m),
            source="default camera",
        )

    def camera_model_for(self, k: CameraIntrinsics) -> CameraModel:
        """The model for a frame that carries intrinsics ``k``: the calibrated one resized to
        the frame, or ``k`` itself as a pinhole."""
        if self.camera.model is not None:
            return self.camera.model.resized(k.width, k.height)
        return CameraModel(k, source="the frame's intrinsics")


def require_camera(mission: Mission) -> None:
    """Refuse colours a camera cannot tell apart (:func:`rhtl.colors.check_camera_colors`);
    for every command with a camera in the loop, before anything starts. Raises
    :class:`MissionError`."""
    check_camera_colors(mission.colors, mission.source)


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


MAX_GRID_SIDE = 100  # cells along an axis: the SITL renders and the planner products scale
MAX_GRID_CELLS = 4096  # with the cell count (2000 x 2000 once ran at 2 % of real time)
MAX_SENSING = 15  # window side, in cells
MAX_CELL_M = 100.0  # an outdoor grid's cells are metres to tens of metres
MAX_EXTENT_M = MAX_POS_M  # the whole grid within the poses' wire bound (rhtl.messages)
MAX_ALTITUDE_M = 100.0  # the camera model's and the autopilot's (PX4 RTL_RETURN_ALT <= 150)


def load_mission(path: str | Path) -> Mission:
    """Read and validate a mission file. Raises :class:`MissionError`."""
    p = Path(path)
    return parse_mission(
        read_mission_text(p), source=str(p), default_name=p.stem, base_dir=p.parent
    )


def parse_mission(
    text: str,
    source: str = "<string>",
    default_name: str = "mission",
    base_dir: Path | None = None,
) -> Mission:
    """Validate mission TOML text; files it names (``[camera].calibration``) are relative to
    ``base_dir`` (default: the working directory). Raises :class:`MissionError`."""
    doc = parse_toml(text, source)
    return _Parser(source, base_dir).mission(doc, default_name)


class _Parser(FieldReader):
    def __init__(self, source: str, base_dir: Path | None) -> None:
        super().__init__(source)
        self.base_dir = base_dir

    # -- sections
    def mission(self, doc: Mapping[str, Any], default_name: str) -> Mission:
        self.unknown_keys(
            doc, {"name", "grid", "static", "vehicle", "spec", "dynamic", "colors", "camera"}, ""
        )
        name = doc.get("name", default_name)
        if not isinstance(name, str) or not name.strip():
            raise self.fail("name", f"expected a non-empty string, got {short(name)}")
        grid = self.grid(self.table(doc, "grid", "[grid]"))
        static = self.static(self.table(doc, "static", "[static]"), grid)
        vehicle = self.vehicle(self.table(doc, "vehicle", "[vehicle]"), grid)
        spec = self.spec(self.table(doc, "spec", "[spec]"), {n for n, _ in static})
        dynamic = self.dynamic(doc.get("dynamic", []), grid, spec, static)
        self.check_start(vehicle, dynamic, spec)
        requests = [n for n, _ in static] + list(spec.avoid) + [n for n, _ in spec.service]
        reader, colors_table = self.colors_table(doc)
        colors = parse_colors(reader, colors_table, requests, grid)
        camera = parse_camera(
            self, self.table(doc, "camera", "[camera]", required=False), self.base_dir
        )
        return Mission(
            name=name,
            grid=grid,
            static=static,
            vehicle=vehicle,
            spec=spec,
            dynamic=dynamic,
            colors=colors,
            camera=camera,
            source=self.source,
        )

    def check_start(
        self, vehicle: Vehicle, dynamic: tuple[DynamicRequest, ...], spec: Spec, who: str = ""
    ) -> None:
        """Refuse a start cell that holds an avoidance request from the start; ``who``
        names the vehicle in a fleet (:mod:`rhtl.fleet`)."""
        for i, d in enumerate(dynamic):
            if d.appear is None and d.request in spec.avoid and vehicle.start in d.cells:
                raise self.fail(
                    f"[[dynamic]] #{i + 1}.cells",
                    f"the start cell {list(vehicle.start)} holds avoidance request "
                    f"'{d.request}' from the start{who}",
                )

    def colors_table(self, doc: Mapping[str, Any]) -> tuple[FieldReader, dict]:
        """``[colors]``, or the ``[colors]`` of the file ``colors = "FILE"`` names (what
        ``rhtl vision calibrate`` writes), relative to the mission file."""
        value = doc.get("colors")
        if not isinstance(value, str):
            return self, self.table(doc, "colors", "[colors]", required=False)
        path = Path(value)
        if not path.is_absolute() and self.base_dir is not None:
            path = self.base_dir / path
        try:
            other = read_toml_file(path, what="colours file")
        except MissionError as exc:
            raise self.fail("colors", str(exc)) from None
        reader = FieldReader(str(path))
        reader.unknown_keys(other, {"colors"}, "")
        return reader, reader.table(other, "colors", "[colors]")

    def sensing(self, value: Any, path: str) -> tuple[int, int]:
        """A sensing window (``[vehicle]`` and each ``[[vehicles]]`` entry): odd sides > 1,
        at most :data:`MAX_SENSING` cells."""
        sensing = self.pair(value, path)
        if max(sensing) > MAX_SENSING:
            raise self.fail(path, f"{list(sensing)}: at most {MAX_SENSING} cells a side")
        for axis, n in zip("xy", sensing, strict=True):
            if n <= 1 or n % 2 == 0:
                raise self.fail(path, f"expected odd window sizes > 1, got {n} along {axis}")
        return sensing

    def altitude(self, value: Any, path: str) -> float:
        """A flight altitude (``[vehicle]`` and each ``[[vehicles]]`` entry of a fleet)."""
        return self.number(value, path, positive=True, at_most=MAX_ALTITUDE_M)

    def grid(self, t: dict) -> Grid:
        self.unknown_keys(t, {"size", "cell_m", "origin_enu_m"}, "[grid]")
        if "size" not in t:
            raise self.fail("[grid].size", "missing key (expected [cells along x, cells along y])")
        size = self.pair(t["size"], "[grid].size")
        if size[0] < 1 or size[1] < 1:
            raise self.fail("[grid].size", f"expected positive sizes, got {list(size)}")
        if max(size) > MAX_GRID_SIDE or size[0] * size[1] > MAX_GRID_CELLS:
            raise self.fail(
                "[grid].size",
                f"{size[0]}x{size[1]} is too large: at most {MAX_GRID_SIDE} cells a side and "
                f"{MAX_GRID_CELLS} cells in all",
            )
        cell_m = self.number(
            t.get("cell_m", 0.6), "[grid].cell_m", positive=True, at_most=MAX_CELL_M
        )
        origin = self.pair(t.get("origin_enu_m", [0.0, 0.0]), "[grid].origin_enu_m", of="number")
        for i, o in enumerate(origin):
            far = max(abs(o), abs(o + size[i] * cell_m))
            if far > MAX_EXTENT_M:
                raise self.fail(
                    f"[grid].origin_enu_m[{i}]",
                    f"the grid reaches {far:.3g} m from the motion-capture origin: at most "
                    f"{MAX_EXTENT_M:g} m (origin + size x cell_m)",
                )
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
        sensing = self.sensing(t["sensing"], "[vehicle].sensing")
        altitude = self.altitude(t.get("altitude_m", 1.0), "[vehicle].altitude_m")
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
                "[spec].global", f"expected an LTL formula as a string, got {short(formula)}"
            )
        avoid_raw = t.get("avoid", [])
        if not isinstance(avoid_raw, list):
            raise self.fail(
                "[spec].avoid", f"expected a list of request names, got {kind(avoid_raw)}"
            )
        avoid = tuple(self.name(v, f"[spec].avoid[{i}]") for i, v in enumerate(avoid_raw))
        if len(set(avoid)) != len(avoid):
            raise self.fail("[spec].avoid", "a request is listed twice")
        service_raw = t.get("service", {})
        if not isinstance(service_raw, dict):
            raise self.fail(
                "[spec].service", f"expected a table request = priority, got {kind(service_raw)}"
            )
        service: list[tuple[str, int]] = []
        for key, value in service_raw.items():
            path = f"[spec].service.{key}"
            name = self.name(key, path)
            if isinstance(value, bool) or not isinstance(value, int):
                raise self.fail(
                    path,
                    f"expected an integer priority (lower is served first), got {short(value)}",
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
                "[[dynamic]]", f"expected an array of tables [[dynamic]], got {kind(value)}"
            )
        known = set(spec.avoid) | {n for n, _ in spec.service}
        static_cells = {c: n for n, cells in static for c in cells}
        out: list[DynamicRequest] = []
        for i, entry in enumerate(value):
            path = f"[[dynamic]] #{i + 1}"
            if not isinstance(entry, dict):
                raise self.fail(path, f"expected a table, got {kind(entry)}")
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
            raise self.fail(path, f"expected exactly one trigger: {triggers}, got {short(value)}")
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
