"""A secured end-to-end flight: ``rhtl run --sitl --security DIR`` with every child (SITL,
vision, the ``rhtl onboard`` flight interface) on mutual TLS under the lab's access rules.
The decisions reach the flight interface and its arrivals come back only if the roles'
rules (:func:`rhtl.keys.role_traffic`) grant them: a key missing there fails this flight."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
PAPER = ROOT / "missions" / "paper.toml"


@pytest.mark.slow
@pytest.mark.timeout(240)
def test_secured_run_flies_with_the_onboard_process(lab: Path, tmp_path: Path) -> None:
    run_dir = tmp_path / "run"
    cmd = [sys.executable, "-m", "rhtl.cli", "run", str(PAPER), "--sitl", "--security", str(lab),
           "--duration-s", "20", "--speed", "2", "--record", str(run_dir), "--quiet", "--no-plot",
           "--seed", "1"]  # fmt: skip
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=220)
    assert proc.returncode == 0, proc.stderr[-3000:]
    summary = json.loads((run_dir / "summary.json").read_text())
    assert summary["status"] == "ok"
    assert len(summary["visited"]) >= 4  # moves commanded over TLS, arrivals reported back
    assert summary["flight"]["setpoints_sent"] > 0
    names = {c["name"] for c in json.loads((run_dir / "processes.json").read_text())}
    assert {"sitl", "vision", "onboard"} <= names
    onboard_log = (run_dir / "logs" / "onboard.stderr.log").read_text()
    assert "refused" not in onboard_log


def test_run_refuses_a_security_directory_without_material(tmp_path: Path) -> None:
    proc = subprocess.run(
        [sys.executable, "-m", "rhtl.cli", "run", str(PAPER), "--security", str(tmp_path / "none")],
        capture_output=True, text=True, timeout=60,
    )  # fmt: skip
    assert proc.returncode == 2 and "no such directory" in proc.stderr
    assert proc.stderr.count("\n") == 1
