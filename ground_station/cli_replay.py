"""``rhtl replay DIR [--plot]``: re-run the planner on a recorded flight, without a vehicle.

Design decisions:

* The inputs of every decision are rebuilt **from the recorded sensor messages**, not copied
  from the decision log: the cell from the recorded motion-capture pose the runner used, the
  sensed window from the recorded vision observation it used (with the same pure
  :func:`~ground_station.mission_runner.sensed_window`), checked against the runner's
  selection rule. The decision log only says *when* each decision was taken and which
  messages it consumed.
* A fresh controller is built from the mission recorded in the MCAP file (attachment) with the
  recorded heuristic and fed every step in order (the controller has memory: G-state, known
  avoidance cells, the service requests it has served). The first difference, in the inputs or in the decision, is reported with
  the step, the field, and both values. ``deferred`` is compared like the rest; a
  recording made before decisions carried it counts as deferring nothing.
* Exit status: 0 every decision reproduced, 1 a difference, 2 bad input (no recording,
  unreadable file, mission invalid).
* A recording cut short (the run was killed) replays up to its last complete message:
  the report says how many messages were recovered and how many bytes were lost
  (``recovered``).
* ``--plot`` writes ``replay.png`` beside the recording and never overwrites the flight's
  own ``trajectory.png``; the cell path ends where motion capture last put the vehicle.
* ``--live [PORT]`` serves the recording over Foxglove's WebSocket protocol while the
  replay runs (:mod:`ground_station.replay_live`).
"""

from __future__ import annotations

import json
import logging
import sys
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ground_station.mission_runner import (
    Controller,
    decision_to_json,
    observation_fits,
    sensed_to_json,
    sensed_window,
)
from ground_station.recording_reader import Recording, RecordingError, read_recording
from rhtl.cli_options import MAX_SPEED, number_in, tcp_port
from rhtl.cli_usage import OneLineParser
from rhtl.grid import Cell
from rhtl.messages import MocapPose, Observation
from rhtl.mission import Mission, MissionError, load_mission, parse_mission

log = logging.getLogger(__name__)

REPLAY_PLOT = "replay.png"
LIVE_PORT = 8765  # Foxglove's default WebSocket port

COMPARED_FIELDS = (
    "cell",
    "next_cell",
    "target_cell",
    "d_star",
    "status",
    "reason",
    "serviced",
    "deferred",
)
# fields older recordings lack, with the value they stood for
_DEFAULTS: dict[str, Any] = {"deferred": []}


@dataclass
class ReplayReport:
    decisions: int = 0
    reproduced: int = 0
    first_difference: dict[str, Any] | None = None
    notes: list[str] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return self.first_difference is None and self.decisions > 0

    def to_json(self) -> dict[str, Any]:
        return {
            "ok": self.ok,
            "decisions": self.decisions,
            "reproduced": self.reproduced,
            "first_difference": self.first_difference,
            "notes": self.notes,
        }


def _same(a: Any, b: Any) -> bool:
    if isinstance(a, float) or isinstance(b, float):
        if a is None or b is None:
            return a is b
        return abs(float(a) - float(b)) <= 1e-9 * max(1.0, abs(float(a)))
    return bool(a == b)


def replay_decisions(mission: Mission, rec: Recording, controller: Controller) -> ReplayReport:
    """Feed the recorded inputs of every decision to ``controller``, compare the outputs."""
    report = ReplayReport(decisions=len(rec.decisions))
    observations: dict[Any, Observation] = {(o.frame_seq, o.t_s): o for o in rec.observations}
    grid = mission.grid
    for d in rec.decisions:
        step = d.get("step")

        def differ(what: str, recorded: Any, replayed: Any, step: Any = step) -> ReplayReport:
            report.first_difference = {
                "step": step,
                "field": what,
                "recorded": recorded,
                "replayed": replayed,
            }
            return report

        # the cell, from the recorded motion-capture pose
        recorded_cell = tuple(d["input_cell"])
        pose: MocapPose | None = (
            rec.pose_at(float(d["pose_t_s"])) if d.get("pose_t_s") is not None else None
        )
        if pose is None:
            return differ("input pose", f"pose at t={d.get('pose_t_s')}", "not in the recording")
        mocap_cell = grid.cell_at_enu_m(pose.pos_enu_m[0], pose.pos_enu_m[1])
        cell: Cell = mocap_cell if mocap_cell is not None else (recorded_cell[0], recorded_cell[1])
        if cell != recorded_cell:
            return differ("input cell (from mocap)", list(recorded_cell), list(cell))
        # the sensed window, from the recorded vision observation
        obs = observations.get((d.get("observation_seq"), d.get("observation_t_s")))
        if obs is None:
            return differ(
                "input observation", f"frame {d.get('observation_seq')}", "not in the recording"
            )
        if not observation_fits(obs, float(d["arrival_t_s"]), cell):
            return differ(
                "input observation",
                "sensed after arrival at the cell",
                f"exposed at {obs.t_s} (arrival {d['arrival_t_s']}, from {obs.vehicle_cell})",
            )
        sensed = sensed_window(mission, cell, obs)
        if sensed_to_json(sensed) != d["sensed"]:
            rec_map = {(x, y): lab for x, y, lab in d["sensed"]}
            diffs = [
                [c[0], c[1], rec_map.get(c), lab]
                for c, lab in sorted(sensed.items())
                if rec_map.get(c) != lab
            ]
            return differ(
                "input sensed window",
                "as recorded",
                f"differs at [x, y, recorded, replayed] {diffs[:5]}",
            )
        # the decision
        replayed = decision_to_json(controller.decide(cell, sensed))
        for key in COMPARED_FIELDS:
            recorded = d.get(key, _DEFAULTS.get(key))
            if not _same(recorded, replayed.get(key)):
                return differ(key, recorded, replayed.get(key))
        report.reproduced += 1
    if not rec.decisions:
        report.notes.append("the recording holds no planner decisions")
    return report


# the source that takes decisions: the planner, the mission model and the runner's sensed
# window (mission_runner builds what the planner is given)
_DECIDING_SOURCES = (
    "ground_station/planner",
    "ground_station/mission_runner.py",
    "rhtl/mission.py",
    "rhtl/grid.py",
)


def planner_fingerprint() -> str:
    """SHA-256 (first 16 hex digits) of the source that takes decisions
    (:data:`_DECIDING_SOURCES`): recorded with a run, so a replay that differs can tell "the
    planner code changed since" from "the planner is not deterministic"."""
    import hashlib

    import ground_station

    root = Path(ground_station.__file__).parent.parent
    h = hashlib.sha256()
    for src in _DECIDING_SOURCES:
        path = root / src
        for f in sorted(path.rglob("*.py")) if path.is_dir() else [path]:
            h.update(str(f.relative_to(root)).encode())
            h.update(f.read_bytes())
    return h.hexdigest()[:16]


def mission_of(rec: Recording, override: Path | None) -> Mission:
    if override is not None:
        return load_mission(override)
    text = rec.mission_text
    if text is None:
        raise MissionError(
            str(rec.path), "", "the recording carries no mission file; pass --mission"
        )
    return parse_mission(text, source=f"{rec.path}:mission.toml")


def default_controller_factory(mission: Mission, heuristic: str) -> Controller:
    from ground_station.planner.controller import RecedingHorizonController

    return RecedingHorizonController(mission, heuristic=heuristic)


def track_enu_m(rec: Recording) -> list[tuple[float, float]]:
    return [(p.pos_enu_m[0], p.pos_enu_m[1]) for p in rec.poses]


def visited_cells(
    decisions: Sequence[Mapping[str, Any]], last_cell: Cell | None = None
) -> list[Cell]:
    """The cells decisions were taken in, then the cell the last one sent the vehicle to
    when ``last_cell`` (where motion capture last saw it) says it got there."""
    cells: list[Cell] = []
    for d in decisions:
        c = (d["input_cell"][0], d["input_cell"][1])
        if not cells or cells[-1] != c:
            cells.append(c)
    if decisions and last_cell is not None:
        nxt = decisions[-1].get("next_cell")
        if nxt is not None and tuple(nxt) == last_cell and cells[-1] != last_cell:
            cells.append(last_cell)
    return cells


def sensed_requests(decisions: Sequence[Mapping[str, Any]]) -> dict[Cell, str]:
    """Every cell ever sensed holding a dynamic request (the last such label wins)."""
    out: dict[Cell, str] = {}
    for d in decisions:
        for x, y, lab in d.get("sensed", []):
            if lab not in ("free", "unknown"):
                out[(x, y)] = lab
    return out


def draw_trajectory(
    mission: Mission,
    visited: Sequence[Cell],
    track_enu: Sequence[tuple[float, float]],
    out: Path,
    title: str | None = None,
    sensed: Mapping[Cell, str] | None = None,
) -> Path:
    """Draw the paper's Fig. 3 for a run with the planner part's plotting function."""
    from ground_station.plot import plot_trajectory

    plot_trajectory(
        mission, out, cells=list(visited), track_enu_m=list(track_enu), sensed=sensed, title=title
    )
    return out


def main(argv: list[str]) -> int:
    ap = OneLineParser(
        prog="rhtl replay",
        description="Re-run the planner on a recorded flight and check every decision.",
    )
    ap.add_argument("run_dir", type=Path, help="a run directory (with run.mcap) or an .mcap file")
    ap.add_argument(
        "--plot", action="store_true", help="draw DIR/replay.png (beside the recording) from it"
    )
    ap.add_argument(
        "--live",
        nargs="?",
        type=tcp_port,
        const=LIVE_PORT,
        metavar="PORT",
        help=f"serve the recording over Foxglove WebSocket while replaying (default port {LIVE_PORT})",
    )
    ap.add_argument(
        "--mission", type=Path, help="use this mission file instead of the recorded one"
    )
    ap.add_argument(
        "--heuristic", choices=("adaptive", "manhattan"), help="override the recorded heuristic"
    )
    ap.add_argument(
        "--live-speed",
        type=number_in(0.0, MAX_SPEED, "replay speed", above=True),
        default=1.0,
        metavar="X",
        help="with --live: replay X times faster than recorded (default 1)",
    )
    try:
        args = ap.parse_args(argv)
    except SystemExit as exc:
        return int(exc.code or 0)
    return run_replay(
        args.run_dir,
        plot=args.plot,
        mission_path=args.mission,
        heuristic=args.heuristic,
        live_port=args.live,
        live_speed=args.live_speed,
    )


def _replay_fleet(
    rec: Recording, mission_path: Path | None, heuristic: str | None, out: Any
) -> int:
    """A fleet run (:mod:`ground_station.fleet_replay`)."""
    from ground_station.fleet_replay import JOURNAL_TOPIC, planner_for, replay_journal
    from ground_station.recording_reader import raw_messages
    from rhtl.fleet import load_fleet, parse_fleet

    meta = dict(rec.metadata.get("run", {}))
    if heuristic:
        meta["heuristic"] = heuristic
    try:
        if mission_path is not None:
            fleet = load_fleet(mission_path)
        elif rec.mission_text is not None:
            fleet = parse_fleet(rec.mission_text, source=f"{rec.path} (recorded mission)")
        else:
            raise RecordingError(f"{rec.path}: no mission attached; pass --mission FILE")
        planner = planner_for(fleet, meta)
    except (RecordingError, MissionError) as exc:
        print(f"rhtl replay: {exc}", file=sys.stderr)
        return 2
    entries = (json.loads(m.data) for m in raw_messages(rec.path) if m.topic == JOURNAL_TOPIC)
    doc = replay_journal(planner, entries)
    doc["fleet"] = list(fleet.names)
    print(json.dumps(doc), file=out)
    fd = doc["first_difference"]
    if fd is not None:
        print(
            f"rhtl replay: journal entry {fd['entry']} ({fd['vehicle']}): {fd['field']} differs: "
            f"recorded {fd['recorded']!r}, replayed {fd['replayed']!r}",
            file=sys.stderr,
        )
    return 0 if doc["ok"] and doc["decisions"] > 0 else 1


def run_replay(
    run_dir: Path,
    *,
    plot: bool = False,
    mission_path: Path | None = None,
    heuristic: str | None = None,
    controller_factory: Callable[[Mission, str], Controller] = default_controller_factory,
    out: Any = None,
    live_port: int | None = None,
    live_speed: float = 1.0,
) -> int:
    out = out or sys.stdout
    try:
        rec = read_recording(run_dir)
        if rec.metadata.get("run", {}).get("fleet") == "true":
            return _replay_fleet(rec, mission_path, heuristic, out)
        mission = mission_of(rec, mission_path)
    except (RecordingError, MissionError) as exc:
        print(f"rhtl replay: {exc}", file=sys.stderr)
        return 2
    if plot:
        from rhtl.cli_usage import unwritable

        why = unwritable(rec.path.parent / REPLAY_PLOT)
        if why:
            print(f"rhtl replay: --plot {rec.path.parent / REPLAY_PLOT}: {why}", file=sys.stderr)
            return 2
    if not rec.complete:
        print(f"rhtl replay: {rec.recovery_note()}", file=sys.stderr)
    if live_port is not None:
        from ground_station.replay_live import serve_recording

        try:
            serve_recording(rec, mission, live_port, speed=live_speed, out=sys.stderr)
        except OSError as exc:
            print(f"rhtl replay: --live {live_port}: {exc}", file=sys.stderr)
            return 2
    h = heuristic or rec.metadata.get("run", {}).get("heuristic", "adaptive")
    try:
        controller = controller_factory(mission, h)
    except Exception as exc:  # Unsatisfiable and friends: the recorded mission cannot be planned
        print(f"rhtl replay: cannot build the planner for {mission.source}: {exc}", file=sys.stderr)
        return 2
    report = replay_decisions(mission, rec, controller)
    recorded_fp = rec.metadata.get("run", {}).get("planner_fingerprint")
    if recorded_fp and recorded_fp != planner_fingerprint():
        report.notes.append(
            f"the planner source changed since the recording (fingerprint {recorded_fp} then, "
            f"{planner_fingerprint()} now): differences may come from the code, not the flight"
        )
    if not rec.complete:
        report.notes.append(rec.recovery_note())
    doc = report.to_json()
    doc["heuristic"] = h
    doc["recovered"] = {
        "complete": rec.complete,
        "messages": rec.messages,
        "unread_bytes": rec.unread_bytes,
        "damage": rec.damage,
    }
    if plot:
        run_path = rec.path.parent
        last = rec.poses[-1].pos_enu_m if rec.poses else None
        png = draw_trajectory(
            mission,
            visited_cells(
                rec.decisions,
                None if last is None else mission.grid.cell_at_enu_m(last[0], last[1]),
            ),
            track_enu_m(rec),
            run_path / REPLAY_PLOT,
            title=f"{mission.name} (replayed)",
            sensed=sensed_requests(rec.decisions),
        )
        doc["plot"] = str(png)
    print(json.dumps(doc), file=out)
    if report.first_difference is not None:
        fd = report.first_difference
        print(
            f"rhtl replay: step {fd['step']}: {fd['field']} differs: recorded {fd['recorded']!r}, "
            f"replayed {fd['replayed']!r}",
            file=sys.stderr,
        )
    return 0 if report.ok else 1
