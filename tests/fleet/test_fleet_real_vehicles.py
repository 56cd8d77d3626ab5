"""``rhtl run FLEET.toml`` without ``--sitl``: real vehicles, each on its own ``link`` and
``mocap`` from the fleet file.

The lab is emulated as a real one would be: the fleet SITL is started apart (``rhtl sitl
FLEET.toml`` with the lab parameter set, speed 1: it stands in for the two autopilots and
the motion-capture system, which publishes on zenoh: ``mocap = "zenoh"``), and the run is
pointed at it only through the fleet file's links and ``--zenoh-connect``. The run uses
the wall clock, one onboard and one vision process per vehicle, no SITL child."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from rhtl.processes import free_tcp_port

FLEET2 = Path(__file__).resolve().parents[2] / "missions" / "paper_fleet2.toml"
LAB_PX4 = Path(__file__).resolve().parents[2] / "onboard" / "params" / "px4_mocap.params"


def _with_vehicle_keys(text: str, extra: dict[str, str]) -> str:
    """The fleet file with ``extra[name]`` lines added to vehicle ``name``'s table."""
    for name, lines in extra.items():
        text = text.replace(f'name = "{name}"\n', f'name = "{name}"\n{lines}\n', 1)
    return text


def _rhtl(*args: str, timeout: float = 60) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "rhtl.cli", *args], capture_output=True, text=True, timeout=timeout
    )


def test_a_fleet_without_sitl_needs_each_vehicles_link_and_mocap(tmp_path):
    path = tmp_path / "fleet.toml"
    path.write_text(
        _with_vehicle_keys(
            FLEET2.read_text(),
            {"alpha": 'link = "udpin://0.0.0.0:14540"\nmocap = "zenoh"',
             "bravo": 'link = "udpin://0.0.0.0:14541"'},
        )
    )  # fmt: skip
    r = _rhtl("run", str(path), "--record", str(tmp_path / "run"))
    assert r.returncode == 2
    assert "[[vehicles]] #2 'bravo'.mocap" in r.stderr and "--sitl" in r.stderr, r.stderr
    assert len(r.stderr.strip().splitlines()) == 1
    r = _rhtl("run", str(FLEET2), "--record", str(tmp_path / "run"))
    assert r.returncode == 2 and "[[vehicles]] #1 'alpha'.link" in r.stderr, r.stderr
    r = _rhtl("run", str(FLEET2), "--autopilot", "udpin://0.0.0.0:14540", "--mocap", "zenoh",
              "--record", str(tmp_path / "run"))  # fmt: skip
    assert r.returncode == 2 and "link" in r.stderr and "--autopilot" in r.stderr, r.stderr
    r = _rhtl("run", str(path), "--speed", "3", "--record", str(tmp_path / "run"))
    assert r.returncode == 2 and "--speed" in r.stderr, r.stderr
    assert not (tmp_path / "run" / "processes.json").exists()  # nothing was started


@pytest.mark.slow
@pytest.mark.timeout(300)
def test_two_real_vehicles_emulated_by_a_fleet_sitl_started_apart(tmp_path):
    from sitl.testing import start_sitl

    with start_sitl(
        FLEET2, speed=1.0, camera=True, extra_args=["--params", str(LAB_PX4)], timeout_s=60
    ) as sitl:
        p = sitl.mavlink_port  # the fleet SITL sends vehicle i to p + i
        path = tmp_path / "lab_fleet.toml"
        path.write_text(
            _with_vehicle_keys(
                FLEET2.read_text(),
                {"alpha": f'link = "udpin://127.0.0.1:{p}"\nmocap = "zenoh"',
                 "bravo": f'link = "udpin://127.0.0.1:{p + 1}"\nmocap = "zenoh"'},
            )
        )  # fmt: skip
        run_dir = tmp_path / "run"
        r = _rhtl("run", str(path), "--zenoh-listen", f"tcp/127.0.0.1:{free_tcp_port()}",
                  "--zenoh-connect", sitl.zenoh_endpoint, "--duration-s", "25",
                  "--record", str(run_dir), "--no-plot", timeout=240)  # fmt: skip
    assert r.returncode == 0, r.stderr[-3000:]
    summary = json.loads((run_dir / "summary.json").read_text())
    assert summary["status"] == "ok" and summary["violations"] == [], summary
    for v in ("alpha", "bravo"):
        own = summary["vehicles"][v]
        assert own["status"] == "ok" and own["cells_visited"] >= 3, own
        assert (run_dir / v / "flight.tlog").stat().st_size > 0
    assert summary["min_distance_m"] >= 0.3
    names = sorted(c["name"] for c in json.loads((run_dir / "processes.json").read_text()))
    assert names == ["onboard-alpha", "onboard-bravo", "vision-alpha", "vision-bravo"]
    from ground_station.recording_reader import read_recording

    assert read_recording(run_dir).metadata["run"]["mode"] == "vehicles"


@pytest.mark.slow
@pytest.mark.timeout(300)
def test_onboard_remote_each_vehicles_flight_interface_runs_elsewhere(tmp_path):
    """``--onboard remote``: each vehicle's ``rhtl onboard FLEET.toml --vehicle NAME`` is
    started apart (as on its companion computer: wall clock, next to its autopilot, its own
    zenoh listener), and ``rhtl run`` starts no onboard child; both fly and the onboard
    processes exit by themselves once their flight is over."""
    from rhtl.processes import ProcessSupervisor, rhtl_argv
    from sitl.testing import start_sitl

    with start_sitl(
        FLEET2, speed=1.0, camera=True, extra_args=["--params", str(LAB_PX4)], timeout_s=60
    ) as sitl:
        p = sitl.mavlink_port
        path = tmp_path / "lab_fleet.toml"
        path.write_text(
            _with_vehicle_keys(
                FLEET2.read_text(),
                {"alpha": f'link = "udpin://127.0.0.1:{p}"\nmocap = "zenoh"',
                 "bravo": f'link = "udpin://127.0.0.1:{p + 1}"\nmocap = "zenoh"'},
            )
        )  # fmt: skip
        at = {v: f"tcp/127.0.0.1:{free_tcp_port()}" for v in ("alpha", "bravo")}
        run_dir = tmp_path / "run"
        with ProcessSupervisor(tmp_path / "logs") as sup:
            onboard = {}
            for i, v in enumerate(("alpha", "bravo")):
                argv = ["onboard", str(path), "--vehicle", v, "--autopilot",
                        f"udpin://127.0.0.1:{p + i}", "--zenoh-connect", sitl.zenoh_endpoint,
                        "--zenoh-listen", at[v]]  # fmt: skip
                onboard[v] = sup.start(f"onboard-{v}", rhtl_argv(*argv))
            for child in onboard.values():
                child.wait_for_json_event("ready", timeout_s=60)
            r = _rhtl("run", str(path), "--onboard", "remote",
                      "--zenoh-listen", f"tcp/127.0.0.1:{free_tcp_port()}",
                      "--zenoh-connect", sitl.zenoh_endpoint, "--zenoh-connect", at["alpha"],
                      "--zenoh-connect", at["bravo"], "--duration-s", "20",
                      "--record", str(run_dir), "--no-plot", timeout=240)  # fmt: skip
            for v, child in onboard.items():
                assert child.proc.wait(30) == 0, (v, child.stderr_tail())
    assert r.returncode == 0, r.stderr[-3000:]
    summary = json.loads((run_dir / "summary.json").read_text())
    assert summary["status"] == "ok" and summary["violations"] == [], summary
    assert all(summary["vehicles"][v]["cells_visited"] >= 3 for v in ("alpha", "bravo"))
    names = sorted(c["name"] for c in json.loads((run_dir / "processes.json").read_text()))
    assert names == ["vision-alpha", "vision-bravo"]
