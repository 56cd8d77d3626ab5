"""``rhtl vision`` and ``rhtl vision classify`` as real processes."""

from __future__ import annotations

import json
import queue
import signal
import subprocess
import sys
import threading
from pathlib import Path

import cv2
import numpy as np
import pytest

from rhtl import keys
from rhtl.frames import quat_from_euler
from rhtl.messages import CameraFrame, MocapPose, Observation
from rhtl.processes import free_tcp_port
from rhtl.zenoh_config import open_session
from sitl.camera import FloorRenderer
from sitl.floor import Floor
from vision.testing import PAPER_LIKE_MISSION_TOML, paper_like_mission

pytestmark = pytest.mark.slow  # starts processes (the bridge, rhtl vision)

RHTL = [sys.executable, "-m", "rhtl.cli", "vision"]


def rhtl_vision(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([*RHTL, *args], capture_output=True, text=True, timeout=60)


@pytest.fixture
def mission_file(tmp_path: Path) -> Path:
    p = tmp_path / "m.toml"
    p.write_text(PAPER_LIKE_MISSION_TOML)
    return p


def test_classify_one_image(tmp_path: Path, mission_file: Path) -> None:
    m = paper_like_mission()
    r = FloorRenderer(m)
    pos, q = (2.7, 5.1, 1.0), quat_from_euler(0.1, -0.05, 0.3)  # over c4,8
    labels = Floor(m).labels()
    img_path = tmp_path / "frame.png"
    cv2.imwrite(str(img_path), r.render(labels, pos, q, np.random.default_rng(0)))
    k = r.intrinsics
    pose = ",".join(str(v) for v in (*pos, *q))
    res = rhtl_vision(
        "classify",
        str(img_path),
        "--mission",
        str(mission_file),
        "--pose",
        pose,
        "--intrinsics",
        f"{k.fx},{k.fy},{k.cx},{k.cy}",
    )
    assert res.returncode == 0, res.stderr
    doc = json.loads(res.stdout)
    assert doc["vehicle_cell"] == [4, 8]
    assert len(doc["cells"]) >= 20
    for c in doc["cells"]:
        assert c["label"] == labels.get(tuple(c["cell"]), "free")
        assert 0.0 <= c["confidence"] <= 1.0
    assert {"unsafe", "upload"} <= {c["label"] for c in doc["cells"]}
    # default intrinsics are the SITL camera's for this image size
    res2 = rhtl_vision("classify", str(img_path), "--mission", str(mission_file), "--pose", pose)
    assert res2.returncode == 0 and json.loads(res2.stdout) == doc


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--pose", "1,2,3"], "--pose '1,2,3': expected 7 comma-separated numbers"),
        (["--pose", "1,2,0,1,0,0,0"], "must be above the floor"),
        (["--pose", "1,2,1,0,0,0,0"], "quaternion (qw,qx,qy,qz) is zero"),
        (["--pose", "900,2,1,1,0,0,0"], "no grid cell is fully in view"),
        (["--pose", "2,2,1,1,0,0,0", "--intrinsics", "1,2"], "--intrinsics '1,2': expected 4"),
    ],
)
def test_classify_bad_input(
    tmp_path: Path, mission_file: Path, args: list[str], message: str
) -> None:
    img = tmp_path / "f.png"
    cv2.imwrite(str(img), np.full((240, 320, 3), 200, np.uint8))
    res = rhtl_vision("classify", str(img), "--mission", str(mission_file), *args)
    assert res.returncode == 2
    assert message in res.stderr and "Traceback" not in res.stderr
    assert len(res.stderr.strip().splitlines()) == 1


def test_classify_bad_files(tmp_path: Path, mission_file: Path) -> None:
    res = rhtl_vision(
        "classify",
        str(tmp_path / "none.png"),
        "--mission",
        str(mission_file),
        "--pose",
        "1,1,1,1,0,0,0",
    )
    assert res.returncode == 2 and "not a readable image file" in res.stderr
    bad = tmp_path / "clash.toml"
    bad.write_text(
        PAPER_LIKE_MISSION_TOML + '[colors]\nassist = "#00a0a0"\nextinguish = "#00dddd"\n'
    )
    res = rhtl_vision(
        "classify", str(tmp_path / "none.png"), "--mission", str(bad), "--pose", "1,1,1,1,0,0,0"
    )
    assert res.returncode == 2 and "clashes with" in res.stderr and "Traceback" not in res.stderr
    res = rhtl_vision(str(bad), "--zenoh-connect", "tcp/127.0.0.1:1")
    assert res.returncode == 2 and "clashes with" in res.stderr
    res = rhtl_vision(str(tmp_path / "missing.toml"))
    assert res.returncode == 2 and "no such file" in res.stderr
    res = rhtl_vision(str(mission_file), "--vehicle", "a/b")
    assert res.returncode == 2 and "--vehicle" in res.stderr


def test_vision_process_cli_over_zenoh(mission_file: Path) -> None:
    m = paper_like_mission()
    endpoint = f"tcp/127.0.0.1:{free_tcp_port()}"
    session = open_session(listen=[endpoint])
    got: queue.Queue[Observation] = queue.Queue()
    sub = session.declare_subscriber(
        keys.vision_observation("uav1"),
        lambda s: got.put(Observation.from_bytes(s.payload.to_bytes())),
    )
    proc = subprocess.Popen(
        [*RHTL, str(mission_file), "--zenoh-connect", endpoint, "--vehicle", "uav1"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        ready: queue.Queue[str] = queue.Queue()
        threading.Thread(target=lambda: ready.put(proc.stdout.readline()), daemon=True).start()  # type: ignore[union-attr]
        assert "ready" in ready.get(timeout=30)
        r = FloorRenderer(m)
        pos = (*m.grid.center_enu_m((3, 7)), 1.0)
        img = r.render(Floor(m).labels(), pos, (1, 0, 0, 0), np.random.default_rng(0))
        frame_pub = session.declare_publisher(keys.camera_frame("uav1"))
        pose_pub = session.declare_publisher(keys.mocap_pose("uav1"))
        obs = None
        for seq in range(100):  # until the peers have found each other
            t = 0.1 * seq
            pose_pub.put(MocapPose(t, pos, (1, 0, 0, 0)).to_bytes())
            frame_pub.put(CameraFrame(t, seq, r.intrinsics, img).to_bytes())
            try:
                obs = got.get(timeout=0.2)
                if obs.cells:
                    break
            except queue.Empty:
                continue
        assert obs is not None and obs.vehicle_cell == (3, 7)
        assert {c.cell: c.label for c in obs.cells}[(3, 7)] == "unsafe"
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(timeout=20) == 0
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(timeout=10)
        sub.undeclare()
        session.close()
