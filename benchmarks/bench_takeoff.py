"""Start-to-airborne time of the flight interface on the bundled SITL, both autopilots.

From ``FlightInterface.take_off()`` being called (link open, motion capture arriving) to its
return (climbed, in OFFBOARD/GUIDED, settled over the start cell), in simulated seconds and
wall seconds, with the moments the safety monitor records: ready (the start sequence done:
streams, estimator, EKF origin, home), armed and taking off, flying. The SITL is started
with the shipped mocap-lab parameter set when it knows ``--params`` (the strict SITL);
older SITLs have no parameters to load. Prints one JSON object.

    python benchmarks/bench_takeoff.py [--speed 2] [--runs 3] [--autopilot px4|ardupilot|both]
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
LAB = {"px4": "px4_mocap.params", "ardupilot": "ardupilot_mocap.parm"}


def one_run(autopilot: str, speed: float) -> dict[str, float]:
    from onboard.flight_interface import FlightInterface
    from onboard.mavlink_backend import MavlinkBackend
    from onboard.mocap_forwarder import MocapSubscriber
    from rhtl.clock_source import follow_sim_clock
    from rhtl.mission import load_mission
    from rhtl.zenoh_config import open_session
    from sitl.testing import start_sitl

    mission_path = ROOT / "missions" / "paper.toml"
    mission = load_mission(mission_path)
    strict = (ROOT / "sitl" / "params.py").exists()
    extra = ["--params", str(ROOT / "onboard" / "params" / LAB[autopilot])] if strict else []
    with start_sitl(
        mission_path, speed=speed, autopilot=autopilot, extra_args=extra, timeout_s=60
    ) as h:
        session = open_session(connect=[h.zenoh_endpoint])
        try:
            clock, _sub = follow_sim_clock(session, 30.0)
            poses = MocapSubscriber(session, clock)
            poses.wait_first(20.0)
            backend = MavlinkBackend(h.mavlink_client_url, clock)
            fi = FlightInterface(backend, mission.grid, mission.vehicle.altitude_m, clock, poses)
            t0, w0 = clock.now_s(), time.monotonic()
            try:
                fi.take_off()
                sim_s, wall_s = clock.now_s() - t0, time.monotonic() - w0
            finally:
                fi.land()
                backend.close()
            at = {t["to"]: t["t_s"] - t0 for t in fi.stats.transitions}
        finally:
            session.close()
    return {
        "airborne_sim_s": round(sim_s, 3),
        "airborne_wall_s": round(wall_s, 3),
        "ready_sim_s": round(at["arming"], 3),
        "taking_off_sim_s": round(at["taking_off"], 3),
        "flying_sim_s": round(at["flying"], 3),
    }


def main(argv: list[str]) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--speed", type=float, default=2.0)
    p.add_argument("--runs", type=int, default=3)
    p.add_argument("--autopilot", choices=("px4", "ardupilot", "both"), default="both")
    args = p.parse_args(argv)
    out: dict[str, object] = {"bench": "takeoff", "speed": args.speed, "runs": args.runs}
    for ap in ("px4", "ardupilot") if args.autopilot == "both" else (args.autopilot,):
        runs = [one_run(ap, args.speed) for _ in range(args.runs)]
        out[ap] = {k: statistics.median(r[k] for r in runs) for k in runs[0]}
        out[ap + "_runs"] = runs
    print(json.dumps(out))
    return 0


if __name__ == "__main__":
    sys.path.insert(0, str(ROOT))
    sys.exit(main(sys.argv[1:]))
