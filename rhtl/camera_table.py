"""The mission's ``[camera]`` table, read into a :class:`~rhtl.camera_model.CameraSpec`.

Kept apart from :mod:`rhtl.camera_model` (the pure camera) and :mod:`rhtl.camera_file`
(calibration files, which need OpenCV) so that neither of those imports the other's
reader: the table is the one place that knows both inline intrinsics and named files.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from rhtl.camera_file import read_calibration_file
from rhtl.camera_model import (
    CameraModel,
    CameraModelError,
    CameraMount,
    CameraSpec,
)
from rhtl.frames import Vec3
from rhtl.messages import CameraIntrinsics
from rhtl.mission_fields import FieldReader, short


def parse_camera(reader: FieldReader, t: Mapping[str, Any], base_dir: Path | None) -> CameraSpec:
    """The ``[camera]`` table; a named calibration file is read (relative to ``base_dir``)."""
    reader.unknown_keys(
        t,
        {"calibration", "intrinsics", "distortion", "offset_flu_m", "rotation_flu_rpy_deg"},
        "[camera]",
    )
    model: CameraModel | None = None
    if "calibration" in t and ("intrinsics" in t or "distortion" in t):
        raise reader.fail(
            "[camera].calibration",
            "give a calibration file or inline intrinsics/distortion, not both",
        )
    if "calibration" in t:
        name = t["calibration"]
        if not isinstance(name, str) or not name:
            raise reader.fail("[camera].calibration", f"expected a file name, got {short(name)}")
        path = Path(name)
        if not path.is_absolute() and base_dir is not None:
            path = base_dir / path
        try:
            model = read_calibration_file(path)
        except CameraModelError as exc:
            raise reader.fail("[camera].calibration", str(exc)) from None
    elif "intrinsics" in t:
        k = reader.table(t, "intrinsics", "[camera].intrinsics")
        reader.unknown_keys(k, {"width", "height", "fx", "fy", "cx", "cy"}, "[camera].intrinsics")
        for key in ("width", "height", "fx", "fy", "cx", "cy"):
            if key not in k:
                raise reader.fail(f"[camera].intrinsics.{key}", "missing key")
        w = reader.integer(k["width"], "[camera].intrinsics.width", minimum=8)
        h = reader.integer(k["height"], "[camera].intrinsics.height", minimum=8)
        fx = reader.number(k["fx"], "[camera].intrinsics.fx", positive=True)
        fy = reader.number(k["fy"], "[camera].intrinsics.fy", positive=True)
        cx = reader.number(k["cx"], "[camera].intrinsics.cx")
        cy = reader.number(k["cy"], "[camera].intrinsics.cy")
        dist: tuple[float, ...] = ()
        if "distortion" in t:
            dist = reader.numbers(
                t["distortion"], "[camera].distortion", (4, 5, 8, 12), "(k1 k2 p1 p2 [k3 ...])"
            )
        try:
            model = CameraModel(CameraIntrinsics(w, h, fx, fy, cx, cy), dist, reader.source)
            _ = model.max_radius  # refuses coefficients that fold the image
        except CameraModelError as exc:
            raise reader.fail("[camera].distortion", str(exc).split(": ", 1)[1]) from None
    elif "distortion" in t:
        raise reader.fail(
            "[camera].distortion",
            "distortion needs the intrinsics it was calibrated with ([camera].intrinsics or calibration)",
        )
    offset = (0.0, 0.0, 0.0)
    if "offset_flu_m" in t:
        offset = _vec3(
            reader.numbers(t["offset_flu_m"], "[camera].offset_flu_m", 3, "(forward, left, up m)")
        )
    rpy = (0.0, 0.0, 0.0)
    if "rotation_flu_rpy_deg" in t:
        rpy = _vec3(
            reader.numbers(
                t["rotation_flu_rpy_deg"],
                "[camera].rotation_flu_rpy_deg",
                3,
                "(roll, pitch, yaw degrees)",
            )
        )
        if any(abs(a) > 180.0 for a in rpy):
            raise reader.fail(
                "[camera].rotation_flu_rpy_deg",
                f"expected angles in -180..180 degrees, got {list(rpy)}",
            )
    return CameraSpec(model=model, mount=CameraMount(offset_flu_m=offset, rotation_flu_rpy_deg=rpy))


def _vec3(v: Sequence[float]) -> Vec3:
    return (float(v[0]), float(v[1]), float(v[2]))
