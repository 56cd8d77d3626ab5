"""Vision benchmark: renderer and classifier speed, accuracy over a full mission's frames
(default and harder camera settings), a projector colour cast before and after
``rhtl vision calibrate``'s fit (hidden frames: another layout and other poses), a lens with
distortion, and frame-to-observation latency over zenoh with ``rhtl vision`` running as its
own process. Prints one JSON document.

    python benchmarks/bench_vision.py [--quick]

Accuracy counts every cell the classifier reports (cells fully in view) against the
floor's truth at that frame, raw per frame (no temporal fusion, which only helps).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import queue
import signal
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import asdict
from pathlib import Path

import cv2
import numpy as np

from rhtl import keys
from rhtl.frames import quat_from_euler, quat_multiply
from rhtl.messages import CameraFrame, MocapPose, Observation
from rhtl.mission import Mission
from rhtl.processes import free_tcp_port
from rhtl.zenoh_config import open_session
from sitl.camera import CameraConfig, FloorRenderer
from sitl.floor import Floor
from vision.classifier import CellClassifier
from vision.color_table import ColorTable
from vision.testing import (
    DISTORTED_CAMERA_TOML,
    PAPER_LIKE_MISSION_TOML,
    cell_flight,
    lawnmower_cells,
    paper_like_mission,
)


def pct(xs: list[float]) -> dict[str, float]:
    a = np.asarray(xs) * 1e3
    return {
        "p50": round(float(np.percentile(a, 50)), 3),
        "p99": round(float(np.percentile(a, 99)), 3),
        "max": round(float(a.max()), 3),
    }


def accuracy_run(
    mission: Mission,
    config: CameraConfig,
    cells: list,
    tilt_gain: float = 1.0,
    pose_noise_m: float = 0.0,
    pose_noise_rad: float = 0.0,
    seed: int = 0,
    classify_with: Mission | None = None,
    layout: dict | None = None,
) -> dict:
    """``classify_with``: the mission whose colours and camera vision uses (default the
    rendered one); ``layout``: a fixed floor instead of the mission's own."""
    floor = Floor(mission)
    renderer = FloorRenderer(mission, config, seed=seed)
    vm = classify_with or mission
    clf = CellClassifier(vm.grid, ColorTable.from_mission(vm), mount=vm.camera.mount)
    rng = np.random.default_rng(seed)
    n = correct = unknown = avoid_free = frames = 0
    confusions: dict[str, int] = {}
    render_s: list[float] = []
    classify_s: list[float] = []
    render_cpu_s: list[float] = []
    classify_cpu_s: list[float] = []
    max_tilt = 0.0
    for s in cell_flight(mission, cells, tilt_gain=tilt_gain):
        floor.update(s.t_s, s.pos_enu_m)
        truth = floor.labels() if layout is None else layout
        t0, c0 = time.perf_counter(), time.thread_time()
        img = renderer.render(truth, s.pos_enu_m, s.quat_enu_flu_wxyz, rng)
        render_s.append(time.perf_counter() - t0)
        render_cpu_s.append(time.thread_time() - c0)
        w = s.quat_enu_flu_wxyz[0]
        max_tilt = max(
            max_tilt, 2 * math.degrees(math.acos(min(1.0, math.hypot(w, s.quat_enu_flu_wxyz[3]))))
        )
        pos, q = s.pos_enu_m, s.quat_enu_flu_wxyz
        if pose_noise_m or pose_noise_rad:  # the classifier gets a slightly wrong pose
            pos = tuple(np.asarray(pos) + rng.normal(0, pose_noise_m, 3))
            dq = quat_from_euler(*rng.normal(0, pose_noise_rad, 3))
            q = quat_multiply(q, dq)
        t0, c0 = time.perf_counter(), time.thread_time()
        obs = clf.classify(img, renderer.model, pos, q)
        classify_s.append(time.perf_counter() - t0)
        classify_cpu_s.append(time.thread_time() - c0)
        frames += 1
        for o in obs:
            want = truth.get(o.cell, "free")
            n += 1
            correct += o.label == want
            unknown += o.label == "unknown"
            avoid_free += want in mission.spec.avoid and o.label == "free"
            if o.label != want:
                key = f"{want}->{o.label}"
                confusions[key] = confusions.get(key, 0) + 1
    return {
        "frames": frames,
        "cells_classified": n,
        "accuracy": round(correct / n, 6) if n else None,
        "unknown_rate": round(unknown / n, 6) if n else None,
        "avoid_reported_free": avoid_free,
        "confusions": confusions,
        "max_tilt_deg": round(max_tilt, 1),
        "render_ms": pct(render_s),
        "classify_ms": pct(classify_s),
        # CPU time of this thread (OpenCV limited to one thread): what the code costs,
        # without the preemption a shared machine adds to the wall times above
        "render_cpu_ms": pct(render_cpu_s),
        "classify_cpu_ms": pct(classify_cpu_s),
    }


CAST = 0.15  # projector white points of HSV saturation 0.15: warm west, cool east
PROJECTORS = CameraConfig(
    white_point_rgb=(1.0, 1.0 - CAST / 2, 1.0 - CAST),
    projector_regions=(((5, 0), (9, 11), (1.0 - CAST, 1.0 - CAST / 2, 1.0)),),
)
REGION = '[colors]\n[[colors.region]]\nname = "east"\ncells = [[5, 0], [9, 11]]\n'


def pattern(mission: Mission, shift: int) -> dict:
    names = [n for n in mission.color_table if n != "free"]
    return {
        c: names[(c[0] + 2 * c[1] + shift) % len(names)]
        for c in mission.grid.cells()
        if (c[0] + c[1] + shift) % 3 == 0
    }


def colour_cast(quick: bool) -> dict:
    """A 15 % cast: nominal colours, then a table calibrated on layout A (every 8th frame of
    the first 60 cells), both judged on layout B over the rest of the mission."""
    import dataclasses

    from vision.calibration import ColorCalibrator

    mission = paper_like_mission(REGION)
    cells = lawnmower_cells(mission)
    calib, hidden = pattern(mission, 0), pattern(mission, 1)
    r = FloorRenderer(mission, PROJECTORS, seed=1)
    rng = np.random.default_rng(2)
    cal = ColorCalibrator(mission, calib)
    t0 = time.perf_counter()
    for s in list(cell_flight(mission, cells[:60]))[::8]:
        img = r.render(calib, s.pos_enu_m, s.quat_enu_flu_wxyz, rng)
        cal.add_frame(img, r.model, s.pos_enu_m, s.quat_enu_flu_wxyz)
    fit = cal.fit()
    fit_s = time.perf_counter() - t0
    calibrated = dataclasses.replace(mission, colors=fit.colors)
    part = cells[50 : 80 if quick else None]
    out = {"calibration_frames": fit.frames, "calibration_s": round(fit_s, 2)}
    for name, vm in [("nominal", mission), ("calibrated", calibrated)]:
        res = accuracy_run(mission, PROJECTORS, part, seed=7, classify_with=vm, layout=hidden)
        for key in ("render_ms", "render_cpu_ms"):
            del res[key]
        out[name] = res
    return out


def zenoh_latency(mission: Mission, frames: int) -> dict:
    """Frames at 30 Hz (wall) to ``rhtl vision`` in its own process; latency from just
    before the frame's put to the observation's arrival back here."""
    endpoint = f"tcp/127.0.0.1:{free_tcp_port()}"
    session = open_session(listen=[endpoint])
    arrivals: dict[int, float] = {}
    got = threading.Condition()

    def on_obs(sample) -> None:
        o = Observation.from_bytes(sample.payload.to_bytes())
        with got:
            arrivals[o.frame_seq] = time.perf_counter()
            got.notify_all()

    sub = session.declare_subscriber(keys.vision_observation(), on_obs)
    with tempfile.TemporaryDirectory() as tmp:
        mfile = Path(tmp) / "m.toml"
        mfile.write_text(PAPER_LIKE_MISSION_TOML)
        proc = subprocess.Popen(
            [sys.executable, "-m", "rhtl.cli", "vision", str(mfile), "--zenoh-connect", endpoint],
            stdout=subprocess.PIPE,
            text=True,
        )
        try:
            ready: queue.Queue[str] = queue.Queue()
            threading.Thread(target=lambda: ready.put(proc.stdout.readline()), daemon=True).start()  # type: ignore[union-attr]
            ready.get(timeout=30)
            renderer = FloorRenderer(mission)
            floor = Floor(mission)
            rng = np.random.default_rng(1)
            frame_pub = session.declare_publisher(keys.camera_frame())
            pose_pub = session.declare_publisher(keys.mocap_pose())
            samples = list(cell_flight(mission, lawnmower_cells(mission)))
            sent: dict[int, float] = {}
            # warm-up until connected
            seq = 0
            while True:
                s = samples[0]
                pose_pub.put(MocapPose(s.t_s, s.pos_enu_m, s.quat_enu_flu_wxyz).to_bytes())
                img = renderer.render(floor.labels(), s.pos_enu_m, s.quat_enu_flu_wxyz, rng)
                frame_pub.put(
                    CameraFrame(
                        s.t_s + 1e-3 * seq, 10**6 + seq, renderer.intrinsics, img
                    ).to_bytes()
                )
                seq += 1
                with got:
                    if got.wait_for(lambda: arrivals, timeout=0.2):
                        break
                if seq > 150:
                    raise RuntimeError("rhtl vision never answered")
            t_base = 10.0
            next_wall = time.perf_counter()
            for i in range(frames):
                s = samples[i % len(samples)]
                t = t_base + i / 30.0
                floor.update(t, s.pos_enu_m)
                img = renderer.render(floor.labels(), s.pos_enu_m, s.quat_enu_flu_wxyz, rng)
                frame = CameraFrame(t, i, renderer.intrinsics, img).to_bytes()
                pose_pub.put(MocapPose(t, s.pos_enu_m, s.quat_enu_flu_wxyz, i).to_bytes())
                next_wall += 1 / 30.0
                time.sleep(max(0.0, next_wall - time.perf_counter()))  # pacing only
                sent[i] = time.perf_counter()
                frame_pub.put(frame)
            with got:
                got.wait_for(lambda: all(i in arrivals for i in range(frames)), timeout=5.0)
            lat = [arrivals[i] - sent[i] for i in range(frames) if i in arrivals]
            out = {"frames": frames, "observations": len(lat), "latency_ms": pct(lat)}
        finally:
            proc.send_signal(signal.SIGTERM)
            try:
                proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                proc.kill()
    sub.undeclare()
    session.close()
    return out


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true", help="fewer frames")
    ap.add_argument("--latency-only", action="store_true", help="only the zenoh latency")
    a = ap.parse_args()
    cv2.setNumThreads(1)  # the budgets are for one core
    mission = paper_like_mission()
    if a.latency_only:
        out = {"load_avg_1m": os.getloadavg()[0], "zenoh_process": zenoh_latency(mission, 900)}
        print(json.dumps(out, indent=1))
        return 0
    full = lawnmower_cells(mission)
    part = full[: 30 if a.quick else 60]
    default = CameraConfig()
    result: dict = {
        "load_avg_1m_at_start": os.getloadavg()[0],
        "mission": f"{mission.grid.size[0]}x{mission.grid.size[1]} cells of {mission.grid.cell_m} m, "
        f"window {mission.vehicle.sensing}, altitude {mission.vehicle.altitude_m} m",
        "camera_default": asdict(default),
        "default_full_mission": accuracy_run(mission, default, part if a.quick else full),
    }
    harder = {
        "noise_std_12": (CameraConfig(noise_std=12.0), 1.0, 0.0, 0.0),
        "dim_gain_0.3": (CameraConfig(gain=0.3), 1.0, 0.0, 0.0),
        "dim_0.25_noise_8": (CameraConfig(gain=0.25, noise_std=8.0), 1.0, 0.0, 0.0),
        "blur_2.5px": (CameraConfig(blur_sigma_px=2.5), 1.0, 0.0, 0.0),
        "washout_ambient_0.6": (CameraConfig(ambient=0.6), 1.0, 0.0, 0.0),
        "washout_0.8_noise_6": (CameraConfig(ambient=0.8, noise_std=6.0), 1.0, 0.0, 0.0),
        "strong_tilt_x3": (default, 3.0, 0.0, 0.0),
        "strong_tilt_x5": (default, 5.0, 0.0, 0.0),
        "pose_error_3cm_1deg": (default, 1.0, 0.03, math.radians(1.0)),
        "pose_error_8cm_3deg": (default, 1.0, 0.08, math.radians(3.0)),
        "all_hard": (
            CameraConfig(
                gain=0.4,
                noise_std=10.0,
                blur_sigma_px=1.5,
                brightness_var=0.3,
                illumination_gradient=0.5,
                ambient=0.4,
            ),
            3.0,
            0.02,
            math.radians(1.0),
        ),
    }
    result["harder"] = {}
    for name, (cfg, tilt, pn, pr) in harder.items():
        r = accuracy_run(
            mission, cfg, part, tilt_gain=tilt, pose_noise_m=pn, pose_noise_rad=pr, seed=3
        )
        for key in ("render_ms", "classify_ms", "render_cpu_ms", "classify_cpu_ms"):
            del r[key]
        result["harder"][name] = r
    result["colour_cast_15pc"] = colour_cast(a.quick)
    lens = paper_like_mission(DISTORTED_CAMERA_TOML)
    result["distorted_lens_offset_tilted_mount"] = accuracy_run(lens, default, part, seed=5)
    result["zenoh_process"] = zenoh_latency(mission, 300 if a.quick else 900)
    result["load_avg_1m_at_end"] = os.getloadavg()[0]  # the machine is shared: context
    print(json.dumps(result, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
