"""Helpers shared by the vision tests and benchmark: a mission like the paper's
(Exp. III.1) as text, and rendering frames with known truth from the SITL's renderer."""

from __future__ import annotations

import itertools
import math
from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np

from rhtl.frames import quat_from_euler
from rhtl.grid import Cell
from rhtl.mission import Mission, parse_mission

PAPER_LIKE_MISSION_TOML = """
name = "vision-test"
[grid]
size = [10, 12]
cell_m = 0.6
[static]
photo = [[3, 1]]
upload = [[5, 10], [9, 7]]
[vehicle]
start = [3, 1]
sensing = [5, 5]
altitude_m = 1.0
[spec]
global = "[]<> photo && []<> upload"
avoid = ["unsafe"]
service = { assist = 0, extinguish = 1 }
[[dynamic]]
request = "unsafe"
cells = [[2, 7], [3, 7], [4, 7]]
[[dynamic]]
request = "extinguish"
cells = [[9, 4]]
appear = { after_visit = [9, 7] }
[[dynamic]]
request = "assist"
cells = [[9, 2]]
appear = { at_s = 30.0 }
"""


# A wide lens with barrel distortion, mounted off-centre and a little turned: appended to
# the test mission, the SITL renders it and vision must classify through it.
DISTORTED_CAMERA_TOML = """
[camera]
intrinsics = { width = 640, height = 480, fx = 300.0, fy = 301.5, cx = 322.0, cy = 236.0 }
distortion = [-0.20, 0.03, 0.001, -0.0008, 0.0]
offset_flu_m = [0.08, -0.03, -0.05]
rotation_flu_rpy_deg = [2.0, -4.0, 3.0]
"""


def paper_like_mission(extra: str = "") -> Mission:
    """The test mission, optionally with more TOML appended (e.g. a [colors] table)."""
    return parse_mission(PAPER_LIKE_MISSION_TOML + extra, source="<vision-test>")


# ----------------------------------------------------------------------------- flights

G_MPS2 = 9.81


@dataclass(frozen=True)
class FlightSample:
    t_s: float
    pos_enu_m: tuple[float, float, float]
    quat_enu_flu_wxyz: tuple[float, float, float, float]


def lawnmower_cells(mission: Mission) -> list[Cell]:
    """Every cell of the grid, row by row, alternating direction (a full-coverage flight)."""
    nx, ny = mission.grid.size
    out: list[Cell] = []
    for j in range(ny):
        xs = range(nx) if j % 2 == 0 else range(nx - 1, -1, -1)
        out.extend((i, j) for i in xs)
    return out


def cell_flight(
    mission: Mission,
    cells: list[Cell],
    rate_hz: float = 30.0,
    move_s: float = 1.2,
    hover_s: float = 0.3,
    tilt_gain: float = 1.0,
    yaw_rad: float = 0.0,
    altitude_jitter_m: float = 0.03,
) -> Iterator[FlightSample]:
    """Poses at ``rate_hz`` of a quadrotor flying cell centre to cell centre at the
    mission altitude with a smooth (cosine) speed profile; its tilt is the one that
    produces the acceleration (small-angle, ``tilt_gain`` times), as a real quadrotor's."""
    grid = mission.grid
    z0 = mission.vehicle.altitude_m
    t = 0.0
    dt = 1.0 / rate_hz
    for a, b in itertools.pairwise(cells):
        pa, pb = np.array(grid.center_enu_m(a)), np.array(grid.center_enu_m(b))
        seg_t = 0.0
        while seg_t < move_s + hover_s:
            s = min(seg_t / move_s, 1.0)
            pos_xy = pa + (pb - pa) * (1 - math.cos(math.pi * s)) / 2
            acc = (
                (pb - pa) * (math.pi / move_s) ** 2 / 2 * math.cos(math.pi * s) if s < 1 else 0 * pa
            )
            # a forward acceleration pitches the nose down: in FLU a positive pitch about y
            # tilts x (forward) down. Body-frame acceleration at this yaw:
            c, sn = math.cos(yaw_rad), math.sin(yaw_rad)
            a_fwd = c * acc[0] + sn * acc[1]
            a_left = -sn * acc[0] + c * acc[1]
            pitch = tilt_gain * math.atan(a_fwd / G_MPS2)
            roll = -tilt_gain * math.atan(a_left / G_MPS2)
            z = z0 + altitude_jitter_m * math.sin(0.7 * t)
            yield FlightSample(
                t_s=t,
                pos_enu_m=(float(pos_xy[0]), float(pos_xy[1]), z),
                quat_enu_flu_wxyz=quat_from_euler(roll, pitch, yaw_rad),
            )
            t += dt
            seg_t += dt
