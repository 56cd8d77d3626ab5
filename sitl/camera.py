"""The SITL's downward camera: renders the projected floor from the vehicle's true pose.

Geometry is real, and it is the mission's camera (:mod:`rhtl.camera_model`), so the
simulated loop sees what the vision process expects: the calibrated intrinsics resized to
the rendered size (or the default camera), OpenCV's lens distortion and the mount
(``offset_flu_m``, ``rotation_flu_rpy_deg``; nominally looking down, top of the image to
the body's front) over the floor plane z = 0 of the ENU frame. The floor is a texture image
(cells in the mission's colours, dark grid lines between them, a dark lab floor around the
grid). For a pinhole a frame is ``cv2.warpPerspective`` of that texture with the
floor→image homography ``K [r1 r2 t]`` of the true pose, tilt included; with distortion
every pixel's ray is undistorted once with OpenCV's own iterative ``undistortPoints`` (not
vision's code, so the loop checks one implementation against another); a frame is then a
pinhole ``cv2.warpPerspective`` onto a canvas covering those rays, remapped through them
(``cv2.remap``, a fixed map). Pixel centres are
at integer coordinates.

Projectors: every cell is lit by a projector whose white point is ``white_point_rgb``
(per-channel gains, the largest 1) or, inside a ``projector_regions`` rectangle, that
region's; a projected colour is the nominal colour times those gains. A "colour cast of
c" is a white point whose HSV saturation is c, e.g. ``(1.0, 1 - c / 2, 1 - c)`` (warm).

Where the camera sees above the horizon (strong tilt with a wide lens) the pixels are
masked to a dark "wall" colour, since the homography would otherwise fold the floor
behind the camera into the image. A camera at or below the floor sees a dark frame.

Field of view: unless given, it is chosen so that from the mission altitude the whole
sensing window plus half a cell on each side fits the *shorter* image side (so it fits
whatever the heading is a multiple of 90 degrees): ``fov_y = 2 atan(((s + 1) c / 2) / h)``
with s the larger window size in cells, c the cell size and h the altitude.

Image effects, in order: bilinear warp (a texture of about two texels per image pixel at
the mission altitude, so no aliasing), Gaussian blur (``blur_sigma_px``), brightness (a
per-frame gain drawn uniformly in ``gain ± brightness_var`` times a linear illumination
gradient across the image of random direction and relative amplitude up to
``illumination_gradient``; ``ambient`` mixes that fraction of white room light into
the projected colours first, which desaturates them), then Gaussian pixel noise (``noise_std`` in 8-bit levels).
Noise is drawn by OpenCV's fast ``cv2.randn`` seeded from the caller's numpy generator
each frame, so a run is deterministic for a seed.

The texture is rebuilt only for the cells whose label changed since the previous frame.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import cv2
import numpy as np

from rhtl.camera_model import CameraModel
from rhtl.frames import quat_to_matrix
from rhtl.grid import Cell
from rhtl.messages import CameraIntrinsics
from rhtl.mission import Mission, require_camera

WhitePoint = tuple[float, float, float]
# (south-west cell, north-east cell, white point): a rectangle lit by one projector
ProjectorRegion = tuple[Cell, Cell, WhitePoint]

BACKGROUND_BGR = (45, 50, 55)  # the lab floor around the projected grid
GRID_LINE_BGR = (25, 25, 25)
SKY_BGR = (20, 20, 20)  # above the horizon
MAX_TEXTURE_SIDE_PX = 4096


@dataclass(frozen=True)
class CameraConfig:
    """Downward camera options (see the module docstring for their meaning).

    ``fov_y_deg`` is across the shorter image side (the height of a landscape image);
    None: computed from the mission. Angles in degrees, noise in 8-bit grey
    levels, blur in pixels, gains as factors."""

    width: int = 320
    height: int = 240
    rate_hz: float = 30.0
    fov_y_deg: float | None = None
    noise_std: float = 3.0
    blur_sigma_px: float = 0.7
    gain: float = 1.0
    brightness_var: float = 0.15
    illumination_gradient: float = 0.15
    ambient: float = 0.0
    grid_line_m: float = 0.02
    white_point_rgb: WhitePoint = (1.0, 1.0, 1.0)
    projector_regions: tuple[ProjectorRegion, ...] = ()

    def __post_init__(self) -> None:
        if self.width < 16 or self.height < 16:
            raise ValueError(f"camera size {self.width}x{self.height}: expected at least 16x16")
        if not self.rate_hz > 0:
            raise ValueError(f"camera rate_hz {self.rate_hz}: expected > 0")
        if self.fov_y_deg is not None and not 1.0 <= self.fov_y_deg < 170.0:
            raise ValueError(f"camera fov_y_deg {self.fov_y_deg}: expected 1..170 degrees")
        if not 0.0 <= self.ambient < 1.0:
            raise ValueError(f"camera ambient {self.ambient}: expected 0 <= ambient < 1")
        for name in ("noise_std", "blur_sigma_px", "brightness_var", "illumination_gradient"):
            if getattr(self, name) < 0:
                raise ValueError(f"camera {name} {getattr(self, name)}: expected >= 0")
        if not self.gain > 0:
            raise ValueError(f"camera gain {self.gain}: expected > 0")
        for wp in (self.white_point_rgb, *(r[2] for r in self.projector_regions)):
            if len(wp) != 3 or not all(0.0 < g <= 1.0 for g in wp):
                raise ValueError(f"camera white point {wp}: expected three gains in (0, 1]")

    def model_for(self, mission: Mission) -> CameraModel:
        """The mission's camera at this size; with ``fov_y_deg`` a square-pixel pinhole
        with that field of view across the shorter side (a mission without intrinsics)."""
        if self.fov_y_deg is None:
            return mission.camera_model(self.width, self.height)
        if mission.camera.model is not None:
            raise ValueError(
                f"camera fov_y_deg {self.fov_y_deg}: the mission's [camera] gives the intrinsics"
            )
        f = (min(self.width, self.height) / 2.0) / math.tan(math.radians(self.fov_y_deg) / 2.0)
        k = CameraIntrinsics(
            self.width, self.height, f, f, (self.width - 1) / 2.0, (self.height - 1) / 2.0
        )
        return CameraModel(k, source=f"fov_y_deg {self.fov_y_deg}")

    def intrinsics_for(self, mission: Mission) -> CameraIntrinsics:
        return self.model_for(mission).intrinsics

    def white_point_at(self, cell: Cell) -> WhitePoint:
        for lo, hi, wp in self.projector_regions:
            if lo[0] <= cell[0] <= hi[0] and lo[1] <= cell[1] <= hi[1]:
                return wp
        return self.white_point_rgb


# the other vehicles of a fleet as a camera sees them (sitl.vehicle's arm length)
QUAD_ARM_M = 0.2
QUAD_ROTOR_M = 0.1
QUAD_PLATE_M = 0.12
QUAD_FRAME_BGR = (38, 36, 34)  # carbon fibre
QUAD_ROTOR_BGR = (70, 70, 72)  # grey plastic blur of a spinning rotor


def rgb_to_bgr(rgb: Sequence[int]) -> tuple[int, int, int]:
    return (int(rgb[2]), int(rgb[1]), int(rgb[0]))


class FloorRenderer:
    """Renders BGR frames of the floor for given labels and camera pose."""

    def __init__(self, mission: Mission, config: CameraConfig | None = None, seed: int = 0) -> None:
        require_camera(mission)  # a rendered floor whose colours vision cannot separate is useless
        self.mission = mission
        self.config = config or CameraConfig()
        self.seed = seed
        self.model = self.config.model_for(mission)
        self.intrinsics = self.model.intrinsics
        self.mount = mission.camera.mount
        self._k = self.model.camera_matrix
        self._k_inv = np.linalg.inv(self._k)
        self._rgb = mission.color_table
        self._projected: dict[tuple[Cell, str], tuple[int, int, int]] = {}
        self._build_texture()
        self._rays: np.ndarray | None = None
        if not self.model.is_pinhole:
            self._rays = self._undistorted_rays()
            self._virtual_pinhole()
        w, h = self.config.width, self.config.height
        self._xn = np.linspace(-1.0, 1.0, w, dtype=np.float32)[None, :]
        self._yn = np.linspace(-1.0, 1.0, h, dtype=np.float32)[:, None]
        self._u = np.arange(w, dtype=np.float32)[None, :]
        self._v = np.arange(h, dtype=np.float32)[:, None]
        self._noise = np.empty((h, w * 3), np.float32)

    # ------------------------------------------------------------------ texture
    def _build_texture(self) -> None:
        g = self.mission.grid
        x0, y0, x1, y1 = g.extent_enu_m()
        margin_m = (max(self.mission.vehicle.sensing) + 1) * g.cell_m
        x0, y0, x1, y1 = x0 - margin_m, y0 - margin_m, x1 + margin_m, y1 + margin_m
        ppm_wanted = 2.0 * self.intrinsics.fy / self.mission.vehicle.altitude_m
        ppm = min(max(ppm_wanted, 40.0), 400.0, MAX_TEXTURE_SIDE_PX / max(x1 - x0, y1 - y0))
        self._ppm = ppm
        self._tex_x0, self._tex_y1 = x0, y1
        tw, th = round((x1 - x0) * ppm), round((y1 - y0) * ppm)
        self._texture = np.empty((th, tw, 3), np.uint8)
        self._texture[:] = BACKGROUND_BGR
        gx0, gy0, gx1, gy1 = g.extent_enu_m()
        r0, c0 = self._texel(gx0, gy1)
        r1, c1 = self._texel(gx1, gy0)
        half_line = max(1, round(self.config.grid_line_m * ppm / 2.0))
        self._texture[r0 - half_line : r1 + half_line, c0 - half_line : c1 + half_line] = (
            GRID_LINE_BGR
        )
        self._half_line_px = half_line
        self._shown: dict[Cell, tuple[int, int, int]] = {}
        for cell in g.cells():
            self._paint(cell, self._projected_bgr(cell, "free"))
        # floor (x, y, 1) of a texel centre (col, row, 1)
        self._floor_from_tex = np.array(
            [[1.0 / ppm, 0.0, x0 + 0.5 / ppm], [0.0, -1.0 / ppm, y1 - 0.5 / ppm], [0.0, 0.0, 1.0]]
        )

    def _texel(self, x_m: float, y_m: float) -> tuple[int, int]:
        """(row, col) of the texel edge nearest an ENU point."""
        return (round((self._tex_y1 - y_m) * self._ppm), round((x_m - self._tex_x0) * self._ppm))

    def _paint(self, cell: Cell, bgr: tuple[int, int, int]) -> None:
        if self._shown.get(cell) == bgr:
            return
        bx0, by0, bx1, by1 = self.mission.grid.bounds_enu_m(cell)
        r0, c0 = self._texel(bx0, by1)
        r1, c1 = self._texel(bx1, by0)
        hl = self._half_line_px
        self._texture[r0 + hl : r1 - hl, c0 + hl : c1 - hl] = bgr
        self._shown[cell] = bgr

    def _projected_bgr(self, cell: Cell, name: str) -> tuple[int, int, int]:
        """The colour a projector puts on ``cell`` for label ``name`` (its white point)."""
        key = (cell, name)
        bgr = self._projected.get(key)
        if bgr is None:
            bgr = self._projected[key] = self._project(cell, name)
        return bgr

    def _project(self, cell: Cell, name: str) -> tuple[int, int, int]:
        rgb = self._rgb.get(name)
        if rgb is None:
            raise ValueError(
                f"cell {list(cell)} shows '{name}', which has no colour in the mission"
            )
        gains = self.config.white_point_at(cell)
        return rgb_to_bgr(tuple(round(c * g) for c, g in zip(rgb, gains, strict=True)))

    def set_labels(self, labels: Mapping[Cell, str]) -> None:
        """Repaint the cells whose label changed (unlabelled cells are free)."""
        for cell in self.mission.grid.cells():
            self._paint(cell, self._projected_bgr(cell, labels.get(cell, "free")))

    def texture_bgr(self) -> np.ndarray:
        """The floor texture (read-only view), north up."""
        view = self._texture.view()
        view.flags.writeable = False
        return view

    # ------------------------------------------------------------------ geometry
    def camera_pose(
        self, pos_enu_m: Sequence[float] | np.ndarray, quat_enu_flu_wxyz: Sequence[float]
    ) -> tuple[np.ndarray, np.ndarray]:
        """(R_enu_cam, camera centre in ENU) of the body pose, through the mount."""
        r_enu_flu = quat_to_matrix(quat_enu_flu_wxyz)
        centre = np.asarray(pos_enu_m, dtype=float) + r_enu_flu @ np.asarray(
            self.mount.offset_flu_m, dtype=float
        )
        return r_enu_flu @ self.mount.r_flu_cam, centre

    def draw_quadrotors(
        self,
        img: np.ndarray,
        pos_enu_m: Sequence[float] | np.ndarray,
        quat_enu_flu_wxyz: Sequence[float],
        others: Sequence[Sequence[float]],
    ) -> None:
        """Draw the other vehicles seen from this camera: a dark frame (centre plate and
        four arms) and four rotor discs of the bundled quadrotor's size, projected through
        the lens model (``cv2.projectPoints`` with the mission's distortion). Their
        colours are the carbon and plastic of a real frame, not a projector colour, so the
        classifier cannot read a vehicle as a request. Parts behind the camera (a vehicle
        above this one) are not drawn."""
        r_enu_cam, centre = self.camera_pose(pos_enu_m, quat_enu_flu_wxyz)
        r_cam_enu = r_enu_cam.T
        rvec, _ = cv2.Rodrigues(r_cam_enu)
        tvec = -r_cam_enu @ centre
        dist = self.model.dist_coeffs
        for o in others:
            ox, oy, oz = (float(v) for v in o)
            parts: list[tuple[np.ndarray, tuple[int, int, int]]] = []
            ring = np.linspace(0.0, 2.0 * math.pi, 20, endpoint=False)
            for sx, sy in ((1, 1), (1, -1), (-1, 1), (-1, -1)):
                rx, ry = ox + sx * QUAD_ARM_M / math.sqrt(2), oy + sy * QUAD_ARM_M / math.sqrt(2)
                disc = np.column_stack(
                    (rx + QUAD_ROTOR_M * np.cos(ring), ry + QUAD_ROTOR_M * np.sin(ring),
                     np.full(ring.shape, oz + 0.03))
                )  # fmt: skip
                parts.append((disc, QUAD_ROTOR_BGR))
                w = 0.015  # arm half-width
                nx, ny = -sy * w, sx * w
                arm = np.array(
                    [[ox + nx, oy + ny, oz], [rx + nx, ry + ny, oz],
                     [rx - nx, ry - ny, oz], [ox - nx, oy - ny, oz]]
                )  # fmt: skip
                parts.append((arm, QUAD_FRAME_BGR))
            h = QUAD_PLATE_M / 2
            plate = np.array(
                [
                    [ox - h, oy - h, oz],
                    [ox + h, oy - h, oz],
                    [ox + h, oy + h, oz],
                    [ox - h, oy + h, oz],
                ]
            )
            parts.append((plate, QUAD_FRAME_BGR))
            for pts, bgr in parts:
                in_front = (r_cam_enu @ (pts - centre).T)[2] > 0.05
                if not in_front.all():
                    continue
                px, _ = cv2.projectPoints(pts, rvec, tvec, self._k, dist)
                poly = np.round(px.reshape(-1, 2)).astype(np.int32)
                cv2.fillPoly(img, [poly], bgr, lineType=cv2.LINE_AA)

    def normalized_from_floor(
        self, pos_enu_m: Sequence[float] | np.ndarray, quat_enu_flu_wxyz: Sequence[float]
    ) -> np.ndarray:
        """Homography taking floor points (x_enu, y_enu, 1) to normalised (undistorted)
        image coordinates (x, y, 1), up to scale."""
        r_enu_cam, centre = self.camera_pose(pos_enu_m, quat_enu_flu_wxyz)
        r_cam_enu = r_enu_cam.T
        t = -r_cam_enu @ centre
        return np.column_stack((r_cam_enu[:, 0], r_cam_enu[:, 1], t))

    def image_from_floor(
        self, pos_enu_m: Sequence[float] | np.ndarray, quat_enu_flu_wxyz: Sequence[float]
    ) -> np.ndarray:
        """Homography taking floor points (x_enu, y_enu, 1) to pinhole pixels (u, v, 1)
        (the image itself for an undistorted camera)."""
        return self._k @ self.normalized_from_floor(pos_enu_m, quat_enu_flu_wxyz)

    def _undistorted_rays(self) -> np.ndarray:
        """Normalised undistorted coordinates (x, y, 1) of every pixel, (3, h w) float64, by
        OpenCV's iterative undistortion."""
        import cv2 as _cv2

        w, h = self.model.width, self.model.height
        u, v = np.meshgrid(np.arange(w, dtype=np.float64), np.arange(h, dtype=np.float64))
        pix = np.stack([u.ravel(), v.ravel()], axis=1).reshape(-1, 1, 2)
        criteria = (_cv2.TERM_CRITERIA_COUNT | _cv2.TERM_CRITERIA_EPS, 100, 1e-12)
        iterate = getattr(_cv2, "undistortPointsIter", None)  # OpenCV 4; 5 takes criteria
        if iterate is not None:
            xy = iterate(pix, self._k, self.model.dist_coeffs, None, None, criteria)
        else:
            xy = _cv2.undistortPoints(pix, self._k, self.model.dist_coeffs, criteria=criteria)
        xy = xy.reshape(-1, 2)
        return np.vstack([xy.T, np.ones(len(xy))])

    # ------------------------------------------------------------------ render
    def _virtual_pinhole(self) -> None:
        """A pinhole canvas (same focal length) covering every pixel's undistorted ray, and
        the fixed map from image pixels into it: a distorted frame is a pinhole render of
        the canvas (``cv2.warpPerspective``) remapped once (``cv2.remap``)."""
        assert self._rays is not None
        k = self.model.intrinsics
        x, y = self._rays[0], self._rays[1]
        cx = -k.fx * float(x.min()) + 1.0
        cy = -k.fy * float(y.min()) + 1.0
        size = (
            math.ceil(k.fx * float(x.max()) + cx) + 2,
            math.ceil(k.fy * float(y.max()) + cy) + 2,
        )
        self._k_virtual = np.array([[k.fx, 0.0, cx], [0.0, k.fy, cy], [0.0, 0.0, 1.0]])
        self._virtual_size = size
        h, w = self.config.height, self.config.width
        self._map_x = (k.fx * x + cx).astype(np.float32).reshape(h, w)
        self._map_y = (k.fy * y + cy).astype(np.float32).reshape(h, w)
        self._border_rays = self._rays.reshape(3, h, w)[:, [0, 0, -1, -1], [0, -1, 0, -1]]

    def _render_distorted(
        self, pos: np.ndarray, quat_enu_flu_wxyz: Sequence[float], r_enu_cam: np.ndarray
    ) -> np.ndarray:
        assert self._rays is not None
        h, w = self.config.height, self.config.width
        m = (
            self._k_virtual
            @ self.normalized_from_floor(pos, quat_enu_flu_wxyz)
            @ self._floor_from_tex
        )
        canvas = cv2.warpPerspective(
            self._texture,
            m,
            self._virtual_size,
            flags=cv2.INTER_LINEAR,
            borderMode=cv2.BORDER_CONSTANT,
            borderValue=BACKGROUND_BGR,
        )
        img: np.ndarray = cv2.remap(
            canvas,
            self._map_x,
            self._map_y,
            interpolation=cv2.INTER_LINEAR,
            borderMode=cv2.BORDER_CONSTANT,
            borderValue=BACKGROUND_BGR,
        )
        if float((r_enu_cam[2] @ self._border_rays).max()) >= 0.0:  # the horizon may show
            sky = (r_enu_cam[2] @ self._rays).reshape(h, w) >= -1e-9
            img[sky] = SKY_BGR
        return img

    def render(
        self,
        labels: Mapping[Cell, str],
        pos_enu_m: Sequence[float],
        quat_enu_flu_wxyz: Sequence[float],
        rng: np.random.Generator,
        others: Sequence[Sequence[float]] = (),
    ) -> np.ndarray:
        """A BGR uint8 frame of shape (height, width, 3) from the given true pose.
        ``others``: the ENU positions of the other vehicles of a fleet, drawn as what they
        are (:func:`draw_quadrotors`), before lighting and noise."""
        cfg = self.config
        w, h = cfg.width, cfg.height
        self.set_labels(labels)
        pos = np.asarray(pos_enu_m, dtype=float)
        if pos.shape != (3,) or not np.all(np.isfinite(pos)):
            raise ValueError(f"camera position {pos_enu_m!r}: expected 3 finite ENU metres")
        if pos[2] <= 1e-3:
            dark = np.empty((h, w, 3), np.uint8)
            dark[:] = SKY_BGR
            return dark
        r_enu_cam, _ = self.camera_pose(pos, quat_enu_flu_wxyz)
        if self._rays is None:
            m = self.image_from_floor(pos, quat_enu_flu_wxyz) @ self._floor_from_tex
            img: np.ndarray = cv2.warpPerspective(
                self._texture,
                m,
                (w, h),
                flags=cv2.INTER_LINEAR,
                borderMode=cv2.BORDER_CONSTANT,
                borderValue=BACKGROUND_BGR,
            )
            # rays with d_z >= 0 never hit the floor: d_z is affine in (u, v)
            a, b, c = r_enu_cam[2] @ self._k_inv
            corners_dz = [a * u + b * v + c for u in (0, w - 1) for v in (0, h - 1)]
            if max(corners_dz) >= 0.0:
                sky = (a * self._u + b * self._v + c) >= -1e-6
                img[sky] = SKY_BGR
        else:
            img = self._render_distorted(pos, quat_enu_flu_wxyz, r_enu_cam)
        if len(others):
            self.draw_quadrotors(img, pos, quat_enu_flu_wxyz, others)
        if cfg.blur_sigma_px > 0:
            img = cv2.GaussianBlur(img, (0, 0), cfg.blur_sigma_px)
        gain = cfg.gain * (1.0 + rng.uniform(-cfg.brightness_var, cfg.brightness_var))
        theta = rng.uniform(0.0, 2.0 * math.pi)
        amp = rng.uniform(0.0, cfg.illumination_gradient)
        gain_map = (gain + gain * amp * math.cos(theta) * self._xn) + gain * amp * math.sin(
            theta
        ) * self._yn
        lit = img.astype(np.float32)
        if cfg.ambient > 0:  # white room light washing the projected colours out
            lit *= 1.0 - cfg.ambient
            lit += 255.0 * cfg.ambient
        lit *= gain_map[:, :, None]
        if cfg.noise_std > 0:
            cv2.setRNGSeed(int(rng.integers(0, 2**31 - 1)))
            cv2.randn(self._noise, 0.0, cfg.noise_std)  # type: ignore[call-overload]
            lit += self._noise.reshape(h, w, 3)
        np.clip(lit, 0.0, 255.0, out=lit)
        return lit.astype(np.uint8)
