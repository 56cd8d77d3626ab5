"""summary.json is written even when the run dies of an exception, also one raised while
summarising (issue 13: math.floor(NaN) in the summary left no summary.json, exit 1)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from ground_station import cli_run
from rhtl.processes import ChildError

PAPER = Path(__file__).resolve().parents[2] / "missions" / "paper.toml"


@pytest.mark.parametrize("summary_breaks", [False, True])
def test_summary_survives_a_crash(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, summary_breaks: bool
) -> None:
    def no_stack(*_a, **_k):
        raise ChildError("sitl exited unexpectedly with status -9")

    monkeypatch.setattr(cli_run, "start_stack", no_stack)
    if summary_breaks:

        def broken(*_a, **_k):
            raise ValueError("cannot convert float NaN to integer")

        monkeypatch.setattr(cli_run, "_summarise", broken)
    args = cli_run.parse_args([str(PAPER), "--record", str(tmp_path), "--no-plot", "--quiet"])
    mission = cli_run.load_mission(PAPER)
    code = cli_run.fly(args, mission, controller=None)
    assert code == 1
    s = json.loads((tmp_path / "summary.json").read_text())
    assert s["status"] == "failed"
    if summary_breaks:
        assert s["end"] == "exception" and "summary failed: ValueError" in s["reason"]
    else:
        assert s["end"] == "child_exited" and "sitl exited" in s["reason"]
