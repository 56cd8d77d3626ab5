"""Colours: demanded only where a camera is in the loop, twelve defaults the classifier's
own metric separates, clashes refused before anything starts."""

from __future__ import annotations

import itertools
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from rhtl.colors import (
    MIN_SEPARATION,
    PAPER_COLORS_RGB,
    SPARE_COLORS_RGB,
    chroma_value_from_rgb,
    segment_distance,
)
from rhtl.mission import MissionError, parse_mission, require_camera
from vision.color_table import ColorTable, chroma_from_bgr

REPO = Path(__file__).resolve().parents[2]


def many_requests(n: int, colors: str = "") -> str:
    names = [f"r{i}" for i in range(n)]
    return (
        "[grid]\nsize = [8, 8]\n[static]\n"
        + "".join(f"{nm} = [[{i % 8}, {i // 8}]]\n" for i, nm in enumerate(names))
        + "[vehicle]\nstart = [7, 7]\nsensing = [3, 3]\n[spec]\n"
        + 'global = "'
        + " && ".join(f"[]<> {nm}" for nm in names)
        + '"\n'
        + colors
    )


def test_the_metric_is_opencvs_hsv() -> None:
    """The kernel's chroma agrees with OpenCV's 8-bit HSV (hue in 2-degree steps)."""
    import cv2

    rng = np.random.default_rng(0)
    rgb = rng.integers(0, 256, (5000, 3)).astype(np.uint8)
    ours, value = chroma_value_from_rgb(rgb)
    hsv = cv2.cvtColor(rgb[:, None, ::-1].copy(), cv2.COLOR_BGR2HSV)[:, 0].astype(float)
    angle = hsv[:, 0] * np.pi / 90
    theirs = np.stack([hsv[:, 1] / 255 * np.cos(angle), hsv[:, 1] / 255 * np.sin(angle)], 1)
    assert np.abs(value - hsv[:, 2]).max() == 0
    assert np.abs(ours - theirs).max() < 0.02  # quantisation of OpenCV's H (2 deg) and S
    assert np.array_equal(chroma_from_bgr(rgb[:, ::-1])[0], ours)


def test_twelve_default_colours_separate_by_the_classifiers_metric() -> None:
    colours = [*PAPER_COLORS_RGB.values(), *SPARE_COLORS_RGB]
    assert len(set(colours)) == 12
    chroma, value = chroma_value_from_rgb(np.array([*colours, (235, 235, 235)]))
    assert value.min() >= 80
    free = chroma[-1]
    for i, j in itertools.permutations(range(12), 2):
        assert np.linalg.norm(chroma[i] - chroma[j]) >= MIN_SEPARATION
        assert segment_distance(chroma[j], free, chroma[i]) >= MIN_SEPARATION
    m = parse_mission(many_requests(12))
    require_camera(m)  # a dozen requests: fine for a camera
    table = ColorTable.from_mission(m)
    assert len(set(table.rgb)) == 13


def test_planning_needs_no_colours_but_a_camera_refuses_thirteen() -> None:
    m = parse_mission(many_requests(14), source="m.toml")
    assert len(m.color_table) == 15  # drawing colours for every request
    with pytest.raises(
        MissionError,
        match=r"m\.toml: \[colors\]: 14 requests, but hue and saturation separate at most 12",
    ):
        require_camera(m)


def test_rhtl_plan_takes_a_mission_with_many_requests(tmp_path: Path) -> None:
    f = tmp_path / "m.toml"
    f.write_text(many_requests(14))
    proc = subprocess.run(
        [sys.executable, "-m", "rhtl.cli", "plan", str(f), "--steps", "3"],
        capture_output=True,
        text=True,
        timeout=60,
        cwd=REPO,
    )
    assert proc.returncode == 0, proc.stderr
    assert "colour" not in proc.stderr


def test_a_clash_is_refused_by_rhtl_run_before_any_child_starts(tmp_path: Path) -> None:
    f = tmp_path / "m.toml"
    f.write_text(many_requests(3, '[colors]\nr1 = "#00c800"\nr2 = "#08c008"\n'))
    t0 = time.monotonic()
    proc = subprocess.run(
        [sys.executable, "-m", "rhtl.cli", "run", str(f), "--record", str(tmp_path / "run")],
        capture_output=True,
        text=True,
        timeout=60,
        cwd=REPO,
    )
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "[colors].r2: colour #08c008 clashes with 'r1' #00c800" in lines[0]
    assert not (tmp_path / "run").exists()  # nothing was started, nothing recorded
    assert time.monotonic() - t0 < 20
