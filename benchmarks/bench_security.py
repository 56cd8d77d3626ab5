"""Cost of zenoh security: mutual TLS with the access rules against plain TCP.

Two processes per run, as in a flight: a subscriber with the ground station's material
listens, a publisher with the mocap bridge's material connects and sends real
``MocapPose`` messages at 120 Hz, each stamped with ``time.monotonic()`` at the put (one
system clock for both processes); the subscriber's Python callback takes the latency.
Both open their sessions through ``rhtl.zenoh_config.open_session``, the code every command
uses. Runs alternate TCP and TLS.

Prints one JSON object; per mode, the medians over the runs (and every run):

* ``load_ms``: checking the role's material (``load_role_security``; TLS only);
* ``open_ms``: the publisher's ``open_session`` (connect, and for TLS the handshake);
* ``ready_ms``: from the start of that open until the publisher knows the subscriber
  (``matching_status``): when the first pose can be delivered;
* ``first_ms``: the latency of the first pose;
* ``p50_ms`` / ``p99_ms`` / ``max_ms``: pose latency after the first, ``lost``: poses sent
  and not received.

Interpreter start and ``import zenoh`` (a few hundred ms, the same for both) are not in it.

    python benchmarks/bench_security.py [--runs 3] [--seconds 10] [--rate 120]
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
SENTINEL_SEQ = 2**64 - 1  # the publisher's last message


def _percentile(xs: list[float], q: float) -> float:
    ys = sorted(xs)
    return ys[min(len(ys) - 1, max(0, math.ceil(q / 100.0 * len(ys)) - 1))]


def _security(lab: str, role: str):  # -> RoleSecurity | None, and how long it took
    if not lab:
        return None, None
    from rhtl.security.role_material import load_role_security

    t0 = time.perf_counter()
    sec = load_role_security(lab, role)
    return sec, (time.perf_counter() - t0) * 1e3


def child_subscriber(locator: str, lab: str, expected: int) -> int:
    from rhtl import keys
    from rhtl.messages import MocapPose
    from rhtl.zenoh_config import open_session

    sec, _ = _security(lab, "ground")
    session = open_session(listen=[locator], security=sec)
    latencies_ms: list[float] = []
    received: list[int] = []
    done = threading.Event()

    def on_pose(sample) -> None:
        now = time.monotonic()
        pose = MocapPose.from_bytes(sample.payload.to_bytes())
        if pose.seq == SENTINEL_SEQ:
            done.set()
            return
        latencies_ms.append((now - pose.t_s) * 1e3)
        received.append(pose.seq)

    sub = session.declare_subscriber(keys.mocap_pose(), on_pose)
    print(json.dumps({"event": "ready"}), flush=True)
    done.wait(timeout=expected / 60.0 + 60.0)
    sub.undeclare()
    session.close()
    print(json.dumps({"latencies_ms": latencies_ms, "seqs": received}), flush=True)
    return 0


def child_publisher(locator: str, lab: str, count: int, rate_hz: float) -> int:
    from rhtl import keys
    from rhtl.messages import MocapPose
    from rhtl.zenoh_config import open_session

    sec, load_ms = _security(lab, "mocap")
    t0 = time.perf_counter()
    session = open_session(connect=[locator], security=sec)
    open_ms = (time.perf_counter() - t0) * 1e3
    pub = session.declare_publisher(keys.mocap_pose())
    deadline = time.monotonic() + 30.0
    while not pub.matching_status.matching:
        if time.monotonic() > deadline:
            print(json.dumps({"error": "no subscriber within 30 s"}), flush=True)
            return 1
        time.sleep(0.0002)
    ready_ms = (time.perf_counter() - t0) * 1e3

    def put(seq: int) -> None:
        pub.put(MocapPose(time.monotonic(), (1.0, 2.0, 1.2), (1.0, 0.0, 0.0, 0.0), seq).to_bytes())

    start = time.monotonic()
    for seq in range(count):
        next_s = start + seq / rate_hz
        while (left := next_s - time.monotonic()) > 0:
            time.sleep(left)  # pacing the stream, not waiting for readiness
        put(seq)
    for _ in range(5):
        put(SENTINEL_SEQ)
        time.sleep(0.01)
    session.close()
    print(json.dumps({"load_ms": load_ms, "open_ms": open_ms, "ready_ms": ready_ms}), flush=True)
    return 0


def _child(*args: str) -> subprocess.Popen[str]:
    return subprocess.Popen(
        [sys.executable, str(Path(__file__).resolve()), "--child", *args],
        stdout=subprocess.PIPE,
        text=True,
        cwd=ROOT,
    )


def one_run(mode: str, lab: str, count: int, rate_hz: float) -> dict:
    from rhtl.processes import free_tcp_port

    locator = f"{'tls' if mode == 'tls' else 'tcp'}/127.0.0.1:{free_tcp_port()}"
    lab_arg = lab if mode == "tls" else ""
    sub = _child("sub", locator, lab_arg, str(count))
    assert sub.stdout is not None
    first = json.loads(sub.stdout.readline())
    assert first.get("event") == "ready", first
    pub = _child("pub", locator, lab_arg, str(count), str(rate_hz))
    pub_out, _ = pub.communicate(timeout=count / rate_hz + 90)
    sub_out, _ = sub.communicate(timeout=90)
    p = json.loads(pub_out.strip().splitlines()[-1])
    s = json.loads(sub_out.strip().splitlines()[-1])
    lat = s["latencies_ms"]
    seqs = s["seqs"]
    steady = [x for q, x in zip(seqs, lat, strict=True) if q != 0]
    return {
        "load_ms": None if p["load_ms"] is None else round(p["load_ms"], 2),
        "open_ms": round(p["open_ms"], 2),
        "ready_ms": round(p["ready_ms"], 2),
        "first_ms": round(lat[seqs.index(0)], 3) if 0 in seqs else None,
        "p50_ms": round(statistics.median(steady), 3),
        "p99_ms": round(_percentile(steady, 99), 3),
        "max_ms": round(max(steady), 3),
        "lost": count - len(set(seqs)),
    }


def _median(runs: list[dict], field: str):
    xs = [r[field] for r in runs if r[field] is not None]
    return round(statistics.median(xs), 3) if xs else None


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--seconds", type=float, default=10.0)
    ap.add_argument("--rate", type=float, default=120.0, help="poses a second (mocap: 120)")
    ap.add_argument("--child", nargs="+", help=argparse.SUPPRESS)
    a = ap.parse_args()
    if a.child:
        role, locator, lab, *rest = a.child
        if role == "sub":
            return child_subscriber(locator, lab, int(rest[0]))
        return child_publisher(locator, lab, int(rest[0]), float(rest[1]))

    from rhtl.security.lab_init import init_lab

    count = int(a.seconds * a.rate)
    runs: dict[str, list[dict]] = {"tcp": [], "tls": []}
    with tempfile.TemporaryDirectory() as tmp:
        lab = str(Path(tmp) / "lab")
        init_lab(lab)
        for _ in range(a.runs):
            for mode in ("tcp", "tls"):
                runs[mode].append(one_run(mode, lab, count, a.rate))
    fields = ("load_ms", "open_ms", "ready_ms", "first_ms", "p50_ms", "p99_ms", "max_ms", "lost")
    out = {
        "poses": count,
        "rate_hz": a.rate,
        **{mode: {**{f: _median(rs, f) for f in fields}, "runs": rs} for mode, rs in runs.items()},
    }
    print(json.dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
