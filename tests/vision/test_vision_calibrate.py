"""`rhtl vision calibrate` on rendered frames of a known layout under projectors with a
colour cast, judged on hidden frame sets: another layout, other poses, other noise."""

from __future__ import annotations

import dataclasses
import subprocess
import sys
import threading
from pathlib import Path

import numpy as np
import pytest

from rhtl import keys
from rhtl.grid import Cell
from rhtl.messages import CameraFrame, MocapPose
from rhtl.mission import Mission, MissionError, load_mission, parse_mission
from rhtl.processes import free_tcp_port
from sitl.camera import CameraConfig, FloorRenderer
from vision.calibrate_cli import PosedFrame, save_frames
from vision.calibration import CalibrationError, ColorCalibrator
from vision.classifier import CellClassifier
from vision.color_table import ColorTable
from vision.testing import PAPER_LIKE_MISSION_TOML, cell_flight, lawnmower_cells

REPO = Path(__file__).resolve().parents[2]
REGION = '[[colors.region]]\nname = "east"\ncells = [[5, 0], [9, 11]]\n'
CAST = 0.15  # the projectors' white points: HSV saturation 0.15
WARM = (1.0, 1.0 - CAST / 2, 1.0 - CAST)
COOL = (1.0 - CAST, 1.0 - CAST / 2, 1.0)
PROJECTORS = CameraConfig(white_point_rgb=WARM, projector_regions=(((5, 0), (9, 11), COOL),))


def mission_text(extra: str = "") -> str:
    return PAPER_LIKE_MISSION_TOML + "[colors]\n" + REGION + extra


def layout(m: Mission, shift: int, names: list[str] | None = None) -> dict[Cell, str]:
    names = names or [n for n in m.color_table if n != "free"]
    return {
        c: names[(c[0] + 2 * c[1] + shift) % len(names)]
        for c in m.grid.cells()
        if (c[0] + c[1] + shift) % 3 == 0
    }


def frames(m: Mission, labels, cells, every: int, seed: int, config=PROJECTORS) -> list[PosedFrame]:
    r = FloorRenderer(m, config, seed=seed)
    rng = np.random.default_rng(seed)
    out = []
    for s in list(cell_flight(m, cells))[::every]:
        img = r.render(labels, s.pos_enu_m, s.quat_enu_flu_wxyz, rng)
        out.append(PosedFrame(img, s.pos_enu_m, s.quat_enu_flu_wxyz))
    return out


def errors(m: Mission, labels, posed: list[PosedFrame]) -> tuple[int, int, dict[str, int]]:
    clf = CellClassifier(m.grid, ColorTable.from_mission(m), mount=m.camera.mount)
    n = wrong = 0
    conf: dict[str, int] = {}
    for fr in posed:
        h, w = fr.image_bgr.shape[:2]
        for o in clf.classify(
            fr.image_bgr, m.camera_model(w, h), fr.pos_enu_m, fr.quat_enu_flu_wxyz
        ):
            want = labels.get(o.cell, "free")
            n += 1
            if o.label != want:
                wrong += 1
                conf[f"{want}->{o.label}"] = conf.get(f"{want}->{o.label}", 0) + 1
    return n, wrong, conf


def rhtl(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "rhtl.cli", *args],
        capture_output=True,
        text=True,
        timeout=120,
        cwd=REPO,
    )


@pytest.mark.slow  # long: out of the fast lane
def test_a_cast_of_15_percent_is_classified_after_calibration(tmp_path: Path) -> None:
    (tmp_path / "m.toml").write_text(mission_text())
    m = load_mission(tmp_path / "m.toml")
    cells = lawnmower_cells(m)
    calib = layout(m, 0)
    save_frames(tmp_path / "calib", frames(m, calib, cells[:60], 8, seed=1), calib)
    hidden_layout = layout(m, 1)
    hidden = frames(m, hidden_layout, cells[50:], 7, seed=9)
    n, wrong, conf = errors(m, hidden_layout, hidden)
    assert wrong > 0.3 * n, conf  # the oracle: without calibration the cast ruins the floor
    proc = rhtl(
        "vision",
        "calibrate",
        str(tmp_path / "m.toml"),
        "--frames",
        str(tmp_path / "calib"),
        "-o",
        str(tmp_path / "colors.toml"),
    )
    assert proc.returncode == 0, proc.stderr
    assert "east" in proc.stderr and "tolerance" in proc.stderr
    text = (tmp_path / "colors.toml").read_text()
    assert "[[colors.region]]" in text and "seen =" in text
    (tmp_path / "cal.toml").write_text('colors = "colors.toml"\n' + PAPER_LIKE_MISSION_TOML)
    calibrated = load_mission(tmp_path / "cal.toml")
    assert calibrated.colors.calibrated and calibrated.colors.regions[0].name == "east"
    n, wrong, conf = errors(calibrated, hidden_layout, hidden)
    assert n > 5000 and wrong == 0, conf
    # and a second hidden set, noisier and dimmer than anything calibration saw
    harder = dataclasses.replace(PROJECTORS, noise_std=6.0, gain=0.6, brightness_var=0.25)
    n, wrong, conf = errors(
        calibrated, hidden_layout, frames(m, hidden_layout, cells[70:], 9, 4, harder)
    )
    assert wrong <= 0.001 * n, conf


@pytest.mark.slow  # long: out of the fast lane
def test_a_colour_shown_in_one_region_only_is_carried_to_the_other_by_its_white_point() -> None:
    m = parse_mission(mission_text(), source="<m>")
    names = [n for n in m.color_table if n != "free"]
    cal_layout = {c: lab for c, lab in layout(m, 0).items() if lab != "unsafe" or c[0] < 5}
    cal = ColorCalibrator(m, cal_layout)
    for fr in frames(m, cal_layout, lawnmower_cells(m)[:60], 8, seed=2):
        cal.add_frame(fr.image_bgr, m.camera_model(320, 240), fr.pos_enu_m, fr.quat_enu_flu_wxyz)
    result = cal.fit()
    est = [f for f in result.fits if f.estimated_from is not None]
    assert [(f.region, f.label) for f in est] == [("east", "unsafe")]
    calibrated = dataclasses.replace(m, colors=result.colors)
    hidden = {c: "unsafe" for c in m.grid.cells() if c[0] >= 5 and (c[0] + c[1]) % 2}
    n, wrong, conf = errors(
        calibrated, hidden, frames(m, hidden, lawnmower_cells(m)[40:], 9, seed=5)
    )
    assert n > 1000 and wrong == 0, conf
    assert names  # every label was fitted in both regions
    assert {(f.region, f.label) for f in result.fits} >= {("east", x) for x in [*names, "free"]}


@pytest.mark.slow  # long: out of the fast lane
def test_calibration_failures_say_why(tmp_path: Path) -> None:
    m = parse_mission(mission_text(), source="<m>")
    cal = ColorCalibrator(m, {c: "photo" for c in [(2, 2)]})
    for fr in frames(m, {(2, 2): "photo"}, lawnmower_cells(m)[:20], 10, seed=1):
        cal.add_frame(fr.image_bgr, m.camera_model(320, 240), fr.pos_enu_m, fr.quat_enu_flu_wxyz)
    with pytest.raises(
        CalibrationError, match="label 'upload' was not seen in enough frames anywhere"
    ):
        cal.fit()
    with pytest.raises(CalibrationError, match="'lava', which is not a label"):
        ColorCalibrator(m, {(1, 1): "lava"})
    (tmp_path / "m.toml").write_text(mission_text())
    (tmp_path / "empty").mkdir()
    proc = rhtl(
        "vision", "calibrate", str(tmp_path / "m.toml"), "--frames", str(tmp_path / "empty")
    )
    assert (
        proc.returncode == 2
        and "no poses.csv" in proc.stderr
        and len(proc.stderr.splitlines()) == 1
    )
    proc = rhtl("vision", "calibrate", str(tmp_path / "m.toml"))
    assert (
        proc.returncode == 2
        and "one of the arguments --frames --zenoh-connect is required" in proc.stderr
    )


def test_calibrated_colours_in_the_mission_are_validated(tmp_path: Path) -> None:
    for extra, needle in [
        ('photo = { seen = "#00ff00" }\n', r"\[colors\]\.photo: expected both seen"),
        (
            'photo = { seen = "#00ff00", tolerance = 3 }\n',
            r"tolerance: expected a chroma distance in \(0, 1\]",
        ),
        ("photo = { shade = 1 }\n", r"\[colors\]\.photo\.shade: unknown key"),
    ]:
        with pytest.raises(MissionError, match=needle):
            parse_mission(PAPER_LIKE_MISSION_TOML + "[colors]\n" + extra)
    with pytest.raises(MissionError, match="overlaps region 'east'"):
        parse_mission(mission_text() + REGION.replace("east", "west").replace("[5, 0]", "[4, 0]"))
    (tmp_path / "m.toml").write_text('colors = "nope.toml"\n' + PAPER_LIKE_MISSION_TOML)
    with pytest.raises(MissionError, match=r"colors: .*nope.toml: no such file"):
        load_mission(tmp_path / "m.toml")
    # a partly calibrated table: fine for planning, refused for a camera
    m = parse_mission(
        PAPER_LIKE_MISSION_TOML + '[colors]\nphoto = { seen = "#10c010", tolerance = 0.2 }\n'
    )
    with pytest.raises(MissionError, match=r"\[colors\]\.upload: no seen colour"):
        ColorTable.from_mission(m)


@pytest.mark.slow  # long: out of the fast lane
def test_live_calibration_over_zenoh_saves_a_reusable_frame_set(tmp_path: Path) -> None:
    from rhtl.zenoh_config import open_session

    (tmp_path / "m.toml").write_text(mission_text())
    m = load_mission(tmp_path / "m.toml")
    endpoint = f"tcp/127.0.0.1:{free_tcp_port()}"
    session = open_session(listen=[endpoint])
    stop = threading.Event()
    posed = frames(m, layout(m, 0), lawnmower_cells(m)[:60], 8, seed=3)
    layout_file = tmp_path / "layout.toml"
    from vision.calibrate_cli import write_layout

    write_layout(layout_file, layout(m, 0))

    def publish() -> None:
        fp = session.declare_publisher(keys.camera_frame())
        pp = session.declare_publisher(keys.mocap_pose())
        k = FloorRenderer(m, PROJECTORS).intrinsics
        i = 0
        while not stop.is_set():
            fr = posed[i % len(posed)]
            t = 100.0 + i / 30.0
            pp.put(MocapPose(t - 0.004, fr.pos_enu_m, fr.quat_enu_flu_wxyz, i).to_bytes())
            pp.put(MocapPose(t + 0.004, fr.pos_enu_m, fr.quat_enu_flu_wxyz, i).to_bytes())
            fp.put(CameraFrame(t, i, k, fr.image_bgr).to_bytes())
            i += 1
            stop.wait(0.01)

    th = threading.Thread(target=publish, daemon=True)
    th.start()
    try:
        proc = rhtl(
            "vision",
            "calibrate",
            str(tmp_path / "m.toml"),
            "--zenoh-connect",
            endpoint,
            "--layout",
            str(layout_file),
            "--count",
            "60",
            "--timeout-s",
            "60",
            "--save",
            str(tmp_path / "saved"),
            "-o",
            str(tmp_path / "live.toml"),
        )
    finally:
        stop.set()
        th.join(5)
        session.close()
    assert proc.returncode == 0, proc.stderr
    assert len(list((tmp_path / "saved").glob("*.png"))) == 60
    assert (tmp_path / "saved" / "layout.toml").read_text() == layout_file.read_text()
    again = rhtl(
        "vision",
        "calibrate",
        str(tmp_path / "m.toml"),
        "--frames",
        str(tmp_path / "saved"),
        "-o",
        str(tmp_path / "again.toml"),
    )
    assert again.returncode == 0, again.stderr
    body = [
        ln for ln in (tmp_path / "live.toml").read_text().splitlines() if not ln.startswith("#")
    ]
    body2 = [
        ln for ln in (tmp_path / "again.toml").read_text().splitlines() if not ln.startswith("#")
    ]
    assert body == body2  # PNG is lossless: the saved set calibrates to the same table
