"""`rhtl run` and `rhtl replay` refuse bad input with one line and status 2, before
anything starts."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest

from ground_station import cli_run

GOOD = """
[grid]
size = [4, 4]
[static]
photo = [[0, 0]]
upload = [[3, 3]]
[vehicle]
start = [0, 0]
sensing = [3, 3]
[spec]
global = "[]<> photo && []<> upload"
"""


@pytest.fixture
def mission_file(tmp_path: Path) -> Path:
    p = tmp_path / "m.toml"
    p.write_text(GOOD)
    return p


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (["--mocap", "natnet://10.0.0.2"], "--mocap is for a real flight"),
        (["--autopilot", "udpin://0.0.0.0:14540"], "--autopilot needs --mocap"),
        (["--autopilot", "udp:1.2.3.4", "--mocap", "zenoh"], "autopilot URL"),
        (
            ["--autopilot", "udpin://0.0.0.0:14540", "--mocap", "optitrak://x"],
            "expected natnet://HOST",
        ),
        (
            ["--autopilot", "udpin://0.0.0.0:14540", "--mocap", "natnet://10.0.0.2?fps=100"],
            "unknown parameter 'fps'",
        ),
        (
            ["--autopilot", "udpin://0.0.0.0:14540", "--mocap", "zenoh", "--speed", "5"],
            "--speed is for the SITL",
        ),
        (["--frame-every", "-1"], "--frame-every"),
        (["--zenoh-listen", "localhost"], "expected a locator"),
        (["--camera", "0"], "--camera is for a real flight"),
        (
            ["--autopilot", "udpin://0.0.0.0:14540", "--mocap", "zenoh", "--camera", "0"],
            "--camera needs --camera-intrinsics",
        ),
        (
            [
                "--autopilot",
                "udpin://0.0.0.0:14540",
                "--mocap",
                "zenoh",
                "--camera",
                "0",
                "--camera-intrinsics",
                "1,2",
            ],
            "--camera-intrinsics",
        ),
        (["--camera-intrinsics", "100,100,160,120"], "go with --camera SOURCE"),
        (["--gcs", "tcp:1.2.3.4:5"], "--gcs"),
        (
            [
                "--autopilot",
                "udpin://0.0.0.0:14540",
                "--mocap",
                "zenoh",
                "--gcs",
                "udpout:127.0.0.1:14550",
            ],
            "--gcs is for the SITL",
        ),
    ],
)
def test_inconsistent_options(mission_file: Path, extra: list[str], message: str, capsys) -> None:
    assert cli_run.main([str(mission_file), *extra]) == 2
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err
    assert len(err.strip().splitlines()) == 1


@pytest.mark.parametrize(
    "extra",
    [
        ["--speed", "0"],
        ["--speed", "fast"],
        ["--duration-s", "-3"],
        ["--sitl", "--autopilot", "udpin://0.0.0.0:1"],
    ],
)
def test_argparse_errors(mission_file: Path, extra: list[str], capsys) -> None:
    assert cli_run.main([str(mission_file), *extra]) == 2
    assert "Traceback" not in capsys.readouterr().err


def test_bad_mission_file(tmp_path: Path, capsys) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text(GOOD.replace("sensing = [3, 3]", "sensing = [4, 3]"))
    assert cli_run.main([str(bad), "--record", str(tmp_path / "run")]) == 2
    err = capsys.readouterr().err
    assert "bad.toml" in err and "[vehicle].sensing" in err
    assert not (tmp_path / "run").exists()  # refused before anything was created
    assert cli_run.main([str(tmp_path / "missing.toml")]) == 2
    assert "no such file" in capsys.readouterr().err


def test_defaults(mission_file: Path) -> None:
    args = cli_run.parse_args([str(mission_file)])
    assert args.sitl and str(args.speed) == "1" and args.duration_s == 150.0
    assert args.gcs is None  # the SITL sends nothing to a ground station unless asked
    assert cli_run.parse_args([str(mission_file), "--gcs", "udpout:127.0.0.1:14550"]).gcs
    assert args.record.parent == Path("runs")
    argv = [
        str(mission_file),
        "--autopilot",
        "udpin://0.0.0.0:14540",
        "--mocap",
        "natnet://192.168.1.10",
        "--insecure",
    ]
    if importlib.util.find_spec("natnet") is None:  # a missing extra is refused at the door
        with pytest.raises(cli_run.UsageError, match=r"pip install 'rhtl\[natnet\]'"):
            cli_run.parse_args(argv)
        return
    real = cli_run.parse_args(argv)
    assert not real.sitl and real.mocap == "natnet://192.168.1.10"


def test_camera_options_become_camera_publisher_options(mission_file: Path) -> None:
    real = cli_run.parse_args(
        [
            str(mission_file),
            "--autopilot",
            "udpin://0.0.0.0:14540",
            "--mocap",
            "zenoh",
            "--camera",
            "/dev/video0",
            "--camera-intrinsics",
            "200,200,160,120",
            "--camera-size",
            "320x240",
            "--insecure",
        ]
    )
    assert real.camera == (
        "--source",
        "/dev/video0",
        "--intrinsics",
        "200,200,160,120",
        "--size",
        "320x240",
    )
    assert cli_run.parse_args([str(mission_file)]).camera == ()


def test_zenoh_connect_only_for_real_flights(mission_file: Path, capsys) -> None:
    assert cli_run.main([str(mission_file), "--zenoh-connect", "tcp/10.0.0.3:7447"]) == 2
    assert "--zenoh-connect is for a real flight" in capsys.readouterr().err
    real = cli_run.parse_args(
        [
            str(mission_file),
            "--autopilot",
            "udpin://0.0.0.0:14540",
            "--mocap",
            "zenoh",
            "--zenoh-connect",
            "tcp/10.0.0.3:7447",
            "--insecure",
        ]
    )
    assert real.zenoh_connect == ("tcp/10.0.0.3:7447",)
