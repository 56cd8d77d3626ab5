"""The Foxglove layout shipped with rhtl (``docs/foxglove/rhtl.json``): the 3D scene, the
camera, a plot of planner latency and the event log.

Each panel's configuration is built with ``foxglove.layouts`` (the SDK's own types, so its
keys are the ones Foxglove reads); the file is the layout format Foxglove's *Layouts →
Import from file* takes (``configById`` keyed ``PanelType!id`` and a split tree under
``layout``), the SDK's programmatic form being for its notebook widget.

``python -m ground_station.foxglove_layout [OUT.json]`` writes it; a test checks that the
shipped file is what this module builds, and that every topic it names is one the recorder
writes.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

from foxglove import layouts as fl

from ground_station import recording as rec
from ground_station.foxglove_scene import WORLD_FRAME

LAYOUT_PATH = Path(__file__).resolve().parents[1] / "docs" / "foxglove" / "rhtl.json"
SCENE_TOPICS = (
    rec.GRID_TOPIC,
    rec.REQUESTS_TOPIC,
    rec.WINDOW_TOPIC,
    rec.PLAN_TOPIC,
    rec.PATH_TOPIC,
)
PLANNER_LATENCY = f"{rec.DECISION_TOPIC}.plan_ms"


def build_panels() -> dict[str, fl.BasePanel]:
    """The four panels, keyed by Foxglove's panel type name."""
    scene = fl.ThreeDeePanel(
        title="rhtl: grid, requests, window, plan, flown path",
        config=fl.ThreeDeeConfig(
            follow_tf=WORLD_FRAME,
            fixed_frame=WORLD_FRAME,
            follow_mode="follow-none",
            topics={t: fl.BaseRendererSceneUpdateTopicSettings(visible=True) for t in SCENE_TOPICS},
            camera_state=fl.ThreeDeeCameraState(
                distance=9.0, perspective=True, phi=35.0, target=(3.3, 3.6, 0.0), theta_offset=0.0
            ),
        ),
    )
    camera = fl.ImagePanel(
        title="downward camera",
        config=fl.ImageConfig(
            image_mode=fl.ImageModeConfig(
                image_topic=rec.CAMERA_TOPIC, calibration_topic=rec.CALIBRATION_TOPIC
            )
        ),
    )
    latency = fl.PlotPanel(
        title="planner latency (ms a decision)",
        config=fl.PlotConfig(
            paths=[
                fl.PlotSeries(
                    value=PLANNER_LATENCY,
                    enabled=True,
                    label="plan_ms",
                    timestamp_method="receiveTime",
                )
            ],
            show_legend=True,
            x_axis_val="timestamp",
            y_axis_label="ms",
        ),
    )
    events = fl.LogPanel(title="events", config=fl.LogConfig(topic_to_render=rec.EVENTS_TOPIC))
    return {"3D": scene, "Image": camera, "Plot": latency, "RosOut": events}


def build_layout() -> fl.Layout:
    """The same panels in the SDK's programmatic form (its notebook widget takes it)."""
    p = build_panels()
    right = fl.SplitContainer(
        direction="column",
        items=[
            fl.SplitItem(proportion=2, content=p["Image"]),
            fl.SplitItem(proportion=1, content=p["Plot"]),
            fl.SplitItem(proportion=1, content=p["RosOut"]),
        ],
    )
    return fl.Layout(
        content=fl.SplitContainer(
            direction="row",
            items=[
                fl.SplitItem(proportion=3, content=p["3D"]),
                fl.SplitItem(proportion=2, content=right),
            ],
        )
    )


def _config(panel: fl.BasePanel) -> dict:
    doc = json.loads(panel.to_json())
    return {**doc.get("config", {}), "foxglovePanelTitle": doc.get("title", "")}


def importable_layout() -> dict:
    """The layout in the form Foxglove imports from a file."""
    panels = {f"{kind}!rhtl": _config(panel) for kind, panel in build_panels().items()}
    return {
        "configById": panels,
        "globalVariables": {},
        "userNodes": {},
        "playbackConfig": {"speed": 1},
        "layout": {
            "direction": "row",
            "first": "3D!rhtl",
            "second": {
                "direction": "column",
                "first": "Image!rhtl",
                "second": {
                    "direction": "column",
                    "first": "Plot!rhtl",
                    "second": "RosOut!rhtl",
                    "splitPercentage": 50,
                },
                "splitPercentage": 50,
            },
            "splitPercentage": 60,
        },
    }


def layout_json() -> str:
    """The layout file, pretty-printed as shipped."""
    return json.dumps(importable_layout(), indent=2, sort_keys=True) + "\n"


def main(argv: list[str]) -> int:
    out = Path(argv[0]) if argv else LAYOUT_PATH
    out.write_text(layout_json())
    print(out)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
