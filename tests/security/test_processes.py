"""The security material in real ``rhtl`` processes: refused at the door when wrong, and a
secured SITL and vision process that carry the run's traffic to the ground station and
nothing to anyone else.

``RHTL_SECURITY`` is how every command gets it today (a ``--security`` flag comes with the
commands' shared options); the dispatcher sets each command's own role.
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import shutil
import subprocess
import sys
from contextlib import ExitStack
from pathlib import Path

import pytest
from security_peers import (
    Inbox,
    attacker_session,
    lab_session,
    tls_locator,
    wait_until,
)

from rhtl import keys
from rhtl.messages import MocapPose, Observation
from rhtl.processes import ProcessSupervisor, rhtl_argv
from rhtl.security import SecurityError
from rhtl.security import environment as security_env
from rhtl.security.layout import RoleFiles
from rhtl.security.role_material import load_role_security
from rhtl.zenoh_config import ZenohEndpointError, loopback_locator, make_config, open_session
from sitl.testing import start_sitl

ROOT = Path(__file__).resolve().parents[2]
PAPER = str(ROOT / "missions" / "paper.toml")


def _rhtl(*args: str, env: dict[str, str]) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "rhtl.cli", *args],
        capture_output=True,
        text=True,
        timeout=60,
        cwd=ROOT,
        env={**os.environ, **env},
    )


def _one_line(proc: subprocess.CompletedProcess[str]) -> str:
    assert proc.returncode == 2, proc.stderr
    assert "Traceback" not in proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1, proc.stderr
    return lines[0]


@pytest.fixture
def lab_copy(lab: Path, tmp_path: Path) -> Path:
    shutil.copytree(lab, tmp_path / "lab")
    return tmp_path / "lab"


# ----------------------------------------------------------------------------- refused at the door


@pytest.mark.parametrize(
    ("command", "role"),
    [
        (("vision", PAPER), "vision"),
        (("sitl", PAPER), "sitl"),
        (("fly", PAPER, "--path", "3,1;3,2", "--sitl"), "ground"),  # a planner-side client
        (("onboard", PAPER, "--autopilot", "udpin://127.0.0.1:14540"), "onboard"),
        (("run", PAPER, "--sitl"), "ground"),
        (("mocap-bridge", "--server", "10.0.0.9", "--rigid-body", "1"), "mocap"),
        (("camera", "--source", "0", "--intrinsics", "1,1,1,1"), "camera"),
    ],
)
def test_every_zenoh_command_refuses_bad_material(
    lab_copy: Path, command: tuple[str, ...], role: str
) -> None:
    key = RoleFiles.under(lab_copy, role).key
    os.chmod(key, 0o644)
    line = _one_line(_rhtl(*command, env={"RHTL_SECURITY": str(lab_copy)}))
    assert line == (
        f"rhtl {command[0]}: RHTL_SECURITY: {key}: permissions 0644 let other users read this "
        "private key (chmod 600 it)"
    )


def test_missing_directory_and_wrong_role(lab_copy: Path, tmp_path: Path) -> None:
    line = _one_line(_rhtl("vision", PAPER, env={"RHTL_SECURITY": str(tmp_path / "none")}))
    assert line.startswith(f"rhtl vision: RHTL_SECURITY: {tmp_path / 'none'}: no such directory")
    vision = RoleFiles.under(lab_copy, "vision")
    camera = RoleFiles.under(lab_copy, "camera")
    shutil.copyfile(camera.cert, vision.cert)
    shutil.copyfile(camera.key, vision.key)
    line = _one_line(_rhtl("vision", PAPER, env={"RHTL_SECURITY": str(lab_copy)}))
    assert line == (
        f"rhtl vision: RHTL_SECURITY: {vision.cert}: the certificate is role 'camera''s, "
        "not role 'vision''s"
    )


def test_the_command_sets_its_own_role(lab_copy: Path) -> None:
    """A role in the environment does not make ``rhtl sitl`` run as another role."""
    os.chmod(RoleFiles.under(lab_copy, "sitl").key, 0o640)
    env = {"RHTL_SECURITY": str(lab_copy), "RHTL_SECURITY_ROLE": "test"}
    assert "sitl/sitl.key: permissions 0640" in _one_line(_rhtl("sitl", PAPER, env=env))


def test_a_tcp_locator_is_refused_not_downgraded(lab: Path) -> None:
    env = {"RHTL_SECURITY": str(lab)}
    line = _one_line(_rhtl("sitl", PAPER, "--zenoh-listen", "tcp/127.0.0.1:7447", env=env))
    assert line == (
        "rhtl sitl: zenoh endpoint 'tcp/127.0.0.1:7447': security is on (role 'sitl'), so "
        "every zenoh link is TLS: write tls/127.0.0.1:7447"
    )


def test_commands_without_zenoh_ignore_it(tmp_path: Path) -> None:
    done = _rhtl("plan", PAPER, "--steps", "2", env={"RHTL_SECURITY": str(tmp_path / "none")})
    assert done.returncode == 0, done.stderr


# ----------------------------------------------------------------------------- the kernel functions


def test_make_config_takes_security_from_the_environment(
    lab: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setenv("RHTL_SECURITY", str(lab))
    with pytest.raises(
        SecurityError, match=r"RHTL_SECURITY=.* is set but this process has no role"
    ):
        make_config(listen=["tls/127.0.0.1:7447"])
    monkeypatch.setenv("RHTL_SECURITY_ROLE", "vision")
    conf = make_config(listen=["tls/127.0.0.1:7447"])
    assert json.loads(conf.get_json("transport/link/protocols")) == ["tls"]
    assert json.loads(conf.get_json("access_control/enabled")) is True
    with pytest.raises(ZenohEndpointError, match="role 'vision'"):
        make_config(connect=["udp/127.0.0.1:7447"])
    with pytest.raises(ZenohEndpointError, match="may not carry its own configuration"):
        make_config(connect=["tls/127.0.0.1:7447#enable_mtls=false"])
    # explicitly none: plain, whatever the environment says
    plain = make_config(listen=["tcp/127.0.0.1:7447"], security=None)
    assert json.loads(plain.get_json("access_control/enabled")) is False


def test_loopback_locator_follows_the_security_setting(
    lab: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    assert loopback_locator(7447) == "tcp/127.0.0.1:7447"
    monkeypatch.setenv("RHTL_SECURITY", str(lab))
    assert loopback_locator(7447) == "tls/127.0.0.1:7447"
    assert loopback_locator(7447, security=None) == "tcp/127.0.0.1:7447"
    assert loopback_locator(0, security=load_role_security(lab, "sitl")) == "tls/127.0.0.1:0"


def test_security_argument_for_the_coming_flag(
    lab: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    parser = argparse.ArgumentParser(prog="rhtl vision")
    parser.add_argument("--security", type=security_env.security_argument("vision"))
    assert parser.parse_args(["--security", str(lab)]).security.role == "vision"
    with pytest.raises(SystemExit) as stop:
        parser.parse_args(["--security", str(tmp_path / "none")])
    assert stop.value.code == 2
    assert f"argument --security: {tmp_path / 'none'}: no such directory" in capsys.readouterr().err


def test_test_interface_enabled(lab: Path) -> None:
    sec = load_role_security(lab, "sitl")
    enabled = security_env.test_interface_enabled
    assert enabled(None, started_for_tests=False)  # unsecured: as it always was
    assert enabled(None, started_for_tests=True)
    assert not enabled(sec, started_for_tests=False)  # a secured flight: no test interface
    assert enabled(sec, started_for_tests=True)


def test_exposed_plain_endpoints_are_warned_about(
    lab: Path, caplog: pytest.LogCaptureFixture
) -> None:
    with caplog.at_level(logging.WARNING, logger="rhtl.zenoh_config"), ExitStack() as stack:
        stack.enter_context(
            open_session(listen=[tls_locator().replace("tls/", "tcp/")], security=None)
        )
        assert caplog.text == ""  # loopback
        port = tls_locator().rsplit(":", 1)[1]
        stack.enter_context(open_session(listen=[f"tcp/0.0.0.0:{port}"], security=None))
        assert "zenoh on tcp/0.0.0.0:" in caplog.text and "without security" in caplog.text
        caplog.clear()
        sec = load_role_security(lab, "ground")
        stack.enter_context(
            open_session(listen=[tls_locator().replace("127.0.0.1", "0.0.0.0")], security=sec)
        )
        assert caplog.text == ""


# ----------------------------------------------------------------------------- a secured stack


@pytest.mark.slow
def test_secured_sitl_and_vision_serve_the_ground_station_only(
    lab: Path, tmp_path: Path, sessions: ExitStack
) -> None:
    """``rhtl sitl`` and ``rhtl vision`` started with ``RHTL_SECURITY``: the ground station's
    session gets poses from the SITL and observations from vision; the test role reaches
    the control queryable and the ground station does not; a peer without a certificate
    gets nothing."""
    env = {"RHTL_SECURITY": str(lab)}
    sitl_at, vision_at = tls_locator(), tls_locator()
    sitl = sessions.enter_context(
        start_sitl(PAPER, speed=1, camera=True, extra_args=["--zenoh-listen", sitl_at], env=env)
    )
    assert sitl.ready["zenoh"] == sitl_at
    sup = sessions.enter_context(ProcessSupervisor(tmp_path))
    vision = sup.start(
        "vision",
        rhtl_argv("vision", PAPER, "--zenoh-listen", vision_at, "--zenoh-connect", sitl_at),
        env=env,
    )
    vision.wait_for_line(lambda line: "rhtl vision: ready" in line, timeout_s=30)
    ground = sessions.enter_context(lab_session(lab, "ground", connect=[sitl_at, vision_at]))
    inbox = Inbox(ground, keys.mocap_pose(), keys.vision_observation())
    wait_until(lambda: bool(inbox.payloads(keys.mocap_pose())), "a pose from the SITL", 30)
    wait_until(lambda: bool(inbox.payloads(keys.vision_observation())), "an observation", 30)
    MocapPose.from_bytes(inbox.payloads(keys.mocap_pose())[-1])
    obs = Observation.from_bytes(inbox.payloads(keys.vision_observation())[-1])
    assert obs.cells  # the vision process classified frames it got over TLS

    tester = sessions.enter_context(lab_session(lab, "test", connect=[sitl_at]))
    stats = sitl.control({"op": "stats"}, session=tester, timeout_s=20)
    assert stats["mocap_published"] > 0
    assert list(ground.get(keys.sim_control(), payload=b'{"op": "stats"}', timeout=2.0)) == []

    outsider = sessions.enter_context(
        attacker_session(connect=[sitl_at, vision_at], trust=RoleFiles.under(lab, "sitl").ca_cert)
    )
    heard = Inbox(outsider, "rhtl/**")
    count = len(inbox.payloads(keys.mocap_pose()))
    wait_until(
        lambda: len(inbox.payloads(keys.mocap_pose())) > count + 120, "another second of poses"
    )
    assert outsider.info.peers_zid() == []
    assert heard.everything() == []
    sup.check_alive()
