"""SITL benchmark: prints one JSON object.

* ``rtf_max_no_camera`` / ``rtf_max_camera``: simulated seconds per wall second of the SITL
  loop (:func:`sitl.app.run`, the same code ``rhtl sitl --speed max`` runs) while the vehicle
  flies (armed, taken off, holding), with MAVLink telemetry going out on a real UDP socket
  and mocap, clock, floor and camera frames published on a real zenoh session that a second
  session subscribes to. Targets: >= 20 without camera, >= 3 with the 30 Hz camera.
  ``rtf_cpu`` divides by the CPU time of the loop thread instead (the machine is shared:
  it says what an unloaded core gives).
* ``render_ms_per_frame``: mean wall time of one camera render (target <= 3 ms).
* ``mavlink_rtt_ms``: round trip on loopback between a pymavlink client and ``rhtl sitl
  --speed 1`` (a separate process): COMMAND_LONG → COMMAND_ACK and TIMESYNC → TIMESYNC,
  p50/p99 (target p99 <= 2 ms).

Usage: ``python benchmarks/bench_sitl.py [--sim-seconds 20] [--rtt-samples 300]``.
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
import sys
import threading
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
MISSION = ROOT / "missions" / "paper.toml"


def _percentile(xs: list[float], q: float) -> float:
    ys = sorted(xs)
    return ys[min(len(ys) - 1, max(0, math.ceil(q / 100.0 * len(ys)) - 1))]


def bench_rtf(camera: bool, sim_seconds: float) -> dict:
    import socket

    from rhtl import keys
    from rhtl.mission import load_mission
    from rhtl.zenoh_config import open_session
    from sitl.app import Simulation, SitlOptions, run
    from sitl.mavlink_link import UdpUrl
    from sitl.testing import free_tcp_port

    sink = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sink.bind(("127.0.0.1", 0))
    port = free_tcp_port()
    pub = open_session(listen=[f"tcp/127.0.0.1:{port}"])
    sub = open_session(connect=[f"tcp/127.0.0.1:{port}"])
    counts = {"frames": 0, "poses": 0}

    def on_frame(_s):
        counts["frames"] += 1

    def on_pose(_s):
        counts["poses"] += 1

    subs = [
        sub.declare_subscriber(keys.camera_frame(), on_frame),
        sub.declare_subscriber(keys.mocap_pose(), on_pose),
    ]
    try:
        options = SitlOptions(
            mavlink=UdpUrl("udpout", "127.0.0.1", sink.getsockname()[1]),
            gcs=None,
            speed=None,
            camera=camera,
        )
        sim = Simulation(load_mission(MISSION), options, pub)
        sim.core.arm()
        sim.core.takeoff(1.2)
        warm = 2.0
        while sim.t_s < warm:
            sim.step()
        t_sim0 = sim.t_s
        frames0, render0 = sim.frames_rendered, sim.render_s_total
        sim = _with_duration(sim, t_sim0 + sim_seconds)
        wall0, cpu0 = time.perf_counter(), time.thread_time()
        run(sim, threading.Event())
        wall, cpu = time.perf_counter() - wall0, time.thread_time() - cpu0
        frames = sim.frames_rendered - frames0
        out = {
            "rtf": round((sim.t_s - t_sim0) / wall, 2),
            # the same per CPU second of the loop thread: what an unloaded core gives
            "rtf_cpu": round((sim.t_s - t_sim0) / cpu, 2),
            "sim_s": round(sim.t_s - t_sim0, 2),
            "wall_s": round(wall, 3),
            "altitude_m": round(float(sim.vehicle.state.pos_enu_m[2]), 3),
        }
        if camera and frames:
            out["render_ms_per_frame"] = round(1e3 * (sim.render_s_total - render0) / frames, 3)
            out["frames"] = frames
        sim.close()
        return out
    finally:
        for s in subs:
            s.undeclare()
        sub.close()
        pub.close()
        sink.close()


def _with_duration(sim, duration_s: float):
    import dataclasses

    sim.options = dataclasses.replace(sim.options, duration_s=duration_s)
    return sim


def bench_rtt(samples: int) -> dict:
    from pymavlink import mavutil

    from sitl.testing import start_sitl

    with start_sitl(MISSION, speed=1.0) as h:
        conn = mavutil.mavlink_connection(h.pymavlink_url, source_system=245, source_component=190)
        conn.wait_heartbeat(timeout=10)
        cmd_ms: list[float] = []
        sync_ms: list[float] = []
        for i in range(samples):
            t0 = time.perf_counter()
            conn.mav.command_long_send(
                1, 1, 512, 0, 9999, 0, 0, 0, 0, 0, 0
            )  # REQUEST_MESSAGE of no such message: DENIED
            m = conn.recv_match(type="COMMAND_ACK", blocking=True, timeout=2.0)
            if m is not None:
                cmd_ms.append(1e3 * (time.perf_counter() - t0))
            ts1 = 1_000_000 + i
            t0 = time.perf_counter()
            conn.mav.timesync_send(0, ts1)
            deadline = time.monotonic() + 2.0
            while time.monotonic() < deadline:
                m = conn.recv_match(type="TIMESYNC", blocking=True, timeout=2.0)
                if m is not None and m.ts1 == ts1:
                    sync_ms.append(1e3 * (time.perf_counter() - t0))
                    break
        conn.close()

    def stats(xs: list[float]) -> dict:
        return {
            "n": len(xs),
            "p50": round(statistics.median(xs), 3),
            "p99": round(_percentile(xs, 99), 3),
            "max": round(max(xs), 3),
        }

    return {"command_ack": stats(cmd_ms), "timesync": stats(sync_ms)}


def main(argv: list[str]) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--sim-seconds", type=float, default=20.0)
    p.add_argument("--rtt-samples", type=int, default=300)
    args = p.parse_args(argv)
    no_cam = bench_rtf(False, args.sim_seconds)
    cam = bench_rtf(True, args.sim_seconds / 2)
    rtt = bench_rtt(args.rtt_samples)
    result = {
        "rtf_max_no_camera": no_cam["rtf"],
        "rtf_max_camera": cam["rtf"],
        "rtf_cpu_no_camera": no_cam["rtf_cpu"],
        "rtf_cpu_camera": cam["rtf_cpu"],
        "render_ms_per_frame": cam.get("render_ms_per_frame"),
        "mavlink_rtt_ms": rtt,
        "details": {"no_camera": no_cam, "camera": cam},
        "targets": {
            "rtf_max_no_camera": ">= 20",
            "rtf_max_camera": ">= 3",
            "render_ms_per_frame": "<= 3",
            "mavlink_rtt_p99_ms": "<= 2",
        },
    }
    print(json.dumps(result))
    return 0


if __name__ == "__main__":
    sys.path.insert(0, str(ROOT))
    sys.exit(main(sys.argv[1:]))
