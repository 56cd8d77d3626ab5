"""Fleet SITL benchmark: the real-time factor ``rhtl sitl FLEET.toml --speed max`` reaches
with 1, 2 and 4 vehicles (paper world), with and without cameras, and the CPU the SITL
process uses at ``--speed 1``. Prints one JSON document.

    python benchmarks/bench_sitl_fleet.py [--sim-seconds 10]

* ``rtf_max``: simulated seconds per wall second of :func:`sitl.app.run` (the loop the
  process runs) over a :class:`sitl.fleet.FleetSimulation` with a real zenoh session
  publishing every vehicle's mocap, frames, clock and floor. The vehicles are held at
  flight altitude by the benchmark (their autopilots are not armed; each step puts them
  back at 1.2 m at rest), so every camera renders the floor and the others as in flight.
* ``cpu_speed1``: ``rhtl sitl FLEET --speed 1 --duration T`` as a child process; CPU
  seconds (user + system, from ``wait4``) per simulated second, i.e. the share of one core
  (vehicles landed: rendering of landed vehicles is cheaper than in flight).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import threading
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
FLEETS = {1: "paper.toml", 2: "paper_fleet2.toml", 4: "paper_fleet4.toml"}


def rtf_max(n: int, camera: bool, sim_seconds: float) -> float:
    from rhtl.fleet import load_fleet
    from rhtl.zenoh_config import open_session
    from sitl.app import SitlOptions, run
    from sitl.fleet import FleetSimulation
    from sitl.mavlink_link import UdpUrl
    from sitl.testing import free_udp_port

    fleet = load_fleet(ROOT / "missions" / FLEETS[n])
    if not fleet.is_fleet:  # one vehicle through the same fleet code
        text = (ROOT / "missions" / "paper_fleet2.toml").read_text()
        from rhtl.fleet import parse_fleet

        fleet = parse_fleet(text[: text.index('[[vehicles]]\nname = "bravo"')])
    session = open_session(listen=[])
    opts = SitlOptions(
        mavlink=UdpUrl("udpout", "127.0.0.1", free_udp_port()),
        gcs=None,
        speed=None,
        camera=camera,
        duration_s=sim_seconds,
    )
    world = FleetSimulation(fleet, opts, session)
    subs = [session.declare_subscriber("rhtl/**", lambda _s: None)]
    step = world.step

    def held_step() -> None:
        step()
        for s in world.sims:
            st = s.vehicle.state
            st.pos_enu_m[2] = 1.2
            st.vel_enu_mps[:] = 0.0

    world.step = held_step  # type: ignore[method-assign]
    stop = threading.Event()
    t0 = time.perf_counter()
    run(world, stop)
    wall = time.perf_counter() - t0
    world.close()
    for s in subs:
        s.undeclare()
    session.close()
    return round(world.t_s / wall, 2)


def cpu_speed1(n: int, sim_seconds: float) -> dict:
    from sitl.testing import free_tcp_port, free_udp_port

    cmd = [sys.executable, "-m", "rhtl.cli", "sitl", str(ROOT / "missions" / FLEETS[n]),
           "--speed", "1", "--duration", str(sim_seconds), "--gcs", "none",
           "--mavlink", f"udpout:127.0.0.1:{free_udp_port()}",
           "--zenoh-listen", f"tcp/127.0.0.1:{free_tcp_port()}"]  # fmt: skip
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    assert proc.stdout is not None
    proc.stdout.readline()  # ready
    _, status, usage = os.wait4(proc.pid, 0)
    proc.returncode = os.waitstatus_to_exitcode(status)
    cpu = usage.ru_utime + usage.ru_stime
    return {"cpu_s": round(cpu, 2), "core_share": round(cpu / sim_seconds, 3)}


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--sim-seconds", type=float, default=10.0)
    args = ap.parse_args()
    out: dict = {"benchmark": "sitl_fleet", "cpus": os.cpu_count(), "runs": []}
    for n in (1, 2, 4):
        out["runs"].append(
            {
                "vehicles": n,
                "rtf_max_no_camera": rtf_max(n, False, args.sim_seconds),
                "rtf_max_camera": rtf_max(n, True, args.sim_seconds),
                "cpu_speed1_sitl_process": cpu_speed1(n, args.sim_seconds),
            }
        )
    print(json.dumps(out, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
