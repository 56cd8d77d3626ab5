"""The shipped Foxglove layout is what :mod:`ground_station.foxglove_layout` builds, and
every topic it names is one a recording of ``rhtl run`` holds (read from a real
recording's channels, not from the constants the layout uses)."""

from __future__ import annotations

import json
from pathlib import Path

from mcap.reader import make_reader

from ground_station import foxglove_layout
from ground_station.recording import RECORDING_NAME, RunRecorder
from rhtl.clock import ManualClock
from rhtl.mission import parse_mission

REPO = Path(__file__).resolve().parents[2]


def _topics(doc: object) -> set[str]:
    out: set[str] = set()
    if isinstance(doc, dict):
        for k, v in doc.items():
            if k in ("imageTopic", "calibrationTopic", "topicToRender") and isinstance(v, str):
                out.add(v)
            elif k == "topics" and isinstance(v, dict):
                out |= set(v)
            elif k == "value" and isinstance(v, str):
                out.add(v.split(".")[0])
            else:
                out |= _topics(v)
    elif isinstance(doc, list):
        for v in doc:
            out |= _topics(v)
    return out


def test_shipped_layout_is_current_and_names_recorded_topics(tmp_path: Path) -> None:
    shipped = foxglove_layout.LAYOUT_PATH
    assert shipped.read_text() == foxglove_layout.layout_json(), (
        "regenerate: python -m ground_station.foxglove_layout"
    )
    doc = json.loads(shipped.read_text())
    assert {k.split("!")[0] for k in doc["configById"]} == {"3D", "Image", "Plot", "RosOut"}
    mission = parse_mission((REPO / "missions" / "paper.toml").read_text(), source="paper.toml")
    clock = ManualClock()
    recorder = RunRecorder(tmp_path / RECORDING_NAME, clock, mission=mission)
    from test_run_recording import record_a_little

    record_a_little(recorder, clock)
    recorder.close()
    with open(tmp_path / RECORDING_NAME, "rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None
    recorded = {c.topic for c in summary.channels.values()}
    named = _topics(doc["configById"])
    assert "/rhtl/quad/planner/decision" in named  # the latency plot
    assert named <= recorded, named - recorded
