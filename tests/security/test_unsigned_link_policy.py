"""A real autopilot on a non-loopback link needs a signing key or --insecure (issue 14.3);
loopback SITL links stay key-free. Checked at the command line, before anything starts."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from rhtl.link_policy import UnsignedLinkRefused, link_is_loopback, unsigned_link_warning
from rhtl.links import parse_link_url

MISSION = Path(__file__).resolve().parents[2] / "missions" / "paper.toml"


@pytest.mark.parametrize(
    ("url", "loopback"),
    [
        ("udpin://127.0.0.1:14540", True),
        ("udpout://localhost:14540", True),
        ("tcp://[::1]:5760", True),
        ("udpin://0.0.0.0:14540", False),  # listens on every interface
        ("udpout://192.168.1.20:14540", False),
        ("tcp://vehicle.lab:5760", False),
        ("serial:///dev/ttyACM0:921600", False),  # a telemetry radio is reachable by anyone
    ],
)
def test_loopback_links(url: str, loopback: bool) -> None:
    assert link_is_loopback(parse_link_url(url)) is loopback
    if loopback:
        assert unsigned_link_warning(url, None, insecure=False) is None
    else:
        with pytest.raises(UnsignedLinkRefused, match="--insecure"):
            unsigned_link_warning(url, None, insecure=False)
        assert "warning" in str(unsigned_link_warning(url, None, insecure=True))
        assert unsigned_link_warning(url, "lab-key", insecure=False) is None


def _run(*argv: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "rhtl.cli", *argv], capture_output=True, text=True, timeout=60
    )


def test_rhtl_run_and_fly_refuse_an_unsigned_network_link() -> None:
    run = _run("run", str(MISSION), "--autopilot", "udpin://0.0.0.0:14540", "--mocap", "zenoh")
    assert run.returncode == 2 and "--insecure" in run.stderr and "signing" in run.stderr
    assert run.stderr.count("\n") == 1, run.stderr
    fly = _run(
        "fly", str(MISSION), "--path", "3,1", "--autopilot", "udpin://0.0.0.0:14540",
        "--zenoh-connect", "tcp/127.0.0.1:18999",
    )  # fmt: skip
    assert fly.returncode == 2 and "--insecure" in fly.stderr, fly.stderr
