"""The downward camera: intrinsics, lens distortion and mounting, from the mission's ``[camera]``.

::

    [camera]
    calibration = "camera.yaml"         # OpenCV FileStorage YAML/XML or ROS camera_info YAML,
                                        # relative to the mission file
    # or inline: intrinsics = { width = 640, height = 480, fx = 520.0, fy = 520.0,
    #                           cx = 319.5, cy = 239.5 }, distortion = [k1, k2, p1, p2, k3]
    offset_flu_m = [0.05, 0.0, -0.04]   # camera centre in the body frame (forward, left, up)
    rotation_flu_rpy_deg = [0.0, -5.0, 0.0]

**Mounting.** The nominal mount looks straight down with the top of the image towards the
body's front (:data:`rhtl.frames.R_FLU_FROM_CAM`). ``rotation_flu_rpy_deg`` (roll, pitch,
yaw about the body's FLU axes, intrinsic Z-Y-X as :func:`rhtl.frames.quat_from_euler`) turns
that mount: ``R_flu_cam = R(rpy) R_FLU_FROM_CAM``. Pitch -5 tilts the view 5 degrees forward;
yaw 90 turns the top of the image to the body's left.

**Intrinsics and distortion** follow OpenCV's model (calib3d, "Camera Calibration and 3D
Reconstruction"): a point (x, y, z) of the optical frame (x right, y down, z forward) goes
to x' = x/z, y' = y/z, r² = x'² + y'², then

    x'' = x' (1 + k1 r² + k2 r⁴ + k3 r⁶) / (1 + k4 r² + k5 r⁴ + k6 r⁶)
          + 2 p1 x' y' + p2 (r² + 2 x'²) + s1 r² + s2 r⁴        (y'' likewise, p1/p2 swapped,
    u = fx x'' + cx,  v = fy y'' + cy                             s3, s4)

with 4, 5, 8 or 12 coefficients (k1 k2 p1 p2 [k3 [k4 k5 k6 [s1 s2 s3 s4]]]); the tilted
sensor model (14) and fisheye models are refused. Pixel centres are at integer coordinates.
The model is trusted only inside the image it was calibrated on: points whose undistorted
radius exceeds the image corners' are out of view (the polynomial folds back beyond).

**Resizing** (``rhtl camera --size``, or the SITL rendering a calibrated camera at its own
resolution) scales each axis: ``fx' = fx sx``, ``cx' = (cx + 0.5) sx - 0.5`` (as
``cv2.resize`` maps pixel centres); distortion acts on normalised coordinates and is
unchanged.

**Default** (no intrinsics in the mission): the SITL's camera, square pixels, principal
point at the image centre, and a focal length that fits the sensing window plus half a cell
on each side across the shorter image side from the mission altitude:
``f = min(width, height) h / ((s + 1) c)`` with h the altitude, s the larger window size in
cells and c the cell size (320x240, the paper's mission: f = 240 x 1.2 / (6 x 0.6) = 80 px).

Reading a calibration file needs OpenCV (imported only then). Everything else is pure.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Sequence
from dataclasses import dataclass, field, replace

import numpy as np

from rhtl.errors import RhtlError
from rhtl.frames import R_FLU_FROM_CAM, Vec3, quat_from_euler, quat_to_matrix
from rhtl.messages import CameraIntrinsics

DISTORTION_LENGTHS = (0, 4, 5, 8, 12)


class CameraModelError(RhtlError, ValueError):
    """A camera model that cannot be used; ``str()`` says which and why."""


@dataclass(frozen=True)
class CameraModel:
    """Intrinsics for an image of ``intrinsics.width`` x ``intrinsics.height`` pixels and
    OpenCV distortion coefficients (empty: an ideal pinhole)."""

    intrinsics: CameraIntrinsics
    distortion: tuple[float, ...] = ()
    source: str = "default"

    def __post_init__(self) -> None:
        k = self.intrinsics
        vals = (k.fx, k.fy, k.cx, k.cy, *self.distortion)
        if k.width < 1 or k.height < 1 or not all(map(math.isfinite, vals)):
            raise CameraModelError(
                f"{self.source}: intrinsics {k}: expected a size and finite numbers"
            )
        if k.fx <= 0 or k.fy <= 0:
            raise CameraModelError(
                f"{self.source}: focal lengths fx={k.fx}, fy={k.fy}: expected > 0"
            )
        if len(self.distortion) not in DISTORTION_LENGTHS:
            raise CameraModelError(
                f"{self.source}: {len(self.distortion)} distortion coefficients: expected 4, 5, 8 "
                "or 12 (k1 k2 p1 p2 [k3 [k4 k5 k6 [s1 s2 s3 s4]]]; the tilted-sensor model's 14 "
                "is not supported)"
            )

    @property
    def width(self) -> int:
        return self.intrinsics.width

    @property
    def height(self) -> int:
        return self.intrinsics.height

    @property
    def camera_matrix(self) -> np.ndarray:
        k = self.intrinsics
        return np.array([[k.fx, 0.0, k.cx], [0.0, k.fy, k.cy], [0.0, 0.0, 1.0]])

    @property
    def dist_coeffs(self) -> np.ndarray:
        """The coefficients as OpenCV takes them (zeros for a pinhole)."""
        return np.array(self.distortion or (0.0,) * 5, dtype=float)

    @property
    def is_pinhole(self) -> bool:
        return not any(self.distortion)

    def resized(self, width: int, height: int) -> CameraModel:
        """The same camera for its image resized to ``width`` x ``height``."""
        k = self.intrinsics
        if (width, height) == (k.width, k.height):
            return self
        sx, sy = width / k.width, height / k.height
        scaled = CameraIntrinsics(
            width, height, k.fx * sx, k.fy * sy, (k.cx + 0.5) * sx - 0.5, (k.cy + 0.5) * sy - 0.5
        )
        return replace(self, intrinsics=scaled)

    # ------------------------------------------------------------------ geometry
    def distort(self, xy: np.ndarray) -> np.ndarray:
        """Normalised undistorted coordinates (..., 2) -> normalised distorted ones."""
        if self.is_pinhole:
            return np.asarray(xy, dtype=float)
        d = np.zeros(12)
        d[: len(self.distortion)] = self.distortion
        k1, k2, p1, p2, k3, k4, k5, k6, s1, s2, s3, s4 = d
        x, y = xy[..., 0], xy[..., 1]
        r2 = x * x + y * y
        r4 = r2 * r2
        radial = (1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))) / (1.0 + r2 * (k4 + r2 * (k5 + r2 * k6)))
        out = np.empty(np.shape(xy))
        out[..., 0] = x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x) + s1 * r2 + s2 * r4
        out[..., 1] = y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y + s3 * r2 + s4 * r4
        return out

    def undistort(self, xy_distorted: np.ndarray, iterations: int = 30) -> np.ndarray:
        """Inverse of :meth:`distort` by fixed-point iteration (as OpenCV's
        ``undistortPoints``), valid inside the calibrated field."""
        xd = np.asarray(xy_distorted, dtype=float)
        if self.is_pinhole:
            return xd
        xu = xd.copy()
        for _ in range(iterations):
            xu = xu + (xd - self.distort(xu))
        return xu

    def pixels_from_normalized(self, xy: np.ndarray) -> np.ndarray:
        """Pixels (..., 2) of normalised undistorted coordinates (..., 2)."""
        k = self.intrinsics
        d = self.distort(xy)
        out = np.empty(d.shape)
        out[..., 0] = k.fx * d[..., 0] + k.cx
        out[..., 1] = k.fy * d[..., 1] + k.cy
        return out

    def normalized_from_pixels(self, uv: np.ndarray) -> np.ndarray:
        """Normalised undistorted coordinates (..., 2) of pixels (..., 2)."""
        k = self.intrinsics
        uv = np.asarray(uv, dtype=float)
        xd = np.empty(uv.shape)
        xd[..., 0] = (uv[..., 0] - k.cx) / k.fx
        xd[..., 1] = (uv[..., 1] - k.cy) / k.fy
        return self.undistort(xd)

    @property
    def max_radius(self) -> float:
        """The largest undistorted normalised radius in the image (at its border): beyond
        it the distortion polynomial is extrapolated and not trusted."""
        return _field_radius(self)

    def border_pixels(self, per_side: int = 9) -> np.ndarray:
        """Pixels along the image border (corners included), (4 per_side, 2)."""
        w, h = self.width - 1.0, self.height - 1.0
        t = np.linspace(0.0, 1.0, per_side, endpoint=False)
        top = np.stack([t * w, np.zeros_like(t)], axis=1)
        right = np.stack([np.full_like(t, w), t * h], axis=1)
        bottom = np.stack([w - t * w, np.full_like(t, h)], axis=1)
        left = np.stack([np.zeros_like(t), h - t * h], axis=1)
        return np.concatenate([top, right, bottom, left])


@functools.lru_cache(maxsize=64)
def _field_radius(model: CameraModel) -> float:
    border = model.border_pixels(16)
    with np.errstate(all="ignore"):  # diverging coefficients are reported below
        xy = model.normalized_from_pixels(border)
        back = model.pixels_from_normalized(xy)
    if not np.all(np.isfinite(back)) or float(np.abs(back - border).max()) > 0.05:
        raise CameraModelError(
            f"{model.source}: the distortion coefficients {list(model.distortion)} cannot be "
            "inverted at the image border (they fold the image onto itself): recalibrate"
        )
    r = float(np.hypot(xy[:, 0], xy[:, 1]).max())
    # the radial map must grow monotonically out to the border, or pixels alias
    rs = np.linspace(0.0, r, 400)[1:]
    rd = np.hypot(*np.moveaxis(model.distort(np.stack([rs, np.zeros_like(rs)], axis=1)), 1, 0))
    rd2 = np.hypot(*np.moveaxis(model.distort(np.stack([np.zeros_like(rs), rs], axis=1)), 1, 0))
    if np.any(np.diff(rd) <= 0) or np.any(np.diff(rd2) <= 0):
        raise CameraModelError(
            f"{model.source}: the distortion coefficients {list(model.distortion)} are not "
            "monotonic inside the image (the lens model folds back before the border): recalibrate"
        )
    return r


@dataclass(frozen=True)
class CameraMount:
    """Where the camera sits on the body (FLU) and how it is turned from the nominal
    downward mount."""

    offset_flu_m: Vec3 = (0.0, 0.0, 0.0)
    rotation_flu_rpy_deg: Vec3 = (0.0, 0.0, 0.0)

    @property
    def r_flu_cam(self) -> np.ndarray:
        """Rotation taking optical-frame vectors into the body's FLU frame."""
        return _r_flu_cam(self.rotation_flu_rpy_deg)


@functools.lru_cache(maxsize=64)
def _r_flu_cam(rpy_deg: Vec3) -> np.ndarray:
    q = quat_from_euler(*(math.radians(a) for a in rpy_deg))
    r = quat_to_matrix(q) @ R_FLU_FROM_CAM
    r.flags.writeable = False
    return r


@dataclass(frozen=True)
class CameraSpec:
    """The mission's ``[camera]``: a calibrated model (None: each frame's own intrinsics,
    the default model for the SITL) and the mount."""

    model: CameraModel | None = None
    mount: CameraMount = field(default_factory=CameraMount)


def default_intrinsics(
    width: int, height: int, altitude_m: float, sensing: Sequence[int], cell_m: float
) -> CameraIntrinsics:
    """The default camera (see the module docstring for the formula)."""
    f = min(width, height) * altitude_m / ((max(sensing) + 1) * cell_m)
    return CameraIntrinsics(width, height, f, f, (width - 1) / 2.0, (height - 1) / 2.0)
