"""Paths of the files the SITL tests use."""

from pathlib import Path

PAPER_MISSION = Path(__file__).resolve().parents[2] / "missions" / "paper.toml"
PX4_LAB_PARAMS = Path(__file__).resolve().parents[2] / "onboard" / "params" / "px4_mocap.params"
ARDUPILOT_LAB_PARAMS = PX4_LAB_PARAMS.with_name("ardupilot_mocap.parm")
