"""Fleet missions: one shared world, several vehicles, each with its own start, sensing
window, altitude and (optionally) its own global formula, autopilot link and motion-capture
rigid body.

A fleet file is a mission file (:mod:`rhtl.mission`) whose single ``[vehicle]`` table is
replaced by an array ``[[vehicles]]``::

    [[vehicles]]
    name = "alpha"                 # zenoh key segment: letters, digits, '_' or '-'
    start = [3, 1]
    sensing = [5, 5]
    altitude_m = 1.2               # optional (1.0)
    global = "[]<> photo"          # optional: this vehicle's own [spec].global
    link = "udpin://0.0.0.0:14541" # optional: its autopilot (real flights)
    mocap = "natnet://10.0.0.5?rigid_body=2"  # optional: its rigid body (real flights),
                                   # or "zenoh": its poses are already published

The grid, static requests, ``[spec]`` (avoid, service, the default ``global``), dynamic
requests, colours and camera are shared. A single-vehicle file stays valid unchanged and
loads as a fleet of one vehicle named :data:`rhtl.keys.DEFAULT_VEHICLE`.

Design decisions:

* Each vehicle gets its own :class:`~rhtl.mission.Mission` (the shared world with that
  vehicle's :class:`~rhtl.mission.Vehicle` and global formula), so every single-vehicle
  part (planner, camera model, SITL vehicle, flight interface) takes one unchanged.
* Every error names the file, the vehicle (``[[vehicles]] #2 'bravo'``) and the key. The
  vehicle fields are read with the same rules as ``[vehicle]``'s (odd sensing sizes > 1,
  start on the grid); the shared sections are parsed once by the mission parser.
* Fleet-wide rules: names unique, start cells distinct, a start cell not on an avoidance
  cell present from the start, links and rigid bodies not shared between two vehicles.
* Pure apart from :func:`load_fleet`, which reads the file.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from rhtl.keys import DEFAULT_VEHICLE
from rhtl.links import LinkUrlError, parse_link_url
from rhtl.mission import (
    DynamicRequest,
    Mission,
    MissionError,
    Spec,
    Vehicle,
    _Parser,
)
from rhtl.mission_fields import kind, short
from rhtl.mission_file import parse_toml, read_mission_text
from rhtl.mocap_urls import MocapUrlError, parse_mocap_url

__all__ = ["Fleet", "FleetVehicle", "load_fleet", "load_vehicle_mission", "parse_fleet"]

MOCAP_ON_ZENOH = "zenoh"  # a vehicle's poses are already on rhtl/<name>/mocap/pose
_VEHICLE_KEYS = {"name", "start", "sensing", "altitude_m", "global", "link", "mocap"}
_NAME_CHARS = set("abcdefghijklmnopqrstuvwxyzABCDEFGHIJKLMNOPQRSTUVWXYZ0123456789_-")


@dataclass(frozen=True)
class FleetVehicle:
    """One vehicle of a fleet and its own view of the mission."""

    name: str
    index: int  # position in the file, 0-based (the SITL's instance number)
    mission: Mission  # the shared world with this vehicle's [vehicle] and [spec].global
    link: str | None = None  # autopilot URL (rhtl.links grammar) for real flights
    mocap: str | None = None  # motion-capture URL naming its rigid body, for real flights

    @property
    def vehicle(self) -> Vehicle:
        return self.mission.vehicle


@dataclass(frozen=True)
class Fleet:
    name: str
    source: str
    vehicles: tuple[FleetVehicle, ...]
    is_fleet: bool  # False: a single-vehicle file read as a fleet of one

    @property
    def shared(self) -> Mission:
        """The shared world (grid, static, spec, dynamic, colours, camera) through the
        first vehicle's mission."""
        return self.vehicles[0].mission

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(v.name for v in self.vehicles)

    def vehicle(self, name: str) -> FleetVehicle:
        for v in self.vehicles:
            if v.name == name:
                return v
        raise KeyError(name)


def load_fleet(path: str | Path) -> Fleet:
    """Read a fleet or single-vehicle mission file. Raises :class:`MissionError`."""
    p = Path(path)
    text = read_mission_text(p)
    return parse_fleet(text, source=str(p), default_name=p.stem, base_dir=p.parent)


def load_vehicle_mission(path: str | Path, vehicle: str) -> Mission:
    """The mission one process of one vehicle works on (``rhtl vision``/``rhtl onboard``
    ``FILE --vehicle NAME``): a single-vehicle file's own mission whatever ``vehicle`` is
    (the name is only the zenoh key segment), or for a fleet file the mission of the vehicle
    named ``vehicle`` (its start, window, altitude). Raises :class:`MissionError` naming the
    vehicles of the fleet if there is none of that name."""
    fleet = load_fleet(path)
    if not fleet.is_fleet:
        return fleet.shared
    if vehicle not in fleet.names:
        raise MissionError(
            fleet.source,
            "[[vehicles]]",
            f"--vehicle {vehicle!r} is not a vehicle of this fleet "
            f"(expected one of: {', '.join(fleet.names)})",
        )
    return fleet.vehicle(vehicle).mission


def parse_fleet(
    text: str, source: str = "<string>", default_name: str = "mission", base_dir: Path | None = None
) -> Fleet:
    """Validate fleet (or single-vehicle) mission TOML text. Raises :class:`MissionError`."""
    doc = parse_toml(text, source)
    if "vehicles" not in doc:
        mission = _Parser(source, base_dir).mission(doc, default_name)
        only = FleetVehicle(name=DEFAULT_VEHICLE, index=0, mission=mission)
        return Fleet(name=mission.name, source=source, vehicles=(only,), is_fleet=False)
    return _FleetParser(source, base_dir).fleet(doc, default_name)


@dataclass(frozen=True)
class _Entry:
    name: str
    path: str  # "[[vehicles]] #2 'bravo'"
    vehicle: Vehicle
    formula: str | None
    link: str | None
    mocap: str | None


class _FleetParser(_Parser):
    """The mission parser with ``[vehicle]`` read from ``[[vehicles]]`` entries."""

    _first: Vehicle | None = None

    def fleet(self, doc: Mapping[str, Any], default_name: str) -> Fleet:
        if "vehicle" in doc:
            raise self.fail(
                "[vehicle]",
                "a fleet file gives every vehicle in [[vehicles]]; remove [vehicle] "
                "(or [[vehicles]] for a single vehicle)",
            )
        raw = doc["vehicles"]
        if not isinstance(raw, list) or not raw:
            raise self.fail(
                "[[vehicles]]",
                f"expected a non-empty array of tables [[vehicles]], got {kind(raw)}",
            )
        # the grid first (vehicle starts are checked against it), by the shared reader
        grid = self.grid(self.table(doc, "grid", "[grid]"))
        entries = [self.entry(e, i, grid) for i, e in enumerate(raw)]
        self.fleet_rules(entries)
        spec_doc = self.table(doc, "spec", "[spec]")
        shared_doc = {k: v for k, v in doc.items() if k != "vehicles"}
        shared_doc["vehicle"] = {}
        if "global" not in spec_doc:
            missing = [e for e in entries if e.formula is None]
            if missing:
                raise self.fail(
                    f"{missing[0].path}.global",
                    "missing key: this vehicle has no global formula of its own and [spec] "
                    "has no default global",
                )
            shared_doc["spec"] = {**spec_doc, "global": entries[0].formula}
        self._first = entries[0].vehicle
        base = self.mission(shared_doc, default_name)
        vehicles = []
        for i, e in enumerate(entries):
            super().check_start(e.vehicle, base.dynamic, base.spec, who=f" of {e.path}")
            spec = base.spec
            if e.formula is not None:
                spec = dataclasses.replace(spec, global_formula=e.formula)
            mission = dataclasses.replace(base, vehicle=e.vehicle, spec=spec)
            vehicles.append(
                FleetVehicle(name=e.name, index=i, mission=mission, link=e.link, mocap=e.mocap)
            )
        return Fleet(name=base.name, source=self.source, vehicles=tuple(vehicles), is_fleet=True)

    # the shared parser asks for [vehicle]: it gets the first entry, already validated
    def vehicle(self, t: dict, grid: Any) -> Vehicle:
        assert self._first is not None
        return self._first

    def check_start(
        self, vehicle: Vehicle, dynamic: tuple[DynamicRequest, ...], spec: Spec, who: str = ""
    ) -> None:
        """Per vehicle, in :meth:`fleet` (so the error names the vehicle)."""

    def entry(self, e: Any, i: int, grid: Any) -> _Entry:
        at = f"[[vehicles]] #{i + 1}"
        if not isinstance(e, dict):
            raise self.fail(at, f"expected a table, got {kind(e)}")
        name = e.get("name")
        if not isinstance(name, str) or not name or not set(name) <= _NAME_CHARS:
            raise self.fail(
                f"{at}.name",
                f"expected a vehicle name of letters, digits, '_' or '-', got {short(name)}",
            )
        path = f"{at} '{name}'"
        self.unknown_keys(e, _VEHICLE_KEYS, path)
        for key in ("start", "sensing"):
            if key not in e:
                raise self.fail(f"{path}.{key}", "missing key")
        start = self.cell(e["start"], f"{path}.start", grid)
        sensing = self.sensing(e["sensing"], f"{path}.sensing")
        altitude = self.altitude(e.get("altitude_m", 1.0), f"{path}.altitude_m")
        formula = e.get("global")
        if formula is not None and (not isinstance(formula, str) or not formula.strip()):
            raise self.fail(
                f"{path}.global", f"expected an LTL formula as a string, got {short(formula)}"
            )
        link = e.get("link")
        if link is not None:
            if not isinstance(link, str):
                raise self.fail(f"{path}.link", f"expected an autopilot URL, got {kind(link)}")
            try:
                parse_link_url(link)
            except LinkUrlError as exc:
                raise self.fail(f"{path}.link", str(exc)) from None
        mocap = e.get("mocap")
        if mocap is not None:
            if not isinstance(mocap, str):
                raise self.fail(
                    f"{path}.mocap", f"expected a motion-capture URL, got {kind(mocap)}"
                )
            try:
                if mocap != MOCAP_ON_ZENOH:
                    parse_mocap_url(mocap, what="mocap")
            except MocapUrlError as exc:
                raise self.fail(
                    f"{path}.mocap", f"{exc}, or {MOCAP_ON_ZENOH!r} (poses already published)"
                ) from None
        return _Entry(
            name=name,
            path=path,
            vehicle=Vehicle(start=start, sensing=sensing, altitude_m=altitude),
            formula=formula,
            link=link,
            mocap=mocap,
        )

    def fleet_rules(self, entries: list[_Entry]) -> None:
        seen: dict[str, str] = {}
        starts: dict[tuple[int, int], str] = {}
        links: dict[str, str] = {}
        bodies: dict[str, str] = {}
        for e in entries:
            if e.name in seen:
                raise self.fail(f"{e.path}.name", f"vehicle name '{e.name}' is used twice")
            seen[e.name] = e.path
            s = e.vehicle.start
            if s in starts:
                raise self.fail(
                    f"{e.path}.start", f"cell {list(s)} is also the start of {starts[s]}"
                )
            starts[s] = e.path
            for value, book, key in ((e.link, links, "link"), (e.mocap, bodies, "mocap")):
                if value is None or (key == "mocap" and value == MOCAP_ON_ZENOH):
                    continue
                norm = value.strip()
                if norm in book:
                    raise self.fail(
                        f"{e.path}.{key}", f"{value!r} is also the {key} of {book[norm]}"
                    )
                book[norm] = e.path
