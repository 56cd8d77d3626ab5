"""Flight-interface benchmark on the bundled SITL: a 40-cell path with turns.

Prints one JSON object: ``max_excursion_m`` (largest distance by which the mocap track left
current ∪ target over the path), setpoint period p50/p99 and jitter (simulated-clock ms),
mocap-to-setpoint latency p50/p99 (wall ms from a pose's arrival to the first setpoint built
from it), cell-to-cell time (simulated s) for the mission's cells, and the failsafes.

    python benchmarks/bench_flight.py [--speed 4] [--cells 40] [--autopilot px4|ardupilot]
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]


def serpentine(start: tuple[int, int], size: tuple[int, int], moves: int) -> list[tuple[int, int]]:
    """A boustrophedon path of ``moves`` adjacent moves from ``start`` (north/south legs,
    one step east between legs), so it turns every few cells."""
    x, y = start
    path: list[tuple[int, int]] = []
    north = True
    while len(path) < moves:
        ny = y + (1 if north else -1)
        if 0 <= ny < size[1] - 1 and ny >= 1:
            y = ny
        else:
            x += 1
            north = not north
            if x >= size[0]:
                raise ValueError("grid too small for the path")
        path.append((x, y))
    return path


def main(argv: list[str]) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--mission", default=str(ROOT / "missions" / "paper.toml"))
    p.add_argument("--speed", type=float, default=4.0)
    p.add_argument("--cells", type=int, default=40)
    p.add_argument("--autopilot", choices=("px4", "ardupilot"), default="px4")
    args = p.parse_args(argv)

    from onboard.flight_interface import FlightAborted, FlightInterface
    from onboard.mavlink_backend import MavlinkBackend
    from onboard.mocap_forwarder import MocapSubscriber
    from rhtl.clock_source import follow_sim_clock
    from rhtl.mission import load_mission
    from rhtl.zenoh_config import open_session
    from sitl.testing import start_sitl

    mission = load_mission(args.mission)
    # the strict SITL is a vehicle out of the box until given the lab's parameter set
    lab = (
        ROOT
        / "onboard"
        / "params"
        / ("px4_mocap.params" if args.autopilot == "px4" else "ardupilot_mocap.parm")
    )
    extra = ["--params", str(lab)] if lab.exists() else []
    path = serpentine(mission.vehicle.start, mission.grid.size, args.cells)
    out: dict[str, object] = {
        "bench": "flight",
        "speed": args.speed,
        "autopilot": args.autopilot,
        "cells": len(path),
    }
    wall0 = time.monotonic()
    with start_sitl(
        args.mission,
        speed=args.speed,
        autopilot=args.autopilot,
        extra_args=extra,
        timeout_s=60,
        env={"RHTL_LOG": "INFO"},
    ) as handle:
        session = open_session(connect=[handle.zenoh_endpoint])
        try:
            clock, _clock_sub = follow_sim_clock(session, 30.0)
            poses = MocapSubscriber(session, clock)
            poses.wait_first(20.0)
            backend = MavlinkBackend(handle.mavlink_client_url, clock)
            fi = FlightInterface(
                backend, mission.grid, mission.vehicle.altitude_m, clock, poses, session=session
            )
            times: list[float] = []
            try:
                last = fi.take_off().t_s
                for cell in path:
                    r = fi.fly_to(cell)
                    times.append(r.t_s - last)
                    last = r.t_s
                out["status"] = "ok"
            except FlightAborted as exc:
                out["status"], out["reason"] = "aborted", exc.reason
            finally:
                fi.land()
                backend.close()
            stats = fi.stats.to_json_dict()
            out.update({k: stats[k] for k in (
                "max_excursion_m", "setpoint_hz", "setpoint_period_ms_p50", "setpoint_period_ms_p99",
                "setpoint_jitter_ms", "mocap_to_setpoint_ms_p50", "mocap_to_setpoint_ms_p99", "setpoint_compute_ms_p99",
                "failsafes",
            )})  # fmt: skip
            ct = np.array(times) if times else np.array([np.nan])
            out["cells_reached"] = len(times)
            out["cell_m"] = mission.grid.cell_m
            out["cell_to_cell_s_mean"] = round(float(np.mean(ct)), 3)
            out["cell_to_cell_s_p50"] = round(float(np.median(ct)), 3)
            out["cell_to_cell_s_max"] = round(float(np.max(ct)), 3)
        finally:
            session.close()
        if out.get("status") != "ok":
            print(handle.stderr_text()[-3000:], file=sys.stderr)
    out["wall_s"] = round(time.monotonic() - wall0, 1)
    print(json.dumps(out))
    return 0 if out.get("status") == "ok" else 1


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
