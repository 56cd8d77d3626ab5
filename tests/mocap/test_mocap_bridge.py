"""`rhtl mocap-bridge` and `--mocap URL`: the URL grammar, each system's axes against known
rotations, the libmotioncapture worker (its mock end to end; no server never freezes us),
NatNet, and missing extras refused before anything starts."""

from __future__ import annotations

import importlib.util
import itertools
import math
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from mocap.backend import RawPose
from mocap.bridge import MocapBridge
from mocap.natnet_bridge import NatNetSource, natnet_to_pose
from rhtl import keys
from rhtl.clock import ManualClock
from rhtl.frames import mocap_pose_to_enu, quat_from_euler, quat_to_euler
from rhtl.messages import MocapPose
from rhtl.mocap_urls import MocapUrlError, parse_mocap_url, require_extra
from rhtl.processes import free_tcp_port

pytestmark = pytest.mark.slow  # starts processes (the bridge, rhtl vision)

REPO = Path(__file__).resolve().parents[2]
HAS_MC = importlib.util.find_spec("motioncapture") is not None
HAS_NATNET = importlib.util.find_spec("natnet") is not None
needs_mc = pytest.mark.skipif(
    not HAS_MC,
    reason="the motioncapture extra is not installed (pip install 'rhtl[motioncapture]'; CI installs it)",
)
needs_natnet = pytest.mark.skipif(
    not HAS_NATNET,
    reason="the natnet extra is not installed (pip install 'rhtl[natnet]'; CI installs it)",
)
C, S = math.cos(math.pi / 4), math.sin(math.pi / 4)


def rhtl(*args: str, timeout: float = 60, env: dict | None = None) -> subprocess.CompletedProcess:
    import os

    return subprocess.run(
        [sys.executable, "-m", "rhtl.cli", *args],
        capture_output=True,
        text=True,
        timeout=timeout,
        cwd=REPO,
        env={**os.environ, **(env or {})},
    )


def same_rotation(a, b) -> bool:
    return abs(abs(float(np.dot(a, b))) - 1.0) < 1e-9


# ----------------------------------------------------------------------------- URLs


def test_the_url_grammar() -> None:
    u = parse_mocap_url("vicon://192.168.1.5:801?object=quad")
    assert (u.system.name, u.host, u.port, u.body, u.up_axis) == (
        "vicon",
        "192.168.1.5",
        801,
        "quad",
        "z",
    )
    u = parse_mocap_url("natnet://10.0.0.2?rigid_body=3&up_axis=z&unicast=1&local=10.0.0.5")
    assert (u.body, u.up_axis, u.unicast, u.local) == ("3", "z", True, "10.0.0.5")
    assert (
        parse_mocap_url("natnet://10.0.0.2").body == "1"
        and parse_mocap_url("natnet://h").up_axis == "y"
    )
    assert parse_mocap_url("optitrack://h?object=cf1").up_axis == "y"
    assert parse_mocap_url("vrpn://h?object=cf1&up_axis=y").up_axis == "y"
    assert parse_mocap_url("mock://?object=q&pose=1,2,3,1,0,0,0&rate=120").pose == (
        1,
        2,
        3,
        1,
        0,
        0,
        0,
    )
    for url, needle in [
        ("vicon://h", r"which rigid body\? add \?object=NAME"),
        ("vicon://h?object=q&up_axis=y", "Z up only"),
        ("natnet://h?rigid_body=quad", "Motive's streaming id"),
        ("natnet://h?fps=100", "unknown parameter 'fps'"),
        ("natnet://h:1510", "takes no port"),
        ("optitrak://h", "expected natnet://HOST"),
        ("qualisys://?object=q", "no host"),
        ("mock://?object=q&pose=1,2,3", "pose: expected x,y,z,qw,qx,qy,qz"),
        ("mock://?object=q&pose=0,0,0,1,0,0,0&rate=0", "rate: expected an integer 1..1000"),
        ("vicon://h:99999?object=q", "out of range"),
    ]:
        with pytest.raises(MocapUrlError, match=needle):
            parse_mocap_url(url)


def _hide(tmp_path: Path, module: str) -> dict[str, str]:
    """An environment in which ``import module`` fails, as without the extra."""
    d = tmp_path / "hide"
    (d / module).mkdir(parents=True)
    (d / module / "__init__.py").write_text(f"raise ImportError('no {module} here')\n")
    return {"PYTHONPATH": f"{d}"}


@pytest.mark.parametrize(
    ("url", "extra"),
    [("vicon://127.0.0.1?object=quad", "motioncapture"), ("natnet://127.0.0.1", "natnet")],
)
def test_a_missing_extra_is_refused_before_anything_starts(
    tmp_path: Path, url: str, extra: str
) -> None:
    env = _hide(tmp_path, extra)
    proc = rhtl("mocap-bridge", url, env=env)
    assert proc.returncode == 2
    assert proc.stderr.count("\n") == 1 and f"pip install 'rhtl[{extra}]'" in proc.stderr
    mission = tmp_path / "m.toml"
    mission.write_text((REPO / "missions" / "paper.toml").read_text())
    t0 = time.monotonic()
    proc = rhtl(
        "run",
        str(mission),
        "--autopilot",
        "udpin://127.0.0.1:14540",
        "--mocap",
        url,
        "--record",
        str(tmp_path / "run"),
        env=env,
    )
    assert proc.returncode == 2, proc.stderr
    assert f"pip install 'rhtl[{extra}]'" in proc.stderr and len(proc.stderr.splitlines()) == 1
    assert not (tmp_path / "run").exists() and time.monotonic() - t0 < 20


def test_require_extra_names_the_install(monkeypatch) -> None:
    monkeypatch.setitem(sys.modules, "motioncapture", None)
    with pytest.raises(MocapUrlError, match=r"pip install 'rhtl\[motioncapture\]'"):
        require_extra(parse_mocap_url("qualisys://h?object=q"))


# ----------------------------------------------------------------------------- axes


def test_y_up_axes_by_known_rotations() -> None:
    """Motive Y up: x east, y up, z south. A body facing north has turned +90 degrees about
    Motive's up axis (forward x -> -z); in ENU that is yaw +90 degrees."""
    pos, q = mocap_pose_to_enu((1.0, 0.5, -2.0), (C, 0.0, S, 0.0), "y")
    assert pos == pytest.approx((1.0, 2.0, 0.5))
    assert same_rotation(q, (C, 0.0, 0.0, S))
    # right wing down by 0.3 rad: about the body's forward axis, in both frames
    roll = (math.cos(0.15), math.sin(0.15), 0.0, 0.0)
    assert same_rotation(mocap_pose_to_enu((0, 0, 0), roll, "y")[1], quat_from_euler(0.3, 0.0, 0.0))
    # nose down by 0.2 rad: Motive turns forward (x) towards down (-y) about its z (south)
    # axis by -0.2; FLU pitches +0.2 about its left (north when facing east) axis
    nose = (math.cos(-0.1), 0.0, 0.0, math.sin(-0.1))
    assert same_rotation(mocap_pose_to_enu((0, 0, 0), nose, "y")[1], quat_from_euler(0.0, 0.2, 0.0))
    # Z up (Vicon, QTM, Motive set to Z): identity
    q0 = quat_from_euler(0.1, -0.2, 2.0)
    assert same_rotation(mocap_pose_to_enu((1, 2, 3), q0, "z")[1], q0)


def test_natnet_quaternions_are_xyzw() -> None:
    p = natnet_to_pose((1.0, 0.5, -2.0), (0.0, S, 0.0, C), 3.0, 5, "y")
    assert p.pos_enu_m == pytest.approx((1.0, 2.0, 0.5))
    assert quat_to_euler(p.quat_enu_flu_wxyz)[2] == pytest.approx(math.pi / 2)


class _Pub:
    def __init__(self) -> None:
        self.put_bytes: list[bytes] = []

    def put(self, b: bytes) -> None:
        self.put_bytes.append(b)

    def undeclare(self) -> None:
        pass


class _Session:
    def __init__(self) -> None:
        self.pub = _Pub()

    def declare_publisher(self, key, express=False):
        assert key == keys.mocap_pose("quad")
        return self.pub


def test_the_bridge_drops_invalid_poses_and_warns_about_a_wrong_up_axis(caplog) -> None:
    s = _Session()
    b = MocapBridge(s, backend=None, up_axis="z", vehicle="quad")  # type: ignore[arg-type]
    assert b.publish(RawPose(1.0, (0, 0, float("nan")), (1, 0, 0, 0), 1)) is None
    assert b.publish(RawPose(1.0, (0, 0, 0), (0, 0, 0, 0), 2)) is None  # occluded QTM body
    # a vehicle on the floor facing north, streamed Y up (a turn about Motive's y) but read
    # as Z up: it looks pitched 90 degrees
    facing_north_y_up = (C, 0.0, S, 0.0)
    b.publish(RawPose(1.0, (1.0, 0.1, -2.0), facing_north_y_up, 3))
    assert b.stats.published == 1 and b.stats.dropped_invalid == 2
    assert b.warnings and "up_axis=y" in b.warnings[0]
    # read right, it is level
    ok = MocapBridge(_Session(), backend=None, up_axis="y", vehicle="quad")  # type: ignore[arg-type]
    ok.publish(RawPose(1.0, (1.0, 0.1, -2.0), facing_north_y_up, 3))
    assert not ok.warnings
    # facing east (no turn), the tilt shows nothing, but the floor is 2 m up: below the floor
    east = MocapBridge(_Session(), backend=None, up_axis="z", vehicle="quad")  # type: ignore[arg-type]
    east.publish(RawPose(1.0, (1.0, 0.1, -2.0), (1.0, 0.0, 0.0, 0.0), 3))
    assert east.warnings and "below the floor" in east.warnings[0]


class _Rb:
    def __init__(self, id_num: int, valid: bool) -> None:
        self.id_num, self.pos, self.rot, self.tracking_valid = (
            id_num,
            (0.0, 1.0, 0.0),
            (0.0, 0.0, 0.0, 1.0),
            valid,
        )


class _Frame:
    def __init__(self, bodies, n: int) -> None:
        self.rigid_bodies = bodies
        self.prefix = type("P", (), {"frame_number": n})()


def test_natnet_source_keeps_only_the_tracked_chosen_body() -> None:
    src = NatNetSource(parse_mocap_url("natnet://10.0.0.2?rigid_body=2"), ManualClock(4.0))
    src.on_frame(_Frame([_Rb(1, True), _Rb(2, True)], 10))
    src.on_frame(_Frame([_Rb(2, False)], 11))  # lost track: nothing
    raw = src.next_pose(0.01)
    assert (
        raw is not None and raw.seq == 10 and raw.t_s == 4.0 and raw.q_wxyz == (1.0, 0.0, 0.0, 0.0)
    )
    assert src.next_pose(0.01) is None
    s = _Session()
    pose = MocapBridge(s, src, "y", "quad").publish(raw)
    assert pose is not None and pose.pos_enu_m == pytest.approx((0.0, 0.0, 1.0))


@needs_natnet
def test_an_unreachable_motive_server_says_why() -> None:
    t0 = time.monotonic()
    proc = rhtl(
        "mocap-bridge",
        "natnet://127.0.0.1",
        "--connect-timeout-s",
        "1",
        "--zenoh-listen",
        "tcp/127.0.0.1:0",
    )
    assert proc.returncode == 1 and time.monotonic() - t0 < 20
    assert "NatNet server 127.0.0.1: no answer within 1 s (is Motive running" in proc.stderr
    assert "TimeoutError" not in proc.stderr


# ----------------------------------------------------------------------------- libmotioncapture


@needs_mc
@pytest.mark.parametrize(
    "url", ["vicon://127.0.0.1?object=quad", "optitrack://127.0.0.1?object=quad"]
)
def test_a_server_that_never_answers_cannot_freeze_the_bridge(url: str) -> None:
    """libmotioncapture's connect loops forever holding the GIL without a server: the worker
    process is stopped after the timeout and the reason given."""
    t0 = time.monotonic()
    proc = rhtl(
        "mocap-bridge", url, "--connect-timeout-s", "2", "--zenoh-listen", "tcp/127.0.0.1:0"
    )
    wall = time.monotonic() - t0
    assert proc.returncode == 1 and wall < 20, (wall, proc.stderr)
    assert "no answer within 2 s" in proc.stderr and "worker process" in proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1


@needs_mc
def test_a_refused_qualisys_connection_passes_the_librarys_reason() -> None:
    proc = rhtl(
        "mocap-bridge", "qualisys://127.0.0.1?object=quad", "--zenoh-listen", "tcp/127.0.0.1:0"
    )
    assert proc.returncode == 1
    assert (
        "Error connecting QTM on address: 127.0.0.1:22222" in proc.stderr
        and "is QTM running" in proc.stderr
    )


@needs_mc
@pytest.mark.parametrize("up", ["z", "y"])
def test_the_mock_system_end_to_end_over_zenoh(up: str) -> None:
    """rhtl mocap-bridge mock://... publishes converted poses on a real zenoh session."""
    from rhtl.zenoh_config import open_session

    if up == "z":
        pose, want_pos, want_q = "1.0,2.0,0.5,1,0,0,0", (1.0, 2.0, 0.5), (1.0, 0.0, 0.0, 0.0)
    else:  # facing north in Motive's Y-up axes
        pose, want_pos, want_q = f"1.0,0.5,-2.0,{C},0,{S},0", (1.0, 2.0, 0.5), (C, 0.0, 0.0, S)
    port = free_tcp_port()
    session = open_session(listen=[f"tcp/127.0.0.1:{port}"])
    got: list[MocapPose] = []
    enough = threading.Event()

    def on_pose(sample) -> None:
        got.append(MocapPose.from_bytes(sample.payload.to_bytes()))
        if len(got) >= 30:
            enough.set()

    sub = session.declare_subscriber(keys.mocap_pose("quad"), on_pose)
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "rhtl.cli",
            "mocap-bridge",
            f"mock://?object=quad&pose={pose}&rate=100&up_axis={up}",
            "--zenoh-connect",
            f"tcp/127.0.0.1:{port}",
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        cwd=REPO,
    )
    try:
        assert enough.wait(30), (len(got), proc.poll())
    finally:
        proc.terminate()
        out, err = proc.communicate(timeout=10)
        sub.undeclare()
        session.close()
    assert proc.returncode == 0, err
    assert "mock object 'quad' (up axis " + up in out
    p = got[-1]
    assert p.pos_enu_m == pytest.approx(want_pos, abs=1e-6)
    assert same_rotation(p.quat_enu_flu_wxyz, want_q)
    assert abs(p.t_s - time.time()) < 30  # UTC epoch seconds, as rhtl camera stamps frames
    gaps = np.diff([g.t_s for g in got])
    assert float(np.median(gaps)) == pytest.approx(0.01, abs=0.004)  # 100 Hz
    assert all(b.seq > a.seq for a, b in itertools.pairwise(got))


@needs_mc
def test_a_body_missing_from_the_stream_is_named(caplog) -> None:
    from mocap.motioncapture_source import MotionCaptureSource

    # the mock streams cf1; ask for quad
    src = MotionCaptureSource(
        parse_mocap_url("mock://?object=cf1&pose=0,0,1,1,0,0,0&rate=100"), body="quad"
    )
    src.connect(10.0)
    try:
        deadline = time.monotonic() + 6.0
        with caplog.at_level("WARNING"):
            while time.monotonic() < deadline and not src._warned_names:
                assert src.next_pose(0.2) is None
        assert "bodies streamed: cf1" in caplog.text
    finally:
        src.close()
